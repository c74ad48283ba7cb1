"""How the instruction arrives during an episode (`--delivery`): the first paper's token clock, or words, as the
revision delivers them (arXiv 2605.12160, Appendix D).

- `tokens` (the default): one token every `--steps-per-token` simulator steps (rollout/clock.py's StreamingClock).
- `typing:WPM`, `speaking:WPM`: a uniform word stream at WPM words a minute (the revision: typing 50, the median
  of Dhakal et al.'s participants; speaking 150, Fair-Speech's active-speech median): word i (0-based) arrives
  i * 60 / WPM s after the clock starts, the last of W at (W - 1) 60 / WPM s.
- `schedule:FILE`: recorded per-word arrival times (a speech recogniser's word timestamps: each word's end), JSON
  `{"instructions": {"<instruction>": [{"word": "pick", "time": 0.42}, ...]}}`, the words those of the
  instruction in order, the times in seconds, non-decreasing.
- `hypotheses:FILE`: a streaming recogniser's hypotheses as they changed (the speech stage's `hypotheses.json`, its
  format in language/hypotheses.py): the visible text at a check is the latest hypothesis by then, revisions
  included (a word can change, the text can shrink), the final one from the end of the audio. What a hypothesis
  conveys of the instruction (the noun-triggered start, the scripted policy's grounding): language/hypotheses.py.

A word is visible at the first prefix check at or after its arrival; checks are the control steps, at
POLICY_HZ (simulated time: deterministic, the same bytes on any machine). The visible text is the instruction's
first k words, as the prompt cleans it (a hypotheses delivery's: the recogniser's text).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path

from premover_data.backbones.prompts import clean
from premover_data.errors import ConfigError
from premover_data.language.hypotheses import instruction_key, read_hypotheses, word_key
from premover_data.paper import POLICY_HZ
from premover_data.rollout.clock import SimulatedTime, StreamingClock

KINDS = ("tokens", "typing", "speaking", "schedule", "hypotheses")


def instruction_words(instruction: str) -> list[str]:
    """The words the delivery reveals: the prompt's cleaned instruction, split on whitespace."""
    return clean(instruction).split()


@dataclass(frozen=True)
class Delivery:
    kind: str = "tokens"
    wpm: Fraction | None = None
    file: str | None = None
    schedule: dict[str, tuple[Fraction, ...]] = field(default_factory=dict, compare=False, repr=False)
    heard: dict[str, tuple[tuple[Fraction, str], ...]] = field(default_factory=dict, compare=False, repr=False)

    @classmethod
    def parse(cls, text: str) -> "Delivery":
        """`tokens`, `typing:WPM`, `speaking:WPM` or `schedule:FILE`; anything else is one line."""
        kind, _, value = str(text).partition(":")
        if kind == "tokens" and not value:
            return cls()
        if kind in ("typing", "speaking"):
            try:
                wpm = Fraction(value)
            except (ValueError, ZeroDivisionError):
                wpm = None
            if wpm is None or wpm <= 0:
                raise ConfigError(f"--delivery {text}: {kind} takes a positive rate in words a minute, e.g. "
                                  f"{kind}:{50 if kind == 'typing' else 150}")
            return cls(kind, wpm=wpm)
        if kind == "schedule" and value:
            return cls(kind, file=value, schedule=read_schedule(Path(value)))
        if kind == "hypotheses" and value:
            return cls(kind, file=value, heard=read_hypotheses(Path(value)))
        raise ConfigError(f"--delivery {text}: one of tokens, typing:WPM, speaking:WPM, schedule:FILE, "
                          f"hypotheses:FILE")

    @property
    def unit(self) -> str:
        """What a prefix update reveals: a token, a word, or a recogniser's next hypothesis."""
        return {"tokens": "tokens", "hypotheses": "hypotheses"}.get(self.kind, "words")

    def describe(self) -> dict:
        """As the rollout's meta/info.json records it."""
        out = {"kind": self.kind, "unit": self.unit, "clock": "simulated at the control rate",
               "policy_hz": POLICY_HZ}
        if self.wpm is not None:
            out["wpm"] = float(self.wpm)
        if self.file is not None:
            out["file"] = self.file
        return out

    def arrivals(self, instruction: str) -> tuple[Fraction, ...]:
        """Each word's (or hypothesis's) arrival, in seconds after the clock starts (a words delivery)."""
        words = instruction_words(instruction)
        if self.wpm is not None:
            return tuple(Fraction(60 * i) / self.wpm for i in range(len(words)))
        if self.kind == "hypotheses":
            return tuple(t for t, _ in self.hypotheses(instruction))
        return self.timed(self.schedule, instruction)

    def hypotheses(self, instruction: str) -> tuple[tuple[Fraction, str], ...]:
        """A hypotheses delivery's (time, text) for the instruction: every partial, then the final one."""
        return self.timed(self.heard, instruction)

    def timed(self, table: dict, instruction: str):
        """The instruction's entry of a file's table; one line naming the file where it has none."""
        key = instruction_key(instruction)
        if key not in table:
            what = "hypotheses" if self.kind == "hypotheses" else "arrival times"
            raise ConfigError(f"--delivery {self.kind}:{self.file}: no {what} for the instruction {key!r}")
        return table[key]

    def clock(self, instruction: str, tokens: int, steps_per_token: int):
        """The episode's clock: the token clock over `tokens`, or a WordClock over the instruction's words."""
        return (StreamingClock(tokens, steps_per_token) if self.kind == "tokens"
                else WordClock(self.arrivals(instruction)))


def write_schedule(path: Path, arrivals: dict[str, list[float]]) -> None:
    """A schedule file (`schedule:FILE`) of each instruction's per-word arrival times, in seconds: what
    `read_schedule` reads back (the speech stage writes one from a recogniser's word times: stages/speech.py)."""
    from premover_data.io import write_json_atomic

    write_json_atomic(path, {"instructions": {instruction: [{"word": w, "time": t} for w, t in
                                                            zip(instruction_words(instruction), times, strict=True)]
                                              for instruction, times in sorted(arrivals.items())}})


def read_schedule(path: Path) -> dict[str, tuple[Fraction, ...]]:
    """A schedule file's arrival times by instruction (`instruction_key`: case and punctuation aside); one line naming
    the file and the problem on anything else."""
    try:
        document = json.loads(path.read_text(encoding="utf-8"))
        entries = document["instructions"]
        if not isinstance(entries, dict):
            raise TypeError("`instructions` is not a mapping")
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise ConfigError(f"--delivery schedule:{path}: not a delivery schedule ({exc.__class__.__name__}: "
                          f"{str(exc).splitlines()[0] if str(exc) else ''}); expected "
                          f'{{"instructions": {{"<instruction>": [{{"word": ..., "time": ...}}, ...]}}}}') from None
    out = {}
    for instruction, timed in entries.items():
        words = instruction_words(instruction)
        where = f"--delivery schedule:{path}: {instruction!r}"
        try:
            said = [word_key(str(w["word"])) for w in timed]
            times = [float(w["time"]) for w in timed]
        except (TypeError, KeyError, ValueError):
            raise ConfigError(f"{where}: each entry needs a word and a time") from None
        if said != [word_key(w) for w in words]:
            raise ConfigError(f"{where}: its {len(said)} timed words are not the instruction's {len(words)}")
        if any(not math.isfinite(t) or t < 0 for t in times) or any(b < a for a, b in zip(times, times[1:])):
            raise ConfigError(f"{where}: the times must be finite, at least 0 and non-decreasing")
        out[instruction_key(instruction)] = tuple(Fraction(t) for t in times)
    return out


@dataclass(frozen=True)
class WordClock(SimulatedTime):
    """Words arriving at given times, checked at every control step (POLICY_HZ): the interface of
    rollout/clock.py's StreamingClock, counted in words."""

    arrival_s: tuple[Fraction, ...]  # per word, seconds after the clock starts, non-decreasing

    @property
    def units(self) -> int:
        return len(self.arrival_s)

    def visible(self, step: int) -> int:
        """Words visible at `step`: those arrived by the check at step / POLICY_HZ s."""
        now = Fraction(max(step, 0)) / Fraction(POLICY_HZ)
        return sum(t <= now for t in self.arrival_s)

    @property
    def complete_at(self) -> int:
        """The first step whose check sees every word: the typing window."""
        return math.ceil(self.arrival_s[-1] * Fraction(POLICY_HZ)) if self.arrival_s else 0

    def horizon(self, acting_budget: int) -> int:
        return self.complete_at + acting_budget

    @staticmethod
    def seconds(steps: int) -> float:
        return steps / POLICY_HZ
