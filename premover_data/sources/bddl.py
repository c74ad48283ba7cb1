"""BDDL (LIBERO) and CBDDL (VLA-Arena: BDDL plus `(:cost ...)`) task files, parsed without the simulator."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

Sexp = str | list["Sexp"]

# Goal predicates whose first argument is the object that moves (On(a, b): a is placed on b).
PLACEMENT_PREDICATES = frozenset({"on", "in", "under", "stack", "ontop"})


@dataclass(frozen=True)
class TaskSpec:
    """What a task file declares that this pipeline uses."""

    problem_name: str
    language: str
    objects: dict[str, str]  # instance name -> category
    fixtures: dict[str, str]  # instance name -> category
    regions: dict[str, str]  # region name as the file declares it -> its :target
    obj_of_interest: tuple[str, ...]
    goal: tuple[tuple[str, ...], ...]  # flat goal predicates, e.g. ("on", "akita_black_bowl_1", "plate_1")
    has_cost: bool

    @property
    def instances(self) -> dict[str, str]:
        return {**self.fixtures, **self.objects}

    def owner(self, name: str) -> str:
        """The object or fixture a name refers to: itself, or a region's parent (`wooden_cabinet_1_top_region`)."""
        if name in self.objects or name in self.fixtures:
            return name
        owners = [inst for inst in self.instances if name.startswith(inst + "_")]
        if owners:
            return max(owners, key=len)
        if name in self.regions:  # a table region declared by its bare name
            return self.owner(self.regions[name])
        raise KeyError(f"{name!r} names no object, fixture or region of {self.problem_name}")

    def _resolve(self, name: str) -> str | None:
        try:
            return self.owner(name)
        except KeyError:
            return None

    @property
    def targets(self) -> tuple[str, ...]:
        """The target instances: `:obj_of_interest` with regions mapped to their fixture, in order, once each,
        and the manipulated object appended when the list lacks it. Names the file never declares are left out
        (see `unresolved_targets`)."""
        out: list[str] = []
        for name in self.obj_of_interest:
            owner = self._resolve(name)
            if owner is not None and owner not in out:
                out.append(owner)
        if self.manipulated not in out:
            out.append(self.manipulated)
        return tuple(out)

    @property
    def unresolved_targets(self) -> tuple[str, ...]:
        """`:obj_of_interest` names that match no declared instance (an upstream slip, e.g. VLA-Arena's
        `pick_up_the_mug_and_place_it_on_the_bowl` lists `mug_1` but declares `green_mug_1`)."""
        return tuple(n for n in self.obj_of_interest if self._resolve(n) is None)

    @property
    def destination(self) -> str | None:
        """Where the manipulated object goes: the object or fixture of the first placement goal's second argument
        (On(a, b): b; In(a, basket_1_contain_region): basket_1); None for a task with no placement (Open, Turnon)."""
        placements = [g for g in self.goal if g[0] in PLACEMENT_PREDICATES and len(g) > 2]
        return self._resolve(placements[0][2]) if placements else None

    @property
    def manipulated(self) -> str:
        """The instance the task moves: the first argument of the first placement goal (On, In, ...), else of the
        first goal predicate (Open, Close, Turnon ...). `:obj_of_interest` order is not a reliable guide."""
        placements = [g for g in self.goal if g[0] in PLACEMENT_PREDICATES and len(g) > 1]
        chosen = placements[0] if placements else next((g for g in self.goal if len(g) > 1), None)
        if chosen is None:
            resolved = [o for o in map(self._resolve, self.obj_of_interest) if o is not None]
            if not resolved:
                raise ValueError(f"{self.problem_name}: neither the goal nor :obj_of_interest names an instance")
            return resolved[0]
        return self.owner(chosen[1])


def tokenize(text: str) -> list[Sexp]:
    """Parse s-expressions; `;` starts a comment to the end of the line."""
    text = re.sub(r";[^\n]*", "", text)
    stack: list[list[Sexp]] = [[]]
    for token in re.findall(r"\(|\)|[^\s()]+", text):
        if token == "(":
            stack.append([])
        elif token == ")":
            if len(stack) == 1:
                raise ValueError("unbalanced ')'")
            done = stack.pop()
            stack[-1].append(done)
        else:
            stack[-1].append(token)
    if len(stack) != 1:
        raise ValueError("unbalanced '('")
    return stack[0]


def _typed_list(tokens: list[Sexp]) -> dict[str, str]:
    """`a b - cat c - cat2` -> {a: cat, b: cat, c: cat2}."""
    out: dict[str, str] = {}
    pending: list[str] = []
    it = iter(tokens)
    for tok in it:
        if tok == "-":
            category = next(it)
            out.update({name: str(category) for name in pending})
            pending = []
        else:
            pending.append(str(tok))
    if pending:
        raise ValueError(f"untyped names: {pending}")
    return out


def _flatten_goal(expr: Sexp) -> list[tuple[str, ...]]:
    if isinstance(expr, str):
        return []
    if expr and isinstance(expr[0], str) and expr[0].lower() in {"and", "or", "not"}:
        return [g for sub in expr[1:] for g in _flatten_goal(sub)]
    if expr and all(isinstance(t, str) for t in expr):
        return [(str(expr[0]).lower(), *map(str, expr[1:]))]
    return [g for sub in expr for g in _flatten_goal(sub)]


def parse_bddl(text: str) -> TaskSpec:
    """Parse a BDDL or CBDDL file's text. Raises ValueError naming what is missing or malformed."""
    top = tokenize(text)
    if len(top) != 1 or not isinstance(top[0], list) or top[0][:1] != ["define"]:
        raise ValueError("not a BDDL file: expected one (define ...) form")
    sections: dict[str, list[Sexp]] = {}
    problem_name = ""
    for group in top[0][1:]:
        if isinstance(group, list) and group and isinstance(group[0], str):
            if group[0] == "problem":
                problem_name = str(group[1])
            elif group[0].startswith(":"):
                sections[group[0][1:].lower()] = group[1:]
    for needed in ("language", "objects", "obj_of_interest"):
        if needed not in sections:
            raise ValueError(f"BDDL has no (:{needed} ...) section")
    regions = {}
    for region in sections.get("regions", []):
        if isinstance(region, list) and region and isinstance(region[0], str):
            target = next((r[1] for r in region[1:] if isinstance(r, list) and r[:1] == [":target"]), "")
            regions[region[0]] = str(target)
    return TaskSpec(
        problem_name=problem_name,
        language=" ".join(str(t) for t in sections["language"]),
        objects=_typed_list(sections["objects"]),
        fixtures=_typed_list(sections.get("fixtures", [])),
        regions=regions,
        obj_of_interest=tuple(str(t) for t in sections["obj_of_interest"]),
        goal=tuple(g for sub in sections.get("goal", []) for g in _flatten_goal(sub)),
        has_cost="cost" in sections,
    )


def read_bddl(path: str | Path) -> TaskSpec:
    return parse_bddl(Path(path).read_text(encoding="utf-8"))


def instruction_from_task_name(task_name: str) -> str:
    """The instruction the policies are prompted with, derived from the task's file name as LIBERO's benchmark
    does (`grab_language_from_filename`): underscores become spaces, LIBERO-90/10's `KITCHEN_SCENE3_` prefix is
    dropped."""
    name = Path(task_name).name
    name = name.removesuffix(".hdf5").removesuffix("_demo")
    if name[:1].isupper():  # LIBERO-90/10: drop the scene prefix, with LIBERO's exact offsets
        name = name[name.find("SCENE") + (8 if "SCENE10" in name else 7):]
    return " ".join(name.split("_")).removesuffix(".bddl")

