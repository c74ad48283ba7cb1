"""The embedded default's dvc.lock is reproducible: its first stages (demos, replay, prefixes, backbone), run by
`dvc repro` with params.yaml's own settings (two workers where it says so) in a copy of the checkout at another
path than the one that made the lock, give the committed dvc.lock's output hashes: the same bytes in any folder,
and under the numeric floor (premover_data/numerics.py) on any x86-64 CPU with AVX2 and FMA. Where they differ, the
failure names the CPU that made the lock, the one that ran this, the first stage that differs and its parts
(dvc.parts.json). (The rest of the chain runs from these outputs; the README's first command runs it all.)"""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

pytestmark = [pytest.mark.long, pytest.mark.slow(seconds=600)]

REPO = Path(__file__).resolve().parents[1]
STAGES = ("demos", "replay", "prefixes", "backbone")


def copy_checkout(dest: Path) -> Path:
    """The checkout's tracked files (its working copy of them), in a git repository of its own at `dest`."""
    listed = subprocess.run(["git", "ls-files", "-z"], cwd=REPO, capture_output=True, text=True, check=True).stdout
    for name in filter(None, listed.split("\0")):
        source = REPO / name
        if source.is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, dest / name)
    subprocess.run(["git", "init", "-q", str(dest)], check=True)
    return dest


def outs(lock: dict) -> dict[str, list[tuple[str, str]]]:
    return {stage: [(o["path"], o["md5"]) for o in lock["stages"][stage]["outs"]] for stage in STAGES}


def test_the_first_stages_hash_as_the_committed_lock_in_any_folder(tmp_path):
    committed = outs(yaml.safe_load((REPO / "dvc.lock").read_text()))
    # as a user runs it: the project's venv on the path, none of the tests' thread shares or project variables
    env = {k: v for k, v in os.environ.items()
           if k not in ("OMP_NUM_THREADS", "LP_NUM_THREADS") and not k.startswith(("PREMOVER_", "VLA_ARENA_"))}
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env['PATH']}"
    folder = copy_checkout(tmp_path / "b" / "deeper" / "premover-data")  # never the path a lock is made at
    done = subprocess.run([str(Path(sys.executable).parent / "dvc"), "repro", *STAGES], cwd=folder, env=env,
                          capture_output=True, text=True, timeout=3600)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    found = outs(yaml.safe_load((folder / "dvc.lock").read_text()))
    assert found == committed, first_difference(folder, found, committed)


def first_difference(folder: Path, found: dict, committed: dict) -> str:
    """Which CPU made the committed lock and which ran this, the first stage whose outputs differ, and its parts
    that differ (dvc.parts.json, written with the lock by scripts/lock_parts.py)."""
    import json

    from premover_data.artifacts.parts import folder_parts, machine

    recorded = json.loads((REPO / "dvc.parts.json").read_text())
    stage = next(s for s in STAGES if found[s] != committed[s])
    differ = {}
    for path, _ in found[stage]:
        here, there = folder_parts(folder / path), recorded["stages"][stage].get(path, {})
        differ[path] = sorted(p for p in set(here) | set(there) if here.get(p) != there.get(p))
    return (f"the committed dvc.lock (made on {recorded['made_on']}) is not what these stages give on "
            f"{machine()}: {stage} differs first, in the parts {differ}; if the code changed, rerun the main job "
            f"and scripts/lock_parts.py")
