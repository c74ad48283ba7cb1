"""Stopping (executors/stopping.py), by signals at random points: Ctrl-C (SIGINT to the whole process group, as a
terminal sends it) stops a stage within seconds with exit 130 wherever it lands (while the stage imports, plans,
builds its scenes, renders, or closes its GL contexts: a rollout does all of them, on one worker and on two),
leaves no partial file under a final name, and the interrupted runs, resumed, end with the bytes of one
uninterrupted run (a replay's, killed and resumed: tests/test_replay.py); a driver killed outright (SIGKILL) takes its
worker processes with it, and VLA-Arena's simulator process dies with the process that started it.

The delays are drawn at random on every run and printed, so a failure names the delay that found it."""

import os
import random
import signal
import subprocess
import sys
import time

import pytest

from premover_data import paths
from tests.test_nothing_lost import tree

pytestmark = [pytest.mark.long]

# from the signal to the process's exit, on a loaded 2-core machine. Python runs a signal's handler only between
# bytecodes, so a signal waits for the C call it lands in: measured with the other tests running, MuJoCo compiling
# a scene (MjModel.from_xml_string) held one 5.2 s and a GL context's creation 3.7 s; then the interpreter's exit
# takes 2 to 3 s. 12.2 s and 10.0 s were seen in CI against a bound of 10.
STOP_WITHIN_S = 20.0
ROLLOUT = ["--policy", "scripted", "--episodes", "15,16", "--protocol", "full,naive", "--max-steps", "5",
           "--steps-per-token", "1"]


def cli(*args) -> list[str]:
    return [sys.executable, "-m", "premover_data.cli.app", *map(str, args)]


def finished(out) -> dict[str, str]:
    """The folder's bytes as DVC sees them (meta/run.json, this run's timings, aside)."""
    return {k: v for k, v in tree(out).items() if k != paths.RUN}


def no_partial_file(out) -> None:
    """Nothing under a final name is partial: no atomic write's leftover, every Parquet file whole (its footer
    readable), and meta/info.json absent or whole."""
    import json

    import pyarrow.parquet as pq

    assert not [p for p in out.rglob("*.tmp")], "an atomic write's temporary file is left"
    for shard in out.rglob("*.parquet"):
        pq.read_metadata(shard)
    if (out / paths.INFO).exists():
        json.loads((out / paths.INFO).read_text())


def interrupted(args: list[str], delay: float, sig=signal.SIGINT) -> tuple[int, float, str]:
    """(exit code, seconds from the signal to the exit, stderr) of a run signalled `delay` s after its start."""
    run = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                           start_new_session=True)
    time.sleep(delay)
    sent = time.monotonic()
    if run.poll() is None:
        os.killpg(run.pid, sig) if sig != signal.SIGKILL else os.kill(run.pid, sig)
    try:
        err = run.communicate(timeout=120)[1]
    except subprocess.TimeoutExpired:
        os.killpg(run.pid, signal.SIGKILL)
        pytest.fail(f"still running 120 s after the signal ({delay:.1f} s in)")
    return run.returncode, time.monotonic() - sent, err


def test_ctrl_c_at_random_points_of_a_rollout_stops_it_and_the_reruns_resume_to_the_same_bytes(
        heads_file, backbone_dir, tmp_path):
    args = [*cli("rollout", heads_file, "--checkpoint", backbone_dir), *ROLLOUT]
    whole = subprocess.run([*args, "--out", tmp_path / "whole"], capture_output=True, text=True, timeout=900)
    assert whole.returncode == 0, whole.stderr[-2000:]
    out, draw = tmp_path / "stopped", random.Random()
    for trial, workers in enumerate((1, 2, 1)):
        delay = draw.uniform(1.0, 30.0)
        code, took, err = interrupted([*args, "--out", out, "--workers", str(workers)], delay)
        print(f"trial {trial}: --workers {workers}, SIGINT {delay:.1f} s in: exit {code} {took:.1f} s later")
        if code == 0:  # it finished first
            continue
        assert code == 130 and took < STOP_WITHIN_S, (trial, delay, code, took, err[-2000:])
        assert err.strip().splitlines()[-1].startswith("stopped (SIGINT): no partial file"), err[-2000:]
        assert "Traceback" not in err and "Exception ignored" not in err, err[-3000:]
        no_partial_file(out)
    resumed = subprocess.run([*args, "--out", out], capture_output=True, text=True, timeout=900)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert finished(out) == finished(tmp_path / "whole")


def test_workers_die_with_a_driver_killed_outright(heads_file, backbone_dir, tmp_path):
    """SIGKILL to the driver alone (no handler runs): its two worker processes end with it, and write nothing
    after it."""
    out = tmp_path / "killed"
    run = subprocess.Popen([*cli("rollout", heads_file, "--checkpoint", backbone_dir), *ROLLOUT, "--out", out,
                            "--workers", "2"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                           start_new_session=True)
    try:
        deadline = time.monotonic() + 300
        while len(children(run.pid)) < 2 and time.monotonic() < deadline and run.poll() is None:
            time.sleep(0.2)
        workers = children(run.pid)
        assert len(workers) >= 2 and run.poll() is None, "the workers never started"
        time.sleep(draw_delay := random.uniform(0.0, 5.0))
        os.kill(run.pid, signal.SIGKILL)
        run.wait(timeout=30)
        time.sleep(3.0)
        alive = [pid for pid in workers if os.path.exists(f"/proc/{pid}") and zombie(pid) is False]
        assert alive == [], f"workers alive 3 s after the driver's SIGKILL ({draw_delay:.1f} s after they started)"
        before = tree(out)
        time.sleep(5.0)
        assert tree(out) == before, "files written after the driver died"
    finally:
        if run.poll() is None:
            os.killpg(run.pid, signal.SIGKILL)


def children(pid: int) -> list[int]:
    """The processes whose parent is `pid` (multiprocessing's resource tracker aside: it exits on its own)."""
    found = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
                with open(f"/proc/{entry}/cmdline", "rb") as f:
                    line = f.read()
            except OSError:
                continue
            if int(fields[1]) == pid and b"resource_tracker" not in line:
                found.append(int(entry))
    return found


def zombie(pid: int) -> bool | None:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] == "Z"
    except OSError:
        return None


def test_vla_arenas_simulator_process_dies_with_the_process_that_started_it(tmp_path):
    """The simulator server (sim/arena_server.py, in VLA-Arena's own venv) asks for SIGKILL at its parent's death:
    its parent, killed outright, leaves no server serving on. Its requests' pipe stays open here (as a sibling
    worker's copy of it would), so only that request ends it."""
    from premover_data.sim import arena_server
    from premover_data.sim.arena_setup import arena_python

    pid_file = tmp_path / "server.pid"
    requests, held = os.pipe()
    parent = subprocess.Popen([sys.executable, "-c", (
        "import os, subprocess, sys, time\n"
        f"server = subprocess.Popen([{str(arena_python())!r}, {arena_server.__file__!r}, '--parent', "
        f"str(os.getpid())], stdin={requests})\n"
        f"open({str(pid_file)!r}, 'w').write(str(server.pid))\n"
        "time.sleep(600)\n")], pass_fds=(requests,), start_new_session=True)
    os.close(requests)
    try:
        deadline = time.monotonic() + 60
        while not pid_file.exists() or not pid_file.read_text():
            assert time.monotonic() < deadline and parent.poll() is None
            time.sleep(0.1)
        server = int(pid_file.read_text())
        time.sleep(3.0)  # the server's Python has started and made its request
        assert zombie(server) is False
        parent.kill()
        parent.wait(timeout=30)
        deadline = time.monotonic() + 10
        while zombie(server) is False and time.monotonic() < deadline:
            time.sleep(0.1)
        assert zombie(server) is not False, "the simulator process outlived its parent"
    finally:
        os.close(held)
        if parent.poll() is None:
            os.killpg(parent.pid, signal.SIGKILL)
