"""Referent finding: the words of an instruction that name a target instance, and when the primary one emerges.

An instance (`akita_black_bowl_1`) has a category (`akita_black_bowl`); a category has referent phrases: those of
the alias table (`aliases.yaml`, one entry per object category of LIBERO's and VLA-Arena's BDDL files, for the
names instructions use that the category does not spell: "ramekin", "yellow and white mug", "book") followed by
the rule for any category: its words without modifiers that never appear in instructions (`rotated`, `n`, `pi`,
numbers), every run of them that ends with the head noun, longest first ("red coffee mug", "coffee mug", "mug").
Words compare after normalisation: lower case, punctuation dropped, hyphens split, plurals singular.

The referent of an instance is the first match of its most specific phrase found; the emergence point is the
number of words of the shortest prefix that contains the primary target's referent. No match: a warning, and the
documented fallback that the referent emerges with the full instruction (no positive prefix before it).

Named is not identified when the scene holds look-alikes: other instances of the primary target's category in the
task's BDDL (objects and fixtures; every LIBERO-Spatial scene has two black bowls). Then the target is identified
at the last word of its referring expression: the referent and the modifiers attached to it, which end where the
instruction's next verb phrase begins ("and place ...", ", then ...", a verb) or where the instruction ends
("pick up the black bowl between the plate and the ramekin | and place it on the plate": word 11). Limits: the
expression is found by that surface rule, not parsed. After a placement verb ("put the bowl on the plate") the
phrase that follows the object is its destination, not a modifier, so the expression is the referent alone unless
a modifier opens it ("put the butter at the back | in the top drawer"); a
target whose look-alikes the instruction never tells apart ("put the black bowl on the plate" with two black bowls)
is identified where it is named, the best the words allow.
"""

from __future__ import annotations

import re
import warnings
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import yaml

ALIASES_FILE = Path(__file__).with_name("aliases.yaml")
# Category words that name no visible property (LIBERO-PRO variants, sizes, brands).
NOISE_WORDS = frozenset({"n", "pi", "x", "rotated", "no", "rotation", "new", "bigger", "chefmate", "akita",
                         "glazed", "rim", "libero"})


class ReferentWarning(UserWarning):
    """A target whose referent could not be found in the instruction."""


def singular(word: str) -> str:
    if len(word) <= 3 or word.endswith("ss"):
        return word
    if word.endswith("ies"):
        return word[:-3] + "y"
    if word.endswith(("oes", "xes", "ches", "shes")):
        return word[:-2]
    if word.endswith("s") and not word.endswith(("us", "is")):
        return word[:-1]
    return word


def normalize_words(text: str) -> list[str]:
    """Words of a text, normalised for matching; the list aligns with `text.split()` only after hyphen splitting,
    so use `instruction_words` for positions."""
    return [singular(w) for w in re.sub(r"[^a-z0-9\s-]", " ", text.lower()).replace("-", " ").split()]


def instruction_words(instruction: str) -> list[list[str]]:
    """Per whitespace word of the instruction (the unit of prefixes), its normalised sub-words."""
    return [normalize_words(w) for w in instruction.split()]


def category_of(instance: str) -> str:
    """`akita_black_bowl_1` -> `akita_black_bowl`; `wooden_cabinet_1_top_region` is not an instance: map regions to
    their owner first (TaskSpec.owner)."""
    return re.sub(r"_\d+$", "", instance)


def rule_phrases(category: str) -> list[str]:
    """Runs of the category's meaningful words that end with its head noun, longest first."""
    words = [w for w in category.split("_") if w not in NOISE_WORDS and not w.isdigit()]
    if not words:
        return []
    return [" ".join(words[i:]) for i in range(len(words))]


@lru_cache(maxsize=1)
def alias_table() -> dict[str, tuple[str, ...]]:
    table = yaml.safe_load(ALIASES_FILE.read_text(encoding="utf-8")) or {}
    return {category: tuple(phrases or ()) for category, phrases in table.items()}


def phrases_for(category: str) -> list[str]:
    out: list[str] = []
    for phrase in [*alias_table().get(category, ()), *rule_phrases(category)]:
        if phrase not in out:
            out.append(phrase)
    return out


@dataclass(frozen=True)
class Referent:
    instance: str
    start: int  # first word (0-based, whitespace words of the instruction)
    end: int  # one past the last word: the prefix of `end` words is the first that names the instance
    phrase: str

    def words(self, instruction: str) -> list[str]:
        return instruction.split()[self.start:self.end]


def find_referent(instruction: str, instance: str) -> Referent | None:
    """The first mention of the instance by its most specific phrase that the instruction uses: phrases are tried
    in order (specific first), so "mug" cannot claim the "white mug" of another instance when "yellow and white
    mug" names this one later."""
    words = instruction_words(instruction)
    flat: list[str] = []
    owner: list[int] = []  # flat sub-word -> whitespace word index
    for i, subs in enumerate(words):
        flat += subs
        owner += [i] * len(subs)
    for phrase in phrases_for(category_of(instance)):
        target = normalize_words(phrase)
        n = len(target)
        for j in range(len(flat) - n + 1):
            if flat[j:j + n] == target:
                return Referent(instance, owner[j], owner[j + n - 1] + 1, phrase)
    return None


# Verbs that open a verb phrase in LIBERO's and VLA-Arena's instructions: where a referring expression ends.
VERBS = frozenset({"pick", "place", "put", "open", "close", "turn", "push", "pull", "move", "stack", "grab", "lift",
                   "take", "set", "insert", "press", "hang", "slide", "drop", "pour", "bring", "get", "hold",
                   "flip", "fold", "wipe", "knock", "rotate", "stir", "then"})
# Verbs whose object is followed by its destination ("put X on Y"), not by a modifier of X.
PLACEMENT_VERBS = frozenset({"put", "place", "move", "push", "set", "stack", "insert", "drop", "bring", "hang",
                             "slide", "pour"})
# After a placement verb's object: words that open a modifier of it ("put the butter at the back in the drawer"),
# and the prepositions that open its destination.
PLACEMENT_MODIFIERS = frozenset({"at", "from", "with", "that", "which"})
DESTINATIONS = frozenset({"in", "into", "on", "onto", "inside", "to", "under", "over", "atop", "beside", "behind",
                          "near", "next", "between"})


def expression_end(instruction: str, referent: Referent) -> int:
    """Words up to the last of the referring expression that `referent` heads (see the module's rule)."""
    raw = instruction.split()
    words = [w[0] if w else "" for w in instruction_words(instruction)]
    verb = next((w for w in reversed(words[:referent.start]) if w in VERBS), None)
    placing = verb in PLACEMENT_VERBS
    end = referent.end
    if placing and (end >= len(words) or words[end] not in PLACEMENT_MODIFIERS):
        return end
    while end < len(words):
        if raw[end - 1].endswith((",", ";")) or words[end] in VERBS or (placing and words[end] in DESTINATIONS):
            break
        if words[end] == "and" and end + 1 < len(words) and words[end + 1] in VERBS:
            break
        end += 1
    return end


def lookalikes(scene: dict[str, str], instance: str) -> list[str]:
    """The other instances of `instance`'s category in the scene (instance -> category, the BDDL's objects and
    fixtures)."""
    category = scene.get(instance)
    return [] if category is None else sorted(i for i, c in scene.items() if c == category and i != instance)


@dataclass(frozen=True)
class TaskReferents:
    instruction: str
    manipulated: str  # the instance the task moves, by its BDDL goal
    primary: str  # the instance whose referent decides readiness (the manipulated one when it is named)
    referents: dict[str, Referent | None]  # per target instance
    emergence: int  # words in the shortest prefix naming the primary target (fallback: all of them)
    status: str  # "manipulated" | "other-target" (the manipulated object is not named) | "fallback" (none is)
    lookalikes: tuple[str, ...] = ()  # other instances of the primary target's category in the scene
    identified: int = 0  # words in the shortest prefix that singles the primary target out (= emergence without
    # look-alikes); set by task_referents

    def turns(self, rule: str) -> int:
        """The word count where the readiness label turns positive under a rule: `named` (the paper's literal
        "the target referent has emerged") or `identified` (singled out of its look-alikes)."""
        return self.emergence if rule == "named" else self.identified

    @property
    def found(self) -> bool:
        return self.status != "fallback"

    @property
    def num_words(self) -> int:
        return len(self.instruction.split())


def task_referents(instruction: str, targets: list[str], manipulated: str, task: str = "",
                   scene: dict[str, str] | None = None) -> TaskReferents:
    """Referents of every target, the emergence point of the primary one, and (with `scene`, instance -> category)
    where it is identified among its look-alikes.

    The primary target is the manipulated object. When the instruction does not name it (LIBERO-PRO's perturbed
    tasks change the words but not the goal, or the reverse), the earliest-named other target stands in, with a
    ReferentWarning; when no target is named, the fallback: the referent emerges with the full instruction."""
    from dataclasses import replace

    named = _named_referents(instruction, targets, manipulated, task)
    others = tuple(lookalikes(scene or {}, named.primary))
    identified = (expression_end(instruction, named.referents[named.primary]) if others and named.found
                  else named.emergence)
    return replace(named, lookalikes=others, identified=identified)


def _named_referents(instruction: str, targets: list[str], manipulated: str, task: str) -> TaskReferents:
    referents = {t: find_referent(instruction, t) for t in dict.fromkeys([manipulated, *targets])}
    n = len(instruction.split())
    if referents[manipulated] is not None:
        return TaskReferents(instruction, manipulated, manipulated, referents, referents[manipulated].end,
                             "manipulated")
    named = sorted((r.end, t) for t, r in referents.items() if r is not None)
    where = task or repr(instruction)
    if named:
        end, stand_in = named[0]
        warnings.warn(f"{where}: the instruction does not name the manipulated {manipulated}; readiness follows "
                      f"{stand_in} ({referents[stand_in].phrase!r})", ReferentWarning, stacklevel=2)
        return TaskReferents(instruction, manipulated, stand_in, referents, end, "other-target")
    warnings.warn(f"{where}: no words of the instruction name any target ({', '.join(referents)}); the referent "
                  f"is taken to emerge with the full instruction", ReferentWarning, stacklevel=2)
    return TaskReferents(instruction, manipulated, manipulated, referents, n, "fallback")


# Recipe v2's region-contrastive statuses (arXiv 2605.12160, A.2) of the scene's other instances, per prefix.
EXCLUDED, UNNAMED, NAMED, SURFACE = "excluded", "unnamed", "named", "surface"
# Categories that are where the scene stands, not objects a prefix could point at: never a negative region.
SURFACE_WORDS = frozenset({"table", "floor"})


def destination_identified(instruction: str, destination: str | None, scene: dict[str, str],
                           target_end: int) -> int | None:
    """Words in the first prefix that identifies the destination as the destination: its first mention after the
    target's referent (word `target_end`) and the placement verb that follows it ("pick up the bowl between the
    plate and the ramekin and place it on the plate": the last "plate", not the landmark), to the end of its
    referring expression when the scene holds look-alikes of it; None when the instruction never names it there."""
    span = destination_span(instruction, destination, scene, target_end)
    return span[1] if span else None


def destination_span(instruction: str, destination: str | None, scene: dict[str, str],
                     target_end: int) -> tuple[int, int] | None:
    """(first word, words identifying it) of the destination's mention that `destination_identified` finds."""
    words = [w[0] if w else "" for w in instruction_words(instruction)]
    start = next((i for i in range(target_end, len(words)) if words[i] in PLACEMENT_VERBS), target_end)
    found = find_referent(" ".join(instruction.split()[start:]), destination) if destination else None
    if found is None:
        return None
    referent = Referent(destination, found.start + start, found.end + start, found.phrase)
    return referent.start, expression_end(instruction, referent) if lookalikes(scene, destination) else referent.end


def referring_words(referents: TaskReferents, destination: str | None, scene: dict[str, str]) -> frozenset[int]:
    """The instruction's word positions that decide what it identifies: the manipulated object's referring
    expression up to where it is identified, and the destination's (`destination_span`); every word when the
    instruction does not name the manipulated object (only the whole instruction tells). What a recogniser's
    hypothesis must hear right to convey them (language/hypotheses.py)."""
    if referents.status != "manipulated":
        return frozenset(range(referents.num_words))
    found = referents.referents[referents.manipulated]
    span = destination_span(referents.instruction, destination, scene, found.end)
    return frozenset(range(found.start, referents.identified)) | frozenset(range(*span) if span else ())


def object_statuses(prefix: str, scene: dict[str, str], target: str, destination: str | None,
                    target_identified: bool, destination_identified: bool) -> list[str]:
    """Per scene instance (in `scene`'s order): `target` and `destination` themselves; `surface` (a table, the
    floor); `excluded`, a look-alike of an identified target or destination, which the prefix has ruled out;
    `named`, one the prefix names (a landmark, a look-alike not yet told apart); `unnamed`, one it does not."""
    excluded = set(lookalikes(scene, target) if target_identified else ())
    excluded |= set(lookalikes(scene, destination) if destination and destination_identified else ())
    out = []
    for instance, category in scene.items():
        if instance in (target, destination):
            out.append("target" if instance == target else "destination")
        elif SURFACE_WORDS & set(category.split("_")):
            out.append(SURFACE)
        elif instance in excluded:
            out.append(EXCLUDED)
        else:
            out.append(NAMED if prefix and find_referent(prefix, instance) else UNNAMED)
    return out
