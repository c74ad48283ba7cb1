"""How a stage parameter is declared: once, as a field of the stage's config dataclass, with its default and its
help. The commands' options (cli/derive.py) and the params.yaml sections the DVC stages pass (`--params`) are derived
from these fields; nothing else writes a parameter's name, default or help again.

    frame_stride: int = param(4, "Replay every N-th recorded step.", min=1)

A list-valued field is a tuple (`tuple[int, ...]`); on the command line and in params.yaml it is written as
text: "0,2,5-7" for integers, "a,b" for names, "0,0.1" for numbers (`parse`)."""

from __future__ import annotations

import difflib
import math
import typing
from dataclasses import MISSING, asdict, field, fields
from enum import Enum
from typing import Any

from premover_data.errors import ConfigError
from premover_data.recipes import Recipe


def param(default: Any = MISSING, help: str = "", *, flag: str | None = None, min: float | None = None,
          repeat: bool = False, cli: bool = True, default_factory: Any = MISSING, added: bool = False,
          execution: bool = False):
    """A config field with what its command-line option needs: `help`; `flag`, the option's name where it is not
    the field's (`--protocol` for `protocols`); `min`, the smallest value accepted; `repeat`, a tuple of paths
    given as a repeatable option; `cli=False`, a field no command offers (set in code only); `added`, a field
    that came after outputs were made without it: at its default it is left out of the record (`recorded`), so
    those outputs keep their bytes, and any other value is recorded and fingerprinted; `execution`, a field of how
    a run goes, never of what it makes (a test shows the bytes equal either way): never recorded, as --workers is
    not, so a run resumes under another value."""
    return field(default=default, default_factory=default_factory,
                 metadata={"help": help, "flag": flag, "min": min, "repeat": repeat, "cli": cli, "added": added,
                           "execution": execution})


def recorded(config) -> dict[str, Any]:
    """What an output records of its config (meta/info.json, each file's metadata, the fingerprint): every field,
    but an `added` one at its default and an `execution` one."""
    out = asdict(config)
    for f in fields(config):
        if f.metadata.get("execution") or (f.metadata.get("added") and getattr(config, f.name) == f.default):
            del out[f.name]
    return out


# Parameters several stages share, declared here once.
SEED_HELP = "Seed: same inputs, parameters and seed give the same bytes."


def seed(default: int = 0):
    return param(default, SEED_HELP)


def device(default: str = "auto"):
    return param(default, "auto (cuda when available), cpu, cuda, cuda:1, ...")


def threads(default: int):
    return param(default, "torch's CPU threads per worker (a local process, a Ray actor, this process): fixed and "
                          "recorded, because a CPU forward's rounding depends on it; the same value gives the same "
                          "bytes whichever executor, worker count or machine. On a CPU scale with --workers.", min=1)


def recipe():
    return param(Recipe.v1, "The paper's recipe: v1 (the first version's, the default) or v2 (the revision's, arXiv "
                            "2605.12160: recipes.py says what it changes in this stage).", added=True)


def splits():
    return param((), "The splits to process, each whole or as NAME:N (the first N demos of each task), e.g. "
                     "train,calibration,evaluation:3 (the real pipelines: evaluation episodes are rollout initial "
                     "states, a few suffice offline). Empty: all.")


def int_list(text: str) -> tuple[int, ...]:
    """'0,2,5-7' -> (0, 2, 5, 6, 7); a reversed range ('7-5') is one line, never read as nothing."""
    out: list[int] = []
    try:
        for part in filter(None, (p.strip() for p in text.split(","))):
            if "-" in part:
                a, b = map(int, part.split("-", 1))
                if b < a:
                    raise ConfigError(f"{part} is a reversed range (write {b}-{a})")
                out.extend(range(a, b + 1))
            else:
                out.append(int(part))
    except ValueError:
        raise ConfigError("not a list of integers and ranges such as 0,2,5-7") from None
    return tuple(out)


def int_text(values: tuple[int, ...]) -> str:
    """(0, 2, 5, 6, 7) -> '0,2,5-7': int_list's inverse, for a default shown in --help."""
    runs: list[list[int]] = []
    for v in values:
        if runs and v == runs[-1][-1] + 1:
            runs[-1].append(v)
        else:
            runs.append([v])
    return ",".join(str(r[0]) if len(r) == 1 else f"{r[0]}-{r[-1]}" for r in runs)


def str_list(text: str) -> tuple[str, ...]:
    return tuple(filter(None, (p.strip() for p in text.split(","))))


def float_list(text: str) -> tuple[float, ...]:
    """'0,0.1,0.2' -> (0.0, 0.1, 0.2)."""
    try:
        return tuple(float(p) for p in str_list(text))
    except ValueError:
        raise ConfigError("not a list of numbers such as 0,0.1,0.2") from None


LIST_PARSERS = {int: int_list, str: str_list, float: float_list}


def flag(f) -> str:
    """A config field's command-line option, as a message names it (`--protocol` for `protocols`)."""
    return f.metadata.get("flag") or f"--{f.name.replace('_', '-')}"


def check(config) -> None:
    """Every field of a config checked against its declaration, each bad value one line (the CLI's exit 2) before any
    work, whether the config came from the command line, a params.yaml section or Python: an Enum field is coerced
    from its value (a CLI string, a params.yaml entry); a number is finite, whole where it is an int, and at least
    its `min`; a list repeats no value, and is empty only where its default is (an empty default means "all" or
    "none": `--seeds`, `--top-k`, `--splits`). Call from the config dataclass's __post_init__ (frozen: a coerced
    value is set in place)."""
    hints = typing.get_type_hints(type(config))
    for f in fields(config):
        kind, value, name = hints[f.name], getattr(config, f.name), flag(f)
        if isinstance(kind, type) and issubclass(kind, Enum):
            try:
                object.__setattr__(config, f.name, kind(value))
            except ValueError:
                close = difflib.get_close_matches(str(value), [m.value for m in kind], n=2)
                raise ConfigError(f"{f.name.replace('_', '-')} must be one of {', '.join(m.value for m in kind)}, "
                                  f"not {value!r}" + (f" (did you mean {' or '.join(close)}?)" if close else "")
                                  ) from None
        elif kind in (int, float):
            whole = isinstance(value, int) and not isinstance(value, bool)
            if not (whole or kind is float and isinstance(value, float)):
                raise ConfigError(f"{name} {value!r}: not {'a whole number' if kind is int else 'a number'}")
            if not math.isfinite(value):
                raise ConfigError(f"{name} {value}: not a finite number")
            least = f.metadata.get("min")
            if least is not None and value < least:
                raise ConfigError(f"{name} {value}: must be at least {least:g}")
        elif typing.get_origin(kind) is tuple:
            values = tuple(value)
            repeated = [v for i, v in enumerate(values) if v in values[:i]]
            if repeated:
                raise ConfigError(f"{name} {','.join(map(str, values))}: repeats {repeated[0]} (each value once)")
            default = f.default if f.default is not MISSING else f.default_factory()
            if not values and default:
                raise ConfigError(f"{name}: empty; give at least one value (default: {','.join(map(str, default))})")
            if any(isinstance(v, float) and not math.isfinite(v) for v in values):
                raise ConfigError(f"{name} {','.join(map(str, values))}: not finite numbers")
