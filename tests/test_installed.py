"""The package as a user installs it: the wheel built from this checkout, installed into a fresh virtual environment
outside it, run from a temporary folder with no checkout in sight. Its dependencies come from this environment's
site-packages (a .pth line, so nothing is downloaded); the package itself only from the wheel."""

import json
import os
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

from premover_data.sim.arena_setup import arena_python

REPO = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.xdist_group("installed")  # one wheel, one venv, for both tests


def clean_env(**extra) -> dict:
    """This process's environment without the project's variables (as CI's plain-clone run has it)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PREMOVER_", "VLA_ARENA_"))}
    env.pop("PYTHONPATH", None)
    return {**env, **extra}


def run(command, cwd, **kwargs) -> subprocess.CompletedProcess:
    done = subprocess.run([str(c) for c in command], cwd=cwd, capture_output=True, text=True, env=clean_env(),
                          **kwargs)
    assert done.returncode == 0, f"{command[:3]}: {done.returncode}\n{done.stdout[-2000:]}\n{done.stderr[-3000:]}"
    return done


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """(the venv's bin folder, a working folder outside the checkout) with the wheel installed."""
    root = tmp_path_factory.mktemp("installed")
    run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", root / "dist", REPO],
        cwd=root)
    (wheel,) = (root / "dist").glob("premover_data-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    for needed in ("premover_data/sim/arena_server.py", "premover_data/sim/rollout_calls.py",
                   "premover_data/language/referents.py"):
        assert needed in names
    assert sum(n.startswith("premover_data/sources/vla_arena_tasks/bddl_files/") for n in names) > 100
    assert any(n.endswith(".pruned_init") for n in names) and any(n.endswith(".yaml") for n in names)
    run([sys._base_executable, "-m", "venv", root / "venv"], cwd=root)
    venv_site = next((root / "venv" / "lib").glob("python3*/site-packages"))
    (venv_site / "dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    run([root / "venv" / "bin" / "python", "-m", "pip", "install", "-q", "--no-deps", wheel], cwd=root)
    work = root / "work"
    work.mkdir()
    where = run([root / "venv" / "bin" / "python", "-c", "import premover_data; print(premover_data.__file__)"],
                cwd=work).stdout.strip()
    assert Path(where).is_relative_to(venv_site), where  # the wheel's copy, not this checkout
    return root / "venv" / "bin", work


@pytest.mark.slow
def test_the_installed_package_replays_a_demo_file_from_any_folder(installed, demo_file, replayed):
    """The installed command, from a folder outside the checkout, writes the checkout's own bytes (the tests'
    replay of the same file with the same parameters, `tests/factories.fast_replay_config`)."""
    from premover_data.io import sha256_file

    bin_dir, work = installed
    run([bin_dir / "premover-data", "replay", demo_file, "--out", "frames", "--frame-stride", "8",
         "--fidelity-frames", "2", "--demos-per-shard", "1"], cwd=work)
    info = json.loads((work / "frames" / "meta" / "info.json").read_text())
    ours, theirs = sorted((work / "frames" / "data").glob("shard-*.parquet")), sorted(
        (replayed[1] / "data").glob("shard-*.parquet"))
    assert info["rows"] == 10 and [p.name for p in ours] == [p.name for p in theirs] != []
    assert [sha256_file(p) for p in ours] == [sha256_file(p) for p in theirs]


@pytest.mark.slow
def test_the_installed_package_sets_up_vla_arena_and_rolls_out_in_it(installed, heads_file, backbone_dir):
    """Before `setup-arena`, a VLA-Arena rollout is one line; `premover-data setup-arena DIR` of the installed
    package records the environment where that package finds it again (DIR: the checkout's, which the set-up already
    filled, so nothing is downloaded), and the rollout then runs with no variable pointing at it."""
    bin_dir, work = installed
    rollout = [bin_dir / "premover-data", "rollout", heads_file, "--checkpoint", backbone_dir, "--suite",
               "libero_spatial", "--simulator", "vla_arena", "--tasks", "0", "--episodes", "15", "--protocol",
               "naive", "--max-steps", "2", "--steps-per-token", "0", "--out", "rollout"]
    refused = subprocess.run([str(c) for c in rollout], cwd=work, capture_output=True, text=True, env=clean_env())
    assert refused.returncode == 2, refused.stderr
    assert "no VLA-Arena environment (none is set up): run `premover-data setup-arena`" in refused.stderr
    run([bin_dir / "premover-data", "setup-arena", arena_python().parents[1]], cwd=work)
    run(rollout, cwd=work)
    metrics = json.loads((work / "rollout" / "metrics.json").read_text())
    assert metrics["protocols"]["naive"]["episodes"] == 1 and metrics["protocols"]["naive"]["errors"] == 0
