"""The same shards, byte for byte, whichever executor schedules them; a crashed local worker costs a rerun."""

import contextlib
import os

import pytest

from premover_data import api, layout
from premover_data.io import sha256_file
from premover_data.stages.replay import ReplayConfig

CONFIG = ReplayConfig(frame_stride=10, fidelity_frames=0, demos_per_shard=1)


@pytest.fixture(scope="module")
def local_shards(demo_file, tmp_path_factory):
    out = tmp_path_factory.mktemp("local")
    api.replay(out, CONFIG, files=[demo_file], workers=1)
    return [sha256_file(layout.shard_path(out, s)) for s in (0, 1)]


def test_two_local_workers_write_the_same_bytes(demo_file, tmp_path, local_shards):
    result = api.replay(tmp_path, CONFIG, files=[demo_file], workers=2)
    assert result.shards == 2 and result.problems == ()
    assert [sha256_file(layout.shard_path(tmp_path, s)) for s in (0, 1)] == local_shards


@pytest.mark.xdist_group("ray")  # with tests/test_ray_cluster.py: not beside its cluster
def test_ray_executor_on_a_local_cluster(demo_file, tmp_path, local_shards):
    ray = pytest.importorskip("ray")
    try:
        result = api.replay(tmp_path, CONFIG, files=[demo_file], executor="ray")
        addresses = {node["NodeManagerAddress"] for node in ray.nodes()}
    finally:
        ray.shutdown()
    assert addresses == {"127.0.0.1"}  # the local Ray listens on the loopback address, not the network's
    assert result.shards == 2 and result.problems == ()
    assert [sha256_file(layout.shard_path(tmp_path, s)) for s in (0, 1)] == local_shards


def test_workers_close_their_gl_contexts_before_exit(demo_file, tmp_path):
    """A good `replay --workers 2` run: exit 0 and not one GL-context error from the workers' exit."""
    import subprocess
    import sys

    args = [sys.executable, "-m", "premover_data.cli.app", "replay", str(demo_file), "--out", str(tmp_path),
            "--frame-stride", "20", "--fidelity-frames", "0", "--demos-per-shard", "1", "--workers", "2"]
    done = subprocess.run(args, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert "EGL" not in done.stderr and "Exception ignored" not in done.stderr, done.stderr[-2000:]


class AbortOnce:
    """Four jobs; job 1 aborts its process the first time it runs, as a native crash would (heap corruption in a
    GL driver was seen once in CI)."""

    name = "abort-once"

    def __init__(self, flag):
        self.flag = flag

    def worker(self):
        return contextlib.nullcontext()


def abort_once(stage, state, job):
    if job == 1 and not stage.flag.exists():
        stage.flag.touch()
        os.abort()
    return job * 10


def test_a_local_worker_that_dies_costs_its_unfinished_jobs_a_rerun_not_the_run(tmp_path, capfd):
    from premover_data.executors.local import WorkerDied, run_local

    results = list(run_local(abort_once, AbortOnce(tmp_path / "crashed"), [0, 1, 2, 3], workers=2))
    assert sorted(results) == [0, 10, 20, 30]
    assert "abort-once: a worker process died (exit code -6); its " in capfd.readouterr().err
    with pytest.raises(WorkerDied, match=r"^a worker process died \(exit code -6\)$"):
        list(run_local(abort_once, AbortOnce(tmp_path / "again"), [0, 1, 2, 3], workers=2, retries=0))


def test_ray_actors_fill_the_cluster_by_cpus_or_by_gpus():
    from premover_data.executors.ray import actors_that_fit

    assert actors_that_fit({"CPU": 16.0}, cpus=1, gpus=0) == 16
    assert actors_that_fit({"CPU": 16.0, "GPU": 8.0}, cpus=1, gpus=1) == 8
    assert actors_that_fit({"CPU": 16.0, "GPU": 8.0}, cpus=1, gpus=0.5) == 16  # two actors share each GPU
    assert actors_that_fit({"CPU": 16.0, "GPU": 8.0}, cpus=4, gpus=0.5) == 4
    assert actors_that_fit({"CPU": 2.0}, cpus=1, gpus=1) == 0  # a GPU stage on a cluster without GPUs
