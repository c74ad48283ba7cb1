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
POLICY_HZ (simulated time: deterministic, the same bytes on any machine). A word clock starts where the revision's
does (App. D) and the host clock starts: at the first control tick after the resets, so the 10 settle steps are on
it and words arrive during them (at 150 WPM, 2 words are visible at the first step); the token clock starts after them,
as the first paper's. The visible text is the instruction's first k words, as the prompt cleans it (a hypotheses
delivery's: the recogniser's text).
"""

from __future__ import annotations

import difflib
import json
import math
from dataclasses import dataclass, field, replace
from fractions import Fraction
from pathlib import Path
from typing import ClassVar

from premover_data.backbones.prompts import clean
from premover_data.errors import ConfigError
from premover_data.language.hypotheses import instruction_key, read_hypotheses, revised, word_key
from premover_data.paper import POLICY_HZ
from premover_data.rollout.clock import SimulatedTime, StreamingClock
from premover_data.schema import HEARD, Columns

def instruction_words(instruction: str) -> list[str]:
    """The words the delivery reveals: the prompt's cleaned instruction, split on whitespace."""
    return clean(instruction).split()


def token_prefixes(instruction: str, tokenizer) -> list[str]:
    """The visible text after 0, 1, ..., n tokens: the prompt's cleaned instruction cut at each token's end."""
    text = clean(instruction)
    return ["", *(text[:end].strip() for _, end in tokenizer.encode(text, add_bos=False).spans)]


def word_prefixes(instruction: str) -> list[str]:
    """The visible text after 0, 1, ..., n words."""
    words = instruction_words(instruction)
    return ["", *(" ".join(words[:k]) for k in range(1, len(words) + 1))]


DELIVERIES: dict[str, type["Delivery"]] = {}  # name -> class, filled as each kind is defined below


@dataclass(frozen=True)
class Delivery:
    """How the instruction arrives: a registered kind (`name`, the text before `:` in `--delivery`), each class
    carrying what differs: what it reads from its value, what a prefix update reveals (`unit`), the visible texts,
    the clock. `recognised`: the visible text is a recogniser's, not the instruction's (its rows carry
    schema.HEARD, `columns`, and its episodes need the instruction's hearing)."""

    name: ClassVar[str]
    unit: ClassVar[str] = "words"
    recognised: ClassVar[bool] = False
    columns: ClassVar[tuple[Columns, ...]] = ()  # what its episodes add to schema.ROLLOUT_EPISODES
    example: ClassVar[str]  # the `--delivery` form, for messages

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        if "name" in cls.__dict__:  # a kind, not a family of kinds (Rate, FromFile)
            DELIVERIES[cls.name] = cls

    @classmethod
    def kind(cls, text: str) -> type["Delivery"]:
        """The kind `text` names (`tokens`, `typing:WPM`, `speaking:WPM`, `schedule:FILE` or `hypotheses:FILE`),
        its value checked as far as it can be without reading a file; anything else is one line, with the close
        names."""
        name, _, value = str(text).partition(":")
        if name not in DELIVERIES:
            raise unknown(text, difflib.get_close_matches(name, DELIVERIES, n=2))
        DELIVERIES[name].check(value, text)
        return DELIVERIES[name]

    @classmethod
    def parse(cls, text: str) -> "Delivery":
        """The delivery `text` names, its file (if it has one) read."""
        return cls.kind(text).of(str(text).partition(":")[2], text)

    @classmethod
    def check(cls, value: str, text: str) -> None:
        """Refuse a bad value (the text after the name's `:`; `text`: the whole, for messages) in one line."""
        cls.of(value, text)

    @classmethod
    def of(cls, value: str, text: str) -> "Delivery":
        """The delivery from the text after its name's `:`."""
        raise NotImplementedError(cls.name)

    def row(self, record) -> dict:
        """What an episode's row adds (`columns`; `record`: its EpisodeRecord)."""
        return {}

    def describe(self) -> dict:
        """As the rollout's meta/info.json records it."""
        return {"kind": self.name, "unit": self.unit, "clock": "simulated at the control rate", "policy_hz": POLICY_HZ}

    def recorded(self) -> dict | None:
        """What the rollout's meta/info.json records of it (None: the first paper's default, recorded by absence)."""
        return self.describe()

    def prefixes(self, instruction: str, tokenizer) -> list[str]:
        """The visible text after 0, 1, ..., n units."""
        return word_prefixes(instruction)

    def committed_on(self, units: int) -> str:
        """What a film's caption says a commit saw."""
        return f"{units} {self.unit} typed"

    def arrivals(self, instruction: str) -> tuple[Fraction, ...]:
        """Each unit's arrival, in seconds after the clock starts (a words delivery)."""
        raise NotImplementedError(self.name)

    def clock(self, instruction: str, tokens: int, steps_per_token: int):
        """The episode's clock: a WordClock over the instruction's units (the token clock counts steps instead)."""
        return WordClock(self.arrivals(instruction))


@dataclass(frozen=True)
class Tokens(Delivery):
    """The first paper's token clock: one token every `--steps-per-token` steps."""

    name: ClassVar[str] = "tokens"
    unit: ClassVar[str] = "tokens"
    example: ClassVar[str] = "tokens"

    @classmethod
    def of(cls, value: str, text: str) -> "Tokens":
        if value:
            raise unknown(text)
        return cls()

    def recorded(self) -> None:
        return None

    def prefixes(self, instruction: str, tokenizer) -> list[str]:
        return token_prefixes(instruction, tokenizer)

    def clock(self, instruction: str, tokens: int, steps_per_token: int):
        return StreamingClock(tokens, steps_per_token)


@dataclass(frozen=True)
class Rate(Delivery):
    """A uniform word stream at `wpm` words a minute: word i arrives i * 60 / WPM s after the clock starts."""

    wpm: Fraction = Fraction(0)

    @classmethod
    def of(cls, value: str, text: str) -> "Rate":
        try:
            wpm = Fraction(value)
        except (ValueError, ZeroDivisionError):
            wpm = None
        if wpm is None or wpm <= 0:
            raise ConfigError(f"--delivery {text}: {cls.name} takes a positive rate in words a minute, e.g. "
                              f"{cls.name}:{cls.typical}")
        return cls(wpm=wpm)

    def describe(self) -> dict:
        return {**super().describe(), "wpm": float(self.wpm)}

    def arrivals(self, instruction: str) -> tuple[Fraction, ...]:
        return tuple(Fraction(60 * i) / self.wpm for i in range(len(instruction_words(instruction))))


@dataclass(frozen=True)
class Typing(Rate):
    name: ClassVar[str] = "typing"
    example: ClassVar[str] = "typing:WPM"
    typical: ClassVar[int] = 50  # the revision's: the median of Dhakal et al.'s participants


@dataclass(frozen=True)
class Speaking(Rate):
    name: ClassVar[str] = "speaking"
    example: ClassVar[str] = "speaking:WPM"
    typical: ClassVar[int] = 150  # the revision's: Fair-Speech's active-speech median


@dataclass(frozen=True)
class FromFile(Delivery):
    """A delivery read from a file once, its entries keyed by instruction (`instruction_key`)."""

    file: str = ""
    table: dict = field(default_factory=dict, compare=False, repr=False)
    recogniser: str = ""  # who heard the words, where the file names it (the speech stage's do)
    missing: ClassVar[str] = "arrival times"

    @classmethod
    def check(cls, value: str, text: str) -> None:
        if not value:
            raise unknown(text)

    @classmethod
    def of(cls, value: str, text: str) -> "FromFile":
        cls.check(value, text)
        table = cls.read(Path(value))  # a file that is none of this kind: one line here
        recogniser = json.loads(Path(value).read_text(encoding="utf-8")).get("recogniser", "")
        return cls(file=value, table=table, recogniser=str(recogniser))

    def describe(self) -> dict:
        heard_by = {"recogniser": self.recogniser} if self.recogniser else {}
        return {**super().describe(), "file": self.file, **heard_by}

    def timed(self, instruction: str):
        """The instruction's entry of the file's table; one line naming the file where it has none."""
        key = instruction_key(instruction)
        if key not in self.table:
            raise ConfigError(f"--delivery {self.name}:{self.file}: no {self.missing} for the instruction {key!r}")
        return self.table[key]


@dataclass(frozen=True)
class WordTimes(FromFile):
    """Recorded per-word arrival times (a speech recogniser's word timestamps): read_schedule's format."""

    name: ClassVar[str] = "schedule"
    example: ClassVar[str] = "schedule:FILE"

    @staticmethod
    def read(path: Path) -> dict:
        return read_schedule(path)

    def arrivals(self, instruction: str) -> tuple[Fraction, ...]:
        return self.timed(instruction)


@dataclass(frozen=True)
class Hypotheses(FromFile):
    """A streaming recogniser's hypotheses as they changed (language/hypotheses.py's format): the visible text at a
    check is the latest hypothesis by then, revisions included."""

    name: ClassVar[str] = "hypotheses"
    unit: ClassVar[str] = "hypotheses"
    recognised: ClassVar[bool] = True
    columns: ClassVar[tuple[Columns, ...]] = (HEARD,)
    example: ClassVar[str] = "hypotheses:FILE"
    missing: ClassVar[str] = "hypotheses"

    @staticmethod
    def read(path: Path) -> dict:
        return read_hypotheses(path)

    def hypotheses(self, instruction: str) -> tuple[tuple[Fraction, str], ...]:
        """(time, text) for the instruction: every partial, then the final one."""
        return self.timed(instruction)

    def prefixes(self, instruction: str, tokenizer) -> list[str]:
        """Nothing, then each hypothesis as the recogniser made it."""
        return ["", *(text for _, text in self.hypotheses(instruction))]

    def committed_on(self, units: int) -> str:
        return f"on hypothesis {units} heard"

    def row(self, record) -> dict:
        committed = record.commit_step >= 0
        return {"commit_text": record.commit_text, "final_text": record.final_text,
                "commit_revised": committed and revised(record.commit_text, record.final_text)}

    def arrivals(self, instruction: str) -> tuple[Fraction, ...]:
        return tuple(t for t, _ in self.hypotheses(instruction))


def unknown(text: str, close: list[str] = ()) -> ConfigError:
    return ConfigError(f"--delivery {text}: one of {', '.join(k.example for k in DELIVERIES.values())}"
                       + (f" (did you mean {' or '.join(close)}?)" if close else ""))


def write_schedule(path: Path, arrivals: dict[str, list[float]], recogniser: str = "") -> None:
    """A schedule file (`schedule:FILE`) of each instruction's per-word arrival times, in seconds: what
    `read_schedule` reads back (the speech stage writes one from a recogniser's word times, naming it:
    stages/speech.py)."""
    from premover_data.io import write_json_atomic

    write_json_atomic(path, {**({"recogniser": recogniser} if recogniser else {}),
                             "instructions": {instruction: [{"word": w, "time": t} for w, t in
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
    ticks_before: int = 0  # control ticks on the clock before step 0: the settle steps (`started_before`)

    @property
    def units(self) -> int:
        return len(self.arrival_s)

    def visible(self, step: int) -> int:
        """Words visible at `step`: those arrived by its check, (ticks_before + step) / POLICY_HZ s in."""
        now = Fraction(max(step, 0) + self.ticks_before) / Fraction(POLICY_HZ)
        return sum(t <= now for t in self.arrival_s)

    @property
    def complete_at(self) -> int:
        """The first step whose check sees every word: the typing window (what of it the settle ticks did not
        take)."""
        return max(math.ceil(self.arrival_s[-1] * Fraction(POLICY_HZ)) - self.ticks_before, 0) if self.arrival_s \
            else 0

    def started_before(self, ticks: int) -> "WordClock":
        """The revision's start (App. D): the clock runs from the first control tick after the resets, so the
        `ticks` settle steps are on it and words arrive during them."""
        return replace(self, ticks_before=ticks)
