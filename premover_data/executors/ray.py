"""An existing Ray cluster (or a local one started on demand): the same per-job function as a Ray task.

Connects to `$RAY_ADDRESS` when set (`ray start --head` on the cluster, then run from any node), else starts a local
Ray. Each job is a task with one CPU (and `num_gpus` GPUs), retried on worker failure; a retried job redoes only
its own files, as the completion markers guarantee. A task enters the stage's worker state for its one job and
closes it before returning, so nothing is left to a Ray worker's exit.
"""

from __future__ import annotations

import os
from typing import Any, Callable, Iterator


def _task(fn, stage, job):
    with stage.worker() as state:
        return fn(stage, state, job)


def run_ray(fn: Callable, stage, jobs: list, num_cpus: float = 1.0, num_gpus: float = 0.0,
            max_retries: int = 2) -> Iterator[Any]:
    import ray

    if not ray.is_initialized():
        ray.init(address=os.environ.get("RAY_ADDRESS"), log_to_driver=False, include_dashboard=False,
                 runtime_env={"env_vars": {"MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}})
    task = ray.remote(num_cpus=num_cpus, num_gpus=num_gpus, max_retries=max_retries)(_task)
    pending = [task.remote(fn, stage, job) for job in jobs]
    while pending:
        ready, pending = ray.wait(pending, num_returns=1)
        yield ray.get(ready[0])
