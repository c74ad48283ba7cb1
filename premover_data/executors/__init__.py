"""Where jobs run: local processes by default, a Ray cluster when asked. Executors only schedule: every one calls
the same `fn(stage, state, job)` (the stage protocol's `execute`), inside `stage.worker()` entered once per worker
(a local process, a Ray actor) and closed there before it exits (GL contexts, a loaded backbone)."""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from typing import Any, Callable, Iterator


class Executor(StrEnum):
    local = "local"  # this process (workers 1) or spawned local processes
    ray = "ray"  # a pool of Ray actors: on a local Ray, or on the cluster at --ray-address


@dataclass(frozen=True)
class RayOptions:
    """How a stage runs on Ray: where, and how much of the cluster one worker (an actor) holds."""

    address: str | None = None  # None: $RAY_ADDRESS, else a local Ray on 127.0.0.1; "auto" or HOST:PORT: join it
    actors: int = 0  # 0: as many as the cluster's CPUs (GPUs, for a GPU stage) hold, at most one per job
    cpus: float = 1.0  # per actor
    gpus: float | None = None  # per actor (a fraction shares a GPU); None: the stage's own (1 for a CUDA stage)


def run(fn: Callable[[Any, Any, Any], Any], stage, jobs: list, *, executor: str = Executor.local, workers: int = 1,
        ray: RayOptions | None = None, facts: dict | None = None) -> Iterator[Any]:
    """Results of `fn(stage, state, job)` for every job, as they complete. `facts` receives what the executor
    learns about the run (on Ray: the actors and the jobs each node ran), for meta/run.json."""
    from premover_data.errors import ConfigError

    facts = {} if facts is None else facts
    if executor == Executor.local:
        from premover_data.executors.local import run_local

        facts.update(executor="local", workers=workers)
        return run_local(fn, stage, jobs, workers)
    if executor == Executor.ray:
        from premover_data.executors.ray import run_ray

        return run_ray(fn, stage, jobs, ray or RayOptions(), facts)
    raise ConfigError(f"unknown executor {executor!r}; choose from {', '.join(Executor)}")
