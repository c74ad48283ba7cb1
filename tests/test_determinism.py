"""The same bytes whichever worker count or core count: cache-hidden and the rollout run as a user runs them (the
command line, in a process of their own, none of the tests' thread variables), on one core and on two (CPU
affinity, as a container's limit or taskset sets it), with one local worker and with two, give the shards of the
tests' own in-process run; each ran the torch thread count it records (`threads`, executors/threads.py), whatever
the cores. Without that, one worker on two cores ran torch's default of two threads and the rollout's premover
readiness moved by 6e-8 from its 8th forward on (measured). Ray's actors, on nodes limited to one core each:
tests/test_ray_cluster.py."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("lerobot")

from premover_data import api, paths  # noqa: E402
from premover_data.io import sha256_file  # noqa: E402
from premover_data.stages.rollout import RolloutConfig  # noqa: E402

CLI = [sys.executable, "-m", "premover_data.cli.app"]
ROLLOUT = dict(suite="libero_spatial", tasks=(0,), episodes=(15,), protocols=("full", "premover"), max_steps=5,
               steps_per_token=1, device="cpu", videos=0)


def two_cores() -> set[int]:
    cores = sorted(os.sched_getaffinity(0))
    assert len(cores) >= 2, f"this test compares one core with two; this process may use {cores}"
    return set(cores[:2])


def as_a_user(args: list[str], cores: set[int]) -> subprocess.CompletedProcess:
    """The command on `cores` only, with none of the thread variables the tests' workers set: torch's own default
    would follow the cores."""
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_NUM_THREADS", "LP_NUM_THREADS", "MKL_NUM_THREADS")}
    done = subprocess.run([*CLI, *map(str, args)], capture_output=True, text=True, timeout=900, env=env,
                          preexec_fn=lambda: os.sched_setaffinity(0, cores))
    assert done.returncode == 0, done.stderr[-3000:]
    return done


def digests(out: Path, *patterns: str) -> dict[str, str]:
    return {str(p.relative_to(out)): sha256_file(p) for pattern in patterns for p in sorted(out.glob(pattern))}


def recorded_threads(out: Path) -> int:
    return json.loads((out / paths.INFO).read_text())["config"]["threads"]


# (name, local workers, cores): one worker on two cores in the first tier (without the fixed count it ran torch's
# default of two threads: the case that differed), two workers sharing one core in the second (the rollout's only:
# cache-hidden's actors on one core each are the Ray cluster's test, tests/test_ray_cluster.py)
ONE_WORKER_TWO_CORES = ("1 worker, 2 cores", 1, 2)
CASES = [ONE_WORKER_TWO_CORES,
         pytest.param("2 workers, 1 core", 2, 1, marks=[pytest.mark.long, pytest.mark.slow(seconds=130)])]
CROWDED = "2 worker(s) x 1 torch thread(s) share the 1 core(s) this process may use"


def cores(count: int) -> set[int]:
    return set(sorted(two_cores())[:count])


@pytest.mark.slow
@pytest.mark.parametrize("name, workers, count", [ONE_WORKER_TWO_CORES])
def test_cache_hidden_gives_the_same_bytes_on_one_core_or_two_and_one_worker_or_two(
        cached, replayed, prefixes_dir, backbone_dir, tmp_path, name, workers, count):
    _, local, config = cached
    patterns = ("data/*.safetensors", "index/*.parquet")
    expected = digests(local, *patterns)
    assert len(expected) == 4 and recorded_threads(local) == 1
    done = as_a_user(["cache-hidden", replayed[1], prefixes_dir, "--checkpoint", backbone_dir, "--out", tmp_path,
                      "--batch-size", config.batch_size, "--workers", workers], cores(count))
    assert digests(tmp_path, *patterns) == expected and recorded_threads(tmp_path) == 1
    assert CROWDED not in done.stderr


@pytest.fixture(scope="module")
def rolled_here(heads_file, backbone_dir, tmp_path_factory):
    """The rollout in this process: the tests' thread variables, all its cores."""
    out = tmp_path_factory.mktemp("rolled_here")
    api.rollout(heads_file, out, RolloutConfig(checkpoint=str(backbone_dir), **ROLLOUT))
    assert recorded_threads(out) == 1
    return digests(out, "data/*.parquet")


@pytest.mark.slow
@pytest.mark.parametrize("name, workers, count", CASES)
def test_a_rollout_gives_the_same_bytes_on_one_core_or_two_and_one_worker_or_two(
        rolled_here, heads_file, backbone_dir, tmp_path, name, workers, count):
    assert len(rolled_here) == 2
    done = as_a_user(["rollout", heads_file, "--checkpoint", backbone_dir, "--suite", "libero_spatial", "--tasks", "0",
               "--episodes", "15", "--protocol", "full,premover", "--max-steps", 5, "--steps-per-token", 1,
                      "--device", "cpu", "--videos", 0, "--out", tmp_path, "--workers", workers], cores(count))
    assert digests(tmp_path, "data/*.parquet") == rolled_here and recorded_threads(tmp_path) == 1
    assert (CROWDED in done.stderr) == (workers > count)  # said, and the same bytes
    assert "full 0% premover 0% success" in done.stderr  # the bar's running success, per protocol


def test_the_thread_count_is_restored_after_a_stage_in_this_process(cached, replayed, prefixes_dir, tmp_path):
    """A worker entered in the driver's own process (one local worker) sets torch's count for its jobs only."""
    import dataclasses

    import torch

    _, _, config = cached
    before = torch.get_num_threads()
    torch.set_num_threads(3)
    try:
        api.cache_hidden(replayed[1], prefixes_dir, tmp_path, dataclasses.replace(config, threads=1))
        assert torch.get_num_threads() == 3
    finally:
        torch.set_num_threads(before)


def test_workers_share_the_cores_the_process_may_use_not_the_machines(monkeypatch):
    """Under an affinity limit (one core of two) the usable cores are one; the local workers' Mesa and OpenMP
    shares are cut from those."""
    from premover_data.executors import local, threads

    code = "from premover_data.executors.threads import usable_cores; import os; print(usable_cores(), os.cpu_count())"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                          preexec_fn=lambda: os.sched_setaffinity(0, {min(two_cores())}))
    assert done.stdout.split() == ["1", str(os.cpu_count())]
    monkeypatch.setattr(local, "usable_cores", lambda: 8)
    for name in local.THREAD_VARIABLES:
        monkeypatch.delenv(name, raising=False)
    assert local.worker_env(2) == {"LP_NUM_THREADS": "4", "OMP_NUM_THREADS": "4"} and local.worker_env(1) == {}
    monkeypatch.setattr(threads, "usable_cores", lambda: 2)
    assert threads.oversubscribed(2, 1) is None and threads.oversubscribed(1, 2) is None
    assert threads.oversubscribed(2, 2).startswith("2 worker(s) x 2 torch thread(s) share the 2 core(s) ")
