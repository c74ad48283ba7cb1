"""An existing Ray cluster (or a local one started on demand): the same per-shard function as a Ray task.

Connects to `$RAY_ADDRESS` when set (`ray start --head` on the cluster, then run from any node), else starts a local
Ray. Each shard is a task with one CPU (and `num_gpus` GPUs), retried on worker failure; a retried shard redoes only
its own files, as the completion markers guarantee.
"""

from __future__ import annotations

import os
from typing import Callable, Iterable, Iterator, TypeVar

T = TypeVar("T")
R = TypeVar("R")


def run_ray(fn: Callable[[T], R], items: Iterable[T], num_cpus: float = 1.0, num_gpus: float = 0.0,
            max_retries: int = 2) -> Iterator[R]:
    import ray

    if not ray.is_initialized():
        ray.init(address=os.environ.get("RAY_ADDRESS"), log_to_driver=False, include_dashboard=False,
                 runtime_env={"env_vars": {"MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}})
    task = ray.remote(num_cpus=num_cpus, num_gpus=num_gpus, max_retries=max_retries)(fn)
    pending = [task.remote(item) for item in items]
    while pending:
        ready, pending = ray.wait(pending, num_returns=1)
        yield ray.get(ready[0])
