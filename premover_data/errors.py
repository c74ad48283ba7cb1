"""Errors a user sees as one line (which file, which demo, what is wrong), and the one printed form of a problem.

Every user-facing error is a `PremoverError`: the CLI prints its message alone and exits 2; anything else is a bug
and keeps its traceback. `DemoProblem` is a bad input that does not stop a run: reported, skipped, counted.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

# Exit codes of every command.
EXIT_OK = 0  # every input good
EXIT_BUG = 1  # a traceback: a bug (or --debug)
EXIT_USAGE = 2  # a usage, configuration or input-folder error: nothing was run (Typer's own usage errors too)
EXIT_REJECTED = 3  # some inputs (files, demos) were rejected, the others processed: meta/report.json lists them


class PremoverError(Exception):
    """An error whose message is meant for the user as it is, without a traceback."""


class InputError(PremoverError):
    """Bad input: a file (and optionally a demo in it) with a problem."""

    def __init__(self, path: str | Path, problem: str, demo: str | None = None):
        self.path = Path(path)
        self.demo = demo
        self.problem = problem
        super().__init__(problem_line(self.path, demo, problem))

    def __reduce__(self):  # picklable across worker processes
        return type(self), (self.path, self.problem, self.demo)


class ManifestError(PremoverError):
    """A manifest that is malformed or whose files do not match it."""


class ArtifactError(PremoverError):
    """A stage output folder that is missing, unfinished, stale or of another stage or schema version."""


class ConfigError(PremoverError):
    """A parameter outside what the stage accepts."""


class SceneError(PremoverError):
    """The scene cannot be rebuilt (unresolvable assets, wrong state width, ...)."""


class ClusterError(PremoverError):
    """The cluster cannot run the jobs: unreachable, too small for one worker, or every worker lost."""


def problem_line(path: str | Path, demo: str | None, problem: str) -> str:
    return f"{path}: {demo}: {problem}" if demo else f"{path}: {problem}"


@dataclass(frozen=True)
class DemoProblem:
    """A demo (or a whole file, when `demo` is None) that could not be used, and why: reported and skipped."""

    path: Path
    demo: str | None
    problem: str

    def __str__(self) -> str:
        return problem_line(self.path, self.demo, self.problem)

    def to_json(self) -> dict:
        return {"file": str(self.path), "demo": self.demo, "problem": self.problem}

    @classmethod
    def from_json(cls, record: dict) -> "DemoProblem":
        return cls(Path(record["file"]), record["demo"], record["problem"])


def last_line(output: str) -> str:
    """The last non-blank line of a process's output, stripped: what a failed child process said last."""
    return ([line for line in output.splitlines() if line.strip()] or [""])[-1].strip()


def first_line(exc: BaseException) -> str:
    """The first line of an exception's message (its type's name when it has none)."""
    return (str(exc).strip().splitlines() or [type(exc).__name__])[0]
