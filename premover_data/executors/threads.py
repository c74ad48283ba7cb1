"""How many CPU threads a worker's torch kernels run: a fixed parameter of the stage, recorded with its outputs.

On the CPU a forward's float rounding depends on torch's intra-op thread count (a reduction split over more threads
adds in another order: a rollout's readiness moved by about 6e-8 between 1 and 2 threads, enough to move a commit
step). torch's own default is the core count, so the same inputs gave other bytes on another machine, under another
CPU affinity, or with another worker count (a local worker got cores/workers threads, a Ray actor --ray-cpus).
Every stage that runs torch (cache-hidden, train-heads, evaluate, rollout) therefore runs its kernels with the
config's `threads`, whatever the executor, the worker count or the machine, and restores the count when it is done
(a worker entered in the driver's own process leaves the driver as it was).

The default, 1, keeps workers x threads within the cores the process may use (by affinity) for any worker count up
to the core count: on a CPU, scale with workers, not threads. A GPU runs its kernels on the card; there the thread
count only sets the host's share.
"""

from __future__ import annotations

import contextlib
import os
from typing import Iterator

DEFAULT_THREADS = 1


def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity: a container's or taskset's limit), not the machine's."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def oversubscribed(workers: int, threads: int) -> str | None:
    """A note when `workers` x `threads` exceeds the usable cores (slower, the same bytes), else None."""
    cores = usable_cores()
    if workers * threads <= cores:
        return None
    return (f"{workers} worker(s) x {threads} torch thread(s) share the {cores} core(s) this process may use: slower, "
            f"the same bytes (lower --workers or --threads)")


@contextlib.contextmanager
def torch_threads(threads: int) -> Iterator[None]:
    """torch's intra-op thread count set to `threads` inside, restored after."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(before)
