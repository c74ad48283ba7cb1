"""The numeric floor (premover_data/numerics.py) holds whatever a library would choose: a dispatch forced from
outside (as another CPU would choose it) is overridden in every kind of process a stage runs in, unless the floor
is switched off; every output records the floor and the versions that computed it; the environment is the locked
one. (What each library's dispatch changes, and what the floor costs: benchmarks/floor_bench.py.)"""

import json
import os
import subprocess
import sys
from pathlib import Path

from premover_data import numerics

REPO = Path(__file__).resolve().parents[1]
# what the probe prints: OpenBLAS's kernels and torch's capability, as the libraries themselves report them
PROBE = ("import premover_data, json, numpy, torch, threadpoolctl; print(json.dumps({'openblas': sorted({"
         "i['architecture'] for i in threadpoolctl.threadpool_info() if i['internal_api'] == 'openblas'}), "
         "'torch': torch.backends.cpu.get_cpu_capability()}))")
FORCED = {"OPENBLAS_CORETYPE": "Sandybridge", "ATEN_CPU_CAPABILITY": "default"}  # an older CPU's choices


def probe(env: dict) -> dict:
    done = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, timeout=300,
                          env={**os.environ, **env})
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout)


def test_the_floor_overrides_a_forced_dispatch_unless_switched_off():
    assert probe(FORCED) == {"openblas": ["Haswell"], "torch": "AVX2"}
    assert probe({**FORCED, numerics.SWITCH: "native"}) == {"openblas": ["Sandybridge"], "torch": "DEFAULT"}


def test_the_floor_reaches_the_processes_a_stage_starts():
    """Local workers and VLA-Arena's simulator inherit the environment; a Ray actor gets it through its runtime
    environment (executors/ray.py, tested on the cluster's nodes in tests/test_ray_cluster.py)."""
    from premover_data.sim.arena_setup import arena_python

    assert all(os.environ[k] == v for k, v in numerics.FLOOR.items())  # this process imported premover_data
    env = {k: v for k, v in os.environ.items() if k not in numerics.FLOOR}
    shown = subprocess.run([str(arena_python()), "-c", "import os, json; print(json.dumps(dict(os.environ)))"],
                           capture_output=True, text=True, env={**env, **numerics.environment()}, check=True)
    assert {k: json.loads(shown.stdout).get(k) for k in numerics.FLOOR} == numerics.FLOOR


def test_every_output_records_the_floor_and_the_versions_that_computed_it(replayed):
    info = json.loads((replayed[1] / "meta" / "info.json").read_text())
    assert info["numerics"] == numerics.record()
    assert info["numerics"]["floor"] == numerics.FLOOR and info["numerics"]["versions"]["numpy"] == "2.2.6"
    run = json.loads((replayed[1] / "meta" / "run.json").read_text())["machine"]
    assert run["floor"] is True and set(run["openblas"]) and run["loaded_before_the_floor"] == []
    assert run["cpu"] and "cpu" not in json.dumps(info["numerics"])  # the CPU is the run's, never the output's


def test_the_environment_is_the_locked_one():
    """Every package requirements.lock names is installed at its version (scripts/setup.sh installs from it)."""
    from importlib.metadata import PackageNotFoundError, version

    lines = [line for line in (REPO / "requirements.lock").read_text().splitlines() if line and line[0] != "#"]
    assert len(lines) > 200
    wrong = []
    for line in lines:
        name, pinned = line.split("==")
        try:
            found = version(name)
        except PackageNotFoundError:
            found = None
        if found != pinned:
            wrong.append(f"{name}: {found} installed, {pinned} locked")
    assert wrong == []
