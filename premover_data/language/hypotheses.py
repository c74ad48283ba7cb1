"""What a recogniser's hypothesis conveys of the instruction it heard: a hypothesis is not a prefix of
the instruction (a word can be misheard, a later partial can change or drop an earlier word), so every rule that
counts the instruction's words a prefix holds (the noun-triggered start, the scripted policy's grounding, the
readiness labels) counts what the hypothesis conveys instead.

The rule: align the hypothesis, word by word (a word-level edit distance), to the instruction's prefix it is
closest to (the longest of the closest: a hypothesis is heard from the start of the instruction, its end still to
come); it conveys the instruction's words up to that prefix's end, but only up to the first *referring word* it did
not hear right. The referring words are those that decide what the instruction identifies: the manipulated
object's referring expression up to where the referent rules identify it, and the destination's
(language/referents.py), function words aside ("the", "a", "and", "of"). So "pick up the black male between the"
conveys four words of "pick up the black bowl between the plate ...", "pick up the black": the bowl was never
heard, and the hypothesis names no bowl, whatever came after it. A hypothesis that is a prefix of the instruction
conveys its whole words, as the typed prefixes do.

The hypotheses file (the speech stage's `hypotheses.json`; the rollout's `--delivery hypotheses:FILE`, the prefixes
stage's `--hypotheses FILE`): per instruction, every partial hypothesis with its time and the final one,
`{"instructions": {"<instruction>": {"partials": [{"time": 0.6, "text": "pick up"}, ...], "final": {"time": 5.1,
"text": "..."}}}}`, times in seconds into the audio, non-decreasing.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

from premover_data.errors import ConfigError

FUNCTION_WORDS = frozenset({"the", "a", "an", "and", "of"})


def word_key(word: str) -> str:
    """A word as hypotheses and instructions are compared: lower case, letters, digits and apostrophes only (a
    typographic apostrophe as the plain one)."""
    return re.sub(r"[^a-z0-9']", "", word.lower().replace("\u2019", "'"))


def spoken_words(text: str) -> list[str]:
    """A text's words as every comparison of said and heard words takes them (word error rates, schedules,
    hypotheses, instructions' keys): underscores split words, as the prompt cleans them; each word its `word_key`;
    a word with nothing left dropped."""
    return [key for w in text.replace("_", " ").split() if (key := word_key(w))]


def instruction_key(instruction: str) -> str:
    """An instruction as a hypotheses (or delivery schedule) file is matched: its words, case and punctuation
    aside."""
    return " ".join(spoken_words(instruction))


def write_hypotheses(path: Path, heard: dict[str, dict], recogniser: str = "") -> None:
    """A hypotheses file (`hypotheses:FILE`): per instruction, {"partials": [(time, text), ...], "final": (time,
    text)}, as `read_hypotheses` reads it back (the speech stage writes one, naming its recogniser:
    stages/speech.py)."""
    from premover_data.io import write_json_atomic

    def entry(time: float, text: str) -> dict:
        return {"time": time, "text": text}

    write_json_atomic(path, {**({"recogniser": recogniser} if recogniser else {}),
                             "instructions": {instruction: {"partials": [entry(*p) for p in h["partials"]],
                                                            "final": entry(*h["final"])}
                                              for instruction, h in sorted(heard.items())}})


def read_hypotheses(path: Path, option: str = "--delivery hypotheses:") -> dict[str, tuple[tuple[Fraction, str], ...]]:
    """A hypotheses file's (time, text) sequence by instruction, the final hypothesis last; one line naming the file
    (after the `option` that gave it) and the problem on anything else."""
    where = f"{option}{path}"
    expected = '{"instructions": {"<instruction>": {"partials": [{"time": ..., "text": ...}], "final": {...}}}}'
    try:
        entries = json.loads(path.read_text(encoding="utf-8"))["instructions"]
        out = {}
        for instruction, h in entries.items():
            timed = [(float(e["time"]), e["text"]) for e in [*h["partials"], h["final"]]]
            if not all(isinstance(text, str) for _, text in timed):  # a null would be read as the word "None"
                raise ConfigError(f"{where}: {instruction!r}: every hypothesis's text must be a string (\"\" when "
                                  f"nothing was heard)")
            times = [t for t, _ in timed]
            if any(not math.isfinite(t) or t < 0 for t in times) or any(b < a for a, b in zip(times, times[1:])):
                raise ConfigError(f"{where}: {instruction!r}: the times must be finite, at least 0 and "
                                  f"non-decreasing")
            out[instruction_key(instruction)] = tuple((Fraction(t), " ".join(text.split())) for t, text in timed)
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError(f"{where}: not a hypotheses file ({exc.__class__.__name__}: "
                          f"{str(exc).splitlines()[0] if str(exc) else ''}); expected {expected}") from None
    return out


def heard_as_said(reference: list[str], hypothesis: list[str]) -> tuple[int, frozenset[int]]:
    """(m, heard): the instruction prefix the hypothesis aligns to (the longest among the closest by word edit
    distance) and the positions of that prefix the alignment heard right (equal words)."""
    rows, cols = len(hypothesis) + 1, len(reference) + 1
    cost = [[0] * cols for _ in range(rows)]
    for j in range(cols):
        cost[0][j] = j
    for i in range(1, rows):
        cost[i][0] = i
        for j in range(1, cols):
            same = hypothesis[i - 1] == reference[j - 1]
            cost[i][j] = min(cost[i - 1][j - 1] + (not same), cost[i - 1][j] + 1, cost[i][j - 1] + 1)
    best = min(cost[-1])
    m = max(j for j in range(cols) if cost[-1][j] == best)
    heard, i, j = set(), rows - 1, m
    while i > 0 and j > 0:  # back through the table: a match first, then a substitution, then an insertion
        same = hypothesis[i - 1] == reference[j - 1]
        if cost[i][j] == cost[i - 1][j - 1] + (not same):
            if same:
                heard.add(j - 1)
            i, j = i - 1, j - 1
        elif cost[i][j] == cost[i - 1][j] + 1:
            i -= 1
        else:
            j -= 1
    return m, frozenset(heard)


@dataclass(frozen=True)
class Hearing:
    """An instruction's words and its referring words (positions), as `conveyed` reads hypotheses against them."""

    words: tuple[str, ...]  # the instruction's whitespace words, as the delivery reveals them
    referring: frozenset[int]  # the positions that must be heard right (function words already left out)

    @classmethod
    def of(cls, instruction: str, referring: frozenset[int]) -> "Hearing":
        words = tuple(instruction.split())
        return cls(words, frozenset(i for i in referring if word_key(words[i]) not in FUNCTION_WORDS))

    def conveyed(self, text: str) -> int:
        """The instruction's words that `text` (a typed prefix, or a hypothesis) conveys: a prefix's whole words
        (a token prefix can stop inside a word); a hypothesis's by the module's rule."""
        seen = text.split()
        if " ".join(self.words).startswith(text):  # typed: the instruction's first characters
            return len(seen) if list(self.words[:len(seen)]) == seen else len(seen) - 1
        said, seen = [word_key(w) for w in self.words], [word_key(w) for w in seen]
        m, heard = heard_as_said(said, seen)
        missed = [k for k in sorted(self.referring) if k < m and k not in heard]
        return missed[0] if missed else m


def revised(committed: str, final: str) -> bool:
    """Whether a word of the hypothesis `committed` on was later revised: the final hypothesis does not begin with
    its words."""
    before, after = [word_key(w) for w in committed.split()], [word_key(w) for w in final.split()]
    return after[:len(before)] != before


def first_holding(hypotheses: list[str], words: int, complete: int) -> int:
    """The hypothesis a training prefix of `words` words is drawn from (`prefixes --hypotheses`): the first the
    recogniser made that holds at least that many words; the final one (the last) for the complete instruction
    (`complete` words), and where none holds that many."""
    if words < complete:
        for i, text in enumerate(hypotheses[:-1]):
            if len(text.split()) >= words:
                return i
    return len(hypotheses) - 1
