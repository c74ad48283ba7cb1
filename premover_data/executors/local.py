"""Local processes. `spawn`, so each worker gets a fresh GL context instead of a forked copy of one; each worker
enters the stage's worker state once, pulls jobs from a queue until it gets the end marker, then closes the state
before it exits (a GL context left to the interpreter's exit raises EGL errors there)."""

from __future__ import annotations

import multiprocessing as mp
import os
import pickle
import queue
import sys
import traceback
from typing import Any, Callable, Iterator

from premover_data.executors.stopping import check, die_with_parent, parent_gone

from premover_data.executors.threads import usable_cores

# Mesa's software rasterizer (llvmpipe) and OpenMP's pool each start as many threads as there are cores in every
# process; with several workers that oversubscribes the cores, so each worker gets its share of the cores this
# process may use (its affinity) unless the user chose a number. torch's own kernels run the stage's fixed
# `threads` whatever this says (executors/threads.py): their rounding depends on it.
THREAD_VARIABLES = ("LP_NUM_THREADS", "OMP_NUM_THREADS")
JOIN_TIMEOUT_S = 5.0  # a stopped worker's grace before SIGKILL


def worker_env(workers: int) -> dict[str, str]:
    if workers <= 1:
        return {}
    share = str(max(1, usable_cores() // workers))
    return {name: share for name in THREAD_VARIABLES if name not in os.environ}


def _portable(exc: BaseException) -> BaseException:
    """The exception itself when it survives pickling, else a RuntimeError carrying its traceback."""
    try:
        pickle.loads(pickle.dumps(exc))
        return exc
    except Exception:
        return RuntimeError("".join(traceback.format_exception(exc)))


def _worker(fn, stage, env: dict[str, str], todo, done, parent: int) -> None:
    die_with_parent()  # a driver killed outright takes its workers with it; Ctrl-C is the driver's to handle
    if parent_gone(parent):
        return
    os.environ.update(env)
    try:
        with stage.worker() as state:
            while (item := todo.get()) is not None:
                index, job = item
                try:
                    done.put((index, fn(stage, state, job), None))
                except BaseException as exc:  # reported to the driver, which stops the run
                    done.put((index, None, _portable(exc)))
                    return
    except BaseException as exc:  # the worker state could not start (or close): the driver stops with its error
        done.put((None, None, _portable(exc)))


class WorkerDied(RuntimeError):
    """A worker process exited without reporting (a native crash: a signal, an abort)."""


def run_local(fn: Callable, stage, jobs: list, workers: int = 1, retries: int = 1) -> Iterator[Any]:
    """`fn(stage, state, job)` for each job, in this process when workers == 1, else in `workers` spawned
    processes; results come back as they complete. When a worker process dies, the jobs without a result run
    again in a new pool, `retries` times: a stage's jobs are idempotent (a finished shard's marker makes it a skip),
    so a native crash in one process costs a rerun, not the run."""
    if workers <= 1 or len(jobs) <= 1:
        with stage.worker() as state:
            for job in jobs:
                yield fn(stage, state, job)
        return
    pending = dict(enumerate(jobs))
    try:
        for index, result in _pool(fn, stage, jobs, workers):
            del pending[index]
            yield result
    except WorkerDied as exc:
        if not retries:
            raise
        print(f"{stage.name}: {exc}; its {len(pending)} unfinished jobs run again in a new pool", file=sys.stderr)
        yield from run_local(fn, stage, list(pending.values()), workers, retries - 1)


def _pool(fn: Callable, stage, jobs: list, workers: int) -> Iterator[tuple[int, Any]]:
    ctx = mp.get_context("spawn")
    todo, done = ctx.Queue(), ctx.Queue()
    count = min(workers, len(jobs))
    for item in enumerate(jobs):
        todo.put(item)
    for _ in range(count):
        todo.put(None)
    procs = [ctx.Process(target=_worker, args=(fn, stage, worker_env(workers), todo, done, os.getpid()))
             for _ in range(count)]
    for proc in procs:
        proc.start()
    finished = False
    try:
        for _ in jobs:
            while True:
                try:
                    index, result, error = done.get(timeout=1.0)
                    break
                except queue.Empty:
                    check()  # a stop whose first raise a __del__ swallowed
                    dead = [p.exitcode for p in procs if p.exitcode not in (None, 0)]
                    if dead:
                        raise WorkerDied(f"a worker process died (exit code {dead[0]})") from None
            if error is not None:
                raise error
            yield index, result
        finished = True
    finally:  # stopped, or an error: the workers end now (SIGTERM, then SIGKILL for one that lingers)
        for proc in procs:
            if not finished:
                proc.terminate()
        for proc in procs:
            proc.join(timeout=None if finished else JOIN_TIMEOUT_S)
            if proc.is_alive():
                proc.kill()
                proc.join()
