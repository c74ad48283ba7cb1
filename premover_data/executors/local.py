"""Local processes. `spawn`, so each worker gets a fresh GL context instead of a forked copy of one."""

from __future__ import annotations

import multiprocessing as mp
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Callable, Iterable, Iterator, TypeVar

T = TypeVar("T")
R = TypeVar("R")


def run_local(fn: Callable[[T], R], items: Iterable[T], workers: int = 1) -> Iterator[R]:
    """Apply `fn` to each item, in this process when workers == 1, else in `workers` spawned processes.
    Results come back as they complete. `fn` must be a module-level function."""
    items = list(items)
    if workers <= 1 or len(items) <= 1:
        for item in items:
            yield fn(item)
        return
    with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn")) as pool:
        futures = [pool.submit(fn, item) for item in items]
        for future in as_completed(futures):
            yield future.result()
