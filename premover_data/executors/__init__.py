"""Where per-shard work runs: local processes by default, a Ray cluster when asked. Executors only schedule: the
stage's `run_shard` does the work, checks completion and writes its marker, whichever executor calls it."""

from __future__ import annotations

from typing import Callable, Iterable, Iterator, TypeVar

T = TypeVar("T")
R = TypeVar("R")
EXECUTORS = ("local", "ray")


def run(fn: Callable[[T], R], items: Iterable[T], executor: str = "local", workers: int = 1,
        num_gpus: float = 0.0) -> Iterator[R]:
    if executor == "local":
        from premover_data.executors.local import run_local

        return run_local(fn, items, workers)
    if executor == "ray":
        from premover_data.executors.ray import run_ray

        return run_ray(fn, items, num_gpus=num_gpus)
    raise ValueError(f"unknown executor {executor!r}; choose from {EXECUTORS}")
