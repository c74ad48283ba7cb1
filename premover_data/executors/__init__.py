"""Where jobs run: local processes by default, a Ray cluster when asked. Executors only schedule: every one calls
the same `fn(stage, state, job)` (the stage protocol's `execute`), inside `stage.worker()` entered in the process
that runs the jobs and closed there before it exits (GL contexts, a loaded backbone)."""

from __future__ import annotations

from enum import StrEnum
from typing import Any, Callable, Iterator


class Executor(StrEnum):
    local = "local"  # this process (workers 1) or spawned local processes
    ray = "ray"  # Ray tasks on $RAY_ADDRESS, else a local Ray


def run(fn: Callable[[Any, Any, Any], Any], stage, jobs: list, *, executor: str = Executor.local, workers: int = 1,
        num_gpus: float = 0.0) -> Iterator[Any]:
    """Results of `fn(stage, state, job)` for every job, as they complete."""
    from premover_data.errors import ConfigError

    if executor == Executor.local:
        from premover_data.executors.local import run_local

        return run_local(fn, stage, jobs, workers)
    if executor == Executor.ray:
        from premover_data.executors.ray import run_ray

        return run_ray(fn, stage, jobs, num_gpus=num_gpus)
    raise ConfigError(f"unknown executor {executor!r}; choose from {', '.join(Executor)}")
