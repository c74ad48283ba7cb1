"""The same shards, byte for byte, whichever executor schedules them; a crashed local worker costs a rerun; on Ray
(a local one, on 127.0.0.1), each way a run can fail is the stage's own error or one line: a job that raises, a
worker state that cannot start, a job that kills its actor every time, an actor no node can hold, an address where
no cluster answers. (The two-node cluster and its faults: tests/test_ray_cluster.py, the second tier.)"""

import contextlib
import os
import subprocess
import sys
import time

import pytest

from premover_data import api, paths
from premover_data.errors import ClusterError, ConfigError
from premover_data.executors import RayOptions, run
from premover_data.io import sha256_file
from premover_data.stages.replay import ReplayConfig

CONFIG = ReplayConfig(frame_stride=10, fidelity_frames=0, demos_per_shard=1)


@pytest.fixture(scope="module")
def local_shards(demo_file, tmp_path_factory):
    out = tmp_path_factory.mktemp("local")
    api.replay(out, CONFIG, files=[demo_file], workers=1)
    return [sha256_file(paths.shard_path(out, s)) for s in (0, 1)]


def test_two_local_workers_write_the_same_bytes(demo_file, tmp_path, local_shards):
    result = api.replay(tmp_path, CONFIG, files=[demo_file], workers=2)
    assert result.shards == 2 and result.problems == ()
    assert [sha256_file(paths.shard_path(tmp_path, s)) for s in (0, 1)] == local_shards


ON_RAY = pytest.mark.xdist_group("ray")  # with the other tests that start Ray: one at a time


@pytest.fixture(scope="module")
def local_ray():
    """A local Ray (`executors/ray.py: connect`), this module's test stages pickled by value for its workers."""
    ray = pytest.importorskip("ray")
    from ray import cloudpickle

    from premover_data.executors.ray import connect

    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    connect(None)
    try:
        yield ray
    finally:
        ray.shutdown()
        cloudpickle.unregister_pickle_by_value(sys.modules[__name__])


@ON_RAY
def test_ray_executor_on_a_local_cluster(local_ray, demo_file, tmp_path, local_shards):
    result = api.replay(tmp_path, CONFIG, files=[demo_file], executor="ray")
    addresses = {node["NodeManagerAddress"] for node in local_ray.nodes()}
    assert addresses == {"127.0.0.1"}  # the local Ray listens on the loopback address, not the network's
    assert result.shards == 2 and result.problems == ()
    assert [sha256_file(paths.shard_path(tmp_path, s)) for s in (0, 1)] == local_shards


def test_workers_close_their_gl_contexts_before_exit(demo_file, tmp_path):
    """A good `replay --workers 2` run: exit 0 and not one GL-context error from the workers' exit."""
    import subprocess
    import sys

    args = [sys.executable, "-m", "premover_data.cli.app", "replay", str(demo_file), "--out", str(tmp_path),
            "--frame-stride", "20", "--fidelity-frames", "0", "--demos-per-shard", "1", "--workers", "2"]
    done = subprocess.run(args, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    assert "EGL" not in done.stderr and "Exception ignored" not in done.stderr, done.stderr[-2000:]


def test_a_ctrl_c_inside_robosuites_render_context_constructor_stops_at_the_next_check(monkeypatch):
    """The signal lands as robosuite's MjRenderContext.__init__ starts (its first line, by a trace function, not
    at a random point): the context is built whole, the stop is raised at the next check, and nothing is printed.
    Raised there, it left a context without `con` whose `__del__` printed a traceback (seen in CI's Ctrl-C test)."""
    import gc
    import signal

    from premover_data.executors import stopping
    from premover_data.sim.libero_env import quiet_robosuite  # the offscreen GL set up before robosuite's import

    quiet_robosuite()
    from robosuite.utils.binding_utils import MjRenderContext, MjRenderContextOffscreen, MjSim

    def signal_on_entry(frame, event, arg):
        if event == "call" and frame.f_code is MjRenderContext.__init__.__code__:
            signal.raise_signal(signal.SIGINT)
        return None

    sim = MjSim.from_xml_string("<mujoco><worldbody><geom size='0.1'/></worldbody></mujoco>")
    context = None
    with pytest.raises(stopping.Stopped) as stopped, stopping.stoppable():
        sys.settrace(signal_on_entry)
        try:
            context = MjRenderContextOffscreen(sim, device_id=-1)
        finally:
            sys.settrace(None)
        assert context.con is not None  # built whole
        stopping.check()
        pytest.fail("check() did not raise the stop")
    code = stopped.value.exit_code
    ignored = []  # what Python would print as "Exception ignored in ..."
    monkeypatch.setattr(sys, "unraisablehook", ignored.append)
    del context, sim, stopped  # the traceback too, which holds a half-built context's frame
    gc.collect()
    assert [repr(u.exc_value) for u in ignored] == [] and code == 130


LIBERO_RESET_STOPPED = """
import signal, sys
from premover_data.executors import stopping
from premover_data.rollout.tasks import suite_tasks
from premover_data.sim.libero_env import make_env
from robosuite.environments.base import MujocoEnv

env, resets = make_env(suite_tasks("libero_spatial")[0].bddl, camera_size=64), []
reset = MujocoEnv.reset
MujocoEnv.reset = lambda self: (resets.append(self), reset(self))[1]  # counted

def signal_in_reset(frame, event, arg):
    if event == "call" and frame.f_code is MujocoEnv._destroy_sim.__code__ and len(resets) == 1:
        signal.raise_signal(signal.SIGINT)
    return None

try:
    with stopping.stoppable():
        sys.settrace(signal_in_reset)
        env.reset()
        sys.settrace(None)
        print("resets", len(resets), flush=True)
        stopping.check()
except stopping.Stopped as stopped:
    print("stopped", stopped.exit_code, flush=True)
"""


def test_a_ctrl_c_inside_liberos_reset_is_held_for_the_next_check():
    """LIBERO's ControlEnv.reset retries in a `finally: continue`, which swallows any exception: a stop raised
    there was lost and the reset retried (forever, where the stop left it half-done: a Ctrl-C test's hang). The
    signal lands as the reset frees the old scene (by a trace function): robosuite's reset runs once, whole, and
    the next check raises the stop. In a process of its own, bounded, as a regression would hang."""
    done = subprocess.run([sys.executable, "-c", LIBERO_RESET_STOPPED], capture_output=True, text=True, timeout=300)
    assert done.stdout.split() == ["resets", "1", "stopped", "130"], (done.stdout, done.stderr[-2000:])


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


class Probe:
    """A stage as the executors see it (a name, a worker state, the per-job function below), failing on purpose:
    its worker state cannot start, or job `raise_on` raises, or job `die_on` kills its process every time."""

    name = "probe"
    num_gpus = 0.0

    def __init__(self, state_fails: bool = False, raise_on: int = -1, die_on: int = -1):
        self.state_fails, self.raise_on, self.die_on = state_fails, raise_on, die_on

    def worker(self):
        if self.state_fails:
            raise ConfigError("probe: the worker state cannot start (a checkpoint that does not load)")
        return contextlib.nullcontext()


def probe_job(stage, state, job):
    if job == stage.raise_on:
        raise ConfigError(f"probe: job {job} is bad input")
    if job == stage.die_on:
        os._exit(1)
    return job * 10


@pytest.mark.parametrize("executor", ["local", pytest.param("ray", marks=ON_RAY)])
@pytest.mark.parametrize("stage, error", [
    (Probe(raise_on=2), r"^probe: job 2 is bad input$"),
    (Probe(state_fails=True), r"^probe: the worker state cannot start \(a checkpoint that does not load\)$"),
], ids=["a raising job", "a worker state that cannot start"])
def test_a_failing_job_or_worker_state_stops_the_run_with_its_own_error(request, executor, stage, error):
    """The error itself, as the stage raised it (the CLI's one line), on either executor: not Ray's wrapper."""
    if executor == "ray":
        request.getfixturevalue("local_ray")
    with pytest.raises(ConfigError, match=error):
        list(run(probe_job, stage, [0, 1, 2, 3], executor=executor, workers=2))


@ON_RAY
def test_a_job_that_kills_its_actor_every_time_stops_the_run_after_its_attempts(local_ray):
    from premover_data.executors.ray import JOB_ATTEMPTS

    with pytest.raises(ClusterError, match=rf"^probe: job 1 was lost with its Ray actor {JOB_ATTEMPTS} times; "
                                           r"last: .*"):
        list(run(probe_job, Probe(die_on=1), [0, 1, 2], executor="ray", ray=RayOptions(actors=1)))


@ON_RAY
def test_an_actor_no_node_can_hold_is_one_line_before_any_actor_starts(local_ray):
    cpus = local_ray.cluster_resources()["CPU"]
    with pytest.raises(ClusterError, match=rf"^no node of the Ray cluster \({cpus:g} CPUs, 0 GPUs in all\) holds an "
                                           r"actor of 64 CPUs and 0 GPUs: lower --ray-cpus/--ray-gpus or add nodes$"):
        list(run(probe_job, Probe(), [0, 1], executor="ray", ray=RayOptions(cpus=64)))
    with pytest.raises(ClusterError, match=r"holds an actor of 1 CPUs and 2 GPUs"):  # a GPU stage, no GPU
        list(run(probe_job, Probe(), [0, 1], executor="ray", ray=RayOptions(gpus=2)))


@contextlib.contextmanager
def listener(kind: str):
    """A 127.0.0.1 port: nothing listening (`refused`), an HTTP server (`http`: a dashboard's port, any web
    server), or a socket that accepts and never answers (`silent`)."""
    import http.server
    import socket
    import threading

    if kind == "http":
        server = http.server.HTTPServer(("127.0.0.1", 0), http.server.SimpleHTTPRequestHandler)
        thread = threading.Thread(target=server.serve_forever, daemon=True)
        thread.start()
        try:
            yield server.server_address[1]
        finally:
            server.shutdown()
            server.server_close()
        return
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        if kind == "silent":
            s.listen()
        yield s.getsockname()[1]


UNANSWERED = {"refused": "Connection refused: nothing listens there",
              "http": "something answers, but not as Ray: UNAVAILABLE: Failed parsing HTTP/2",
              "silent": "no answer within 5 s"}


@ON_RAY
@pytest.mark.parametrize("kind", sorted(UNANSWERED))
def test_an_address_where_no_cluster_answers_is_one_line_within_its_bound(kind, prefixes_dir, replayed, tmp_path):
    """Ray itself retries such an address for minutes, printing a warning every few seconds, deaf to Ctrl-C; here
    it is one line within `CONNECT_TIMEOUT_S`, and the finished folder it was to run in is as it was."""
    import shutil

    from premover_data.executors.ray import CONNECT_TIMEOUT_S
    from tests.test_nothing_lost import tree

    out = shutil.copytree(prefixes_dir, tmp_path / "prefixes")
    before = tree(out)
    with listener(kind) as port:
        started = time.monotonic()
        done = subprocess.run([sys.executable, "-m", "premover_data.cli.app", "prefixes", str(replayed[1]), "--out",
                               str(out), "--executor", "ray", "--ray-address", f"127.0.0.1:{port}"],
                              capture_output=True, text=True, timeout=120, env={**os.environ, "RAY_ADDRESS": ""})
        took = time.monotonic() - started
    assert done.returncode == 2 and took < CONNECT_TIMEOUT_S + 15, (took, done.stderr[-2000:])
    (line,) = done.stderr.strip().splitlines()
    assert line.startswith(f"error: --ray-address 127.0.0.1:{port}: no Ray cluster answers there "
                           f"({UNANSWERED[kind]}") and line.endswith("): start one (`ray start --head`) or correct "
                                                                      "the address"), line
    assert tree(out) == before


@ON_RAY
def test_ctrl_c_stops_a_run_waiting_for_an_address_that_never_answers(replayed, tmp_path):
    import signal

    from premover_data.executors.ray import CONNECT_TIMEOUT_S

    with listener("silent") as port:
        run = subprocess.Popen([sys.executable, "-m", "premover_data.cli.app", "prefixes", str(replayed[1]),
                                "--out", str(tmp_path / "p"), "--executor", "ray", "--ray-address",
                                f"127.0.0.1:{port}"], stderr=subprocess.PIPE, text=True, start_new_session=True,
                               env={**os.environ, "RAY_ADDRESS": ""})
        time.sleep(4.0)  # in the probe by now (the imports take about 2 s)
        stopped = time.monotonic()
        os.killpg(run.pid, signal.SIGINT)
        err = run.communicate(timeout=60)[1]
        took = time.monotonic() - stopped
    assert run.returncode in (130, 2) and took < CONNECT_TIMEOUT_S + 5, (run.returncode, took, err[-2000:])
    assert not (tmp_path / "p").exists()
