"""Local processes. `spawn`, so each worker gets a fresh GL context instead of a forked copy of one."""

from __future__ import annotations

import multiprocessing as mp
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Callable, Iterable, Iterator, TypeVar

T = TypeVar("T")
R = TypeVar("R")

# Mesa's software rasterizer (llvmpipe) runs as many threads as there are cores in every process; with several
# workers that oversubscribes the cores, so each worker gets its share unless the user chose a number.
SOFTWARE_GL_THREADS = "LP_NUM_THREADS"


def _set_env(env: dict[str, str]) -> None:
    os.environ.update(env)


def worker_env(workers: int) -> dict[str, str]:
    if workers <= 1 or SOFTWARE_GL_THREADS in os.environ:
        return {}
    return {SOFTWARE_GL_THREADS: str(max(1, (os.cpu_count() or 1) // workers))}


def run_local(fn: Callable[[T], R], items: Iterable[T], workers: int = 1) -> Iterator[R]:
    """Apply `fn` to each item, in this process when workers == 1, else in `workers` spawned processes.
    Results come back as they complete. `fn` must be a module-level function."""
    items = list(items)
    if workers <= 1 or len(items) <= 1:
        for item in items:
            yield fn(item)
        return
    with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"), initializer=_set_env,
                             initargs=(worker_env(workers),)) as pool:
        futures = [pool.submit(fn, item) for item in items]
        for future in as_completed(futures):
            yield future.result()
