"""Where jobs run: local processes by default, a Ray cluster when asked. Executors only schedule: every one calls
the same `fn(stage, state, job)` (the stage protocol's `execute`), inside `stage.worker()` entered once per worker
(a local process, a Ray actor) and closed there before it exits (GL contexts, a loaded backbone)."""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from typing import Any, Callable, Iterator

from premover_data.errors import ConfigError
from premover_data.parameters import check, param


class Executor(StrEnum):
    local = "local"  # this process (workers 1) or spawned local processes
    ray = "ray"  # a pool of Ray actors: on a local Ray, or on the cluster at --ray-address


@dataclass(frozen=True)
class RayOptions:
    """How a stage runs on Ray: where, and how much of the cluster one worker (an actor) holds."""

    address: str | None = param(None, "With --executor ray: auto or HOST:PORT joins a running cluster (every node "
                                      "with this repository, its .venv and the data folders at the same paths); "
                                      "default $RAY_ADDRESS, else a local Ray on 127.0.0.1.")
    actors: int = param(0, "With --executor ray: actors (workers); 0: as many as the cluster's CPUs, or GPUs for a "
                           "GPU stage, hold (at most one per job).", min=0)
    cpus: float = param(1.0, "With --executor ray: CPUs per actor.", min=0.0)
    gpus: float | None = param(None, "With --executor ray: GPUs per actor, a fraction to share one (0.5: two per "
                                     "GPU); default 1 for a stage on cuda, else 0.", min=0.0)

    def __post_init__(self):
        check(self)


@dataclass(frozen=True)
class Jobs:
    """Where a stage's jobs run, one config shared by every stage that runs jobs (`run`'s arguments)."""

    workers: int = param(1, "Local worker processes, each holding the stage's worker state (a GL context, a "
                                   "loaded backbone).", min=1)
    executor: Executor = param(Executor.local, "local (processes) or ray (a pool of Ray actors, each entering the "
                                               "stage's worker state once: see --ray-address).")
    ray: RayOptions = param(default_factory=RayOptions)  # its fields are options of their own (--ray-address, ...)

    def __post_init__(self):
        check(self)
        if self.executor != Executor.ray and self.ray != RayOptions():
            given = [f"--ray-{name}" for name, value in vars(self.ray).items()
                     if value != getattr(RayOptions(), name)]
            raise ConfigError(f"{', '.join(given)}: options of --executor ray, given with --executor "
                              f"{self.executor}: add --executor ray, or leave them out")

    def kwargs(self) -> dict:
        """As `run` and the api functions take them."""
        return {"workers": self.workers, "executor": self.executor, "ray": self.ray}


def reach(executor: str, ray: RayOptions | None = None) -> None:
    """Make sure the executor can run jobs before anything is written: on Ray, the cluster joined (or a local Ray
    started), or one line within `executors.ray.CONNECT_TIMEOUT_S` seconds; nothing to do for local processes."""
    if executor == Executor.ray:
        from premover_data.executors.ray import connect

        connect((ray or RayOptions()).address)


def run(fn: Callable[[Any, Any, Any], Any], stage, jobs: list, *, executor: str = Executor.local, workers: int = 1,
        ray: RayOptions | None = None, facts: dict | None = None) -> Iterator[Any]:
    """Results of `fn(stage, state, job)` for every job, as they complete. `facts` receives what the executor
    learns about the run (on Ray: the actors and the jobs each node ran), for meta/run.json."""
    facts = {} if facts is None else facts
    if executor == Executor.local:
        from premover_data.executors.local import run_local

        facts.update(executor="local", workers=workers)
        return run_local(fn, stage, jobs, workers)
    if executor == Executor.ray:
        from premover_data.executors.ray import run_ray

        return run_ray(fn, stage, jobs, ray or RayOptions(), facts)
    raise ConfigError(f"unknown executor {executor!r}; choose from {', '.join(Executor)}")
