"""Errors a user sees as one line: which file, which demo, what is wrong."""

from __future__ import annotations

from pathlib import Path


class PremoverError(Exception):
    """An error whose message is meant for the user as it is, without a traceback."""


class InputError(PremoverError):
    """Bad input: a file (and optionally a demo in it) with a problem."""

    def __init__(self, path: str | Path, problem: str, demo: str | None = None):
        self.path = Path(path)
        self.demo = demo
        self.problem = problem
        where = f"{self.path}: {demo}" if demo else str(self.path)
        super().__init__(f"{where}: {problem}")


class ManifestError(PremoverError):
    """A manifest that is malformed or whose files do not match it."""
