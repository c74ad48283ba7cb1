"""The real LIBERO pipeline (pipelines/libero/dvc.yaml, as shipped) on the subset a user holds: two LIBERO-layout
files of two suites, made by the project, under the pipeline's data root; `dvc repro` to the rollout.

The pipeline runs in a copy of the repository's layout (the package, the tracked manifest, the pipeline folder), so
the test neither needs nor touches the checkout's own data; only params.yaml is made small (docs/real-data.md: "A few
files")."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from premover_data.manifest import load_manifest

REPO = Path(__file__).resolve().parents[1]
GOAL_TASK = "open_the_middle_drawer_of_the_cabinet"


def dvc(cwd: Path, *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}",
           "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    return subprocess.run([str(Path(sys.executable).parent / "dvc"), *args], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=1500)


@pytest.fixture(scope="module")
def subset(tmp_path_factory):
    """Three demos (splits train, calibration, evaluation under a 0/1/2 rule) of one task of libero_spatial and
    one of libero_goal, in LIBERO's download layout under a copy of the pipeline's folder."""
    from premover_data.stages.demos import synthesize_task
    from tests.factories import synth_config

    root = tmp_path_factory.mktemp("repo")
    subprocess.run(["git", "init", "-q", str(root)], check=True)  # a pipeline is a DVC project inside the checkout
    shutil.copytree(REPO / "premover_data", root / "premover_data", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(REPO / "manifests", root / "manifests")
    shutil.copytree(REPO / "pipelines" / "libero", root / "pipelines" / "libero",
                    ignore=shutil.ignore_patterns("data", "tmp", "cache"))
    datasets = root / "pipelines" / "libero" / "data" / "datasets"
    for suite in ("libero_spatial", "libero_goal"):
        synthesize_task(suite, 0, synth_config(suites=(suite,), demos_per_task=3, steps=20), datasets)
    return root


def small_params(folder: Path, backbone: Path) -> None:
    """The shipped params.yaml with the sizes of a test: what the "A few files" recipe of docs/real-data.md edits."""
    path = folder / "params.yaml"
    params = yaml.safe_load(path.read_text())
    params["replay"].update(frame_stride=10, workers=1)
    params["cache"].update(checkpoint=str(backbone), batch_size=8)
    params["heads"].update(epochs=1, batch_size=16, lr=0.001)
    params["calibrate"].update(episodes="10", alpha="0.2,1")
    params["rollout"].update(suites={"libero_spatial": {"tasks": "0", "max_steps": 4}}, steps_per_token=1,
                             episodes="15", videos=0, workers=1)
    # the revision's word delivery (fast: a 17-word instruction in 22 steps) and its baselines, through the stages
    params["rollout"].update(delivery="speaking:600", protocols="full,naive,noun,fixed:50,premover")
    # the revision's Table 2 layout (a DVC matrix: suite x condition), at two seeds and two methods: a uniform
    # stream, and the speech stage's hypotheses as the recogniser made them
    params["table2"].update(suites=["libero_spatial"], conditions=[
        {"name": "speaking", "delivery": "speaking:600"},
        {"name": "hypotheses", "delivery": "hypotheses:data/speech/hypotheses.json"}],
        tasks="0", max_steps=4, episodes="15", protocols="full,consensus", seeds="0,1")
    # Table 3's ablations (the gate alone) beside Table 1's folder, Table 5's fixed fractions (one) beside table2's
    params["ablations"].update(protocols="gate")
    params["fixed"].update(protocols="fixed:50", delivery="speaking:600")
    # the rate sweep (Figure 6) at two rates, and its plot
    params["sweep"].update(tasks="0", max_steps=4, rates=[300, 600], seeds="0")
    # the speech stage on one instruction, with the pipeline's recogniser: faster-whisper's packaged tiny.en
    params["speech"].update(suites="libero_spatial", tasks="0")
    path.write_text(yaml.safe_dump(params, sort_keys=False))


@pytest.mark.slow(seconds=300)
@pytest.mark.long
def test_the_real_libero_pipeline_runs_on_two_files_to_the_rollout(subset, backbone_dir):
    folder = subset / "pipelines" / "libero"
    tracked = (subset / "manifests" / "libero.yaml").read_bytes()
    small_params(folder, backbone_dir)

    # LIBERO's split (train 0-9) leaves these three-demo files no calibration demo: one line, before any frame
    refused = dvc(folder, "repro")
    assert refused.returncode != 0
    assert ("error: data/manifest.yaml: split.calibration (demos 10-14) gives no demo of these files (6 train, 0 "
            "calibration, 0 evaluation): change split.calibration there, or drop calibration from --splits"
            in refused.stderr + refused.stdout), refused.stderr[-2000:]
    assert not (folder / "data" / "frames" / "data").exists()
    user = load_manifest(folder / "data" / "manifest.yaml")
    assert [(f.suite, f.task) for f in user.files] == [
        ("libero_spatial", "pick_up_the_black_bowl_between_the_plate_and_the_ramekin_and_place_it_on_the_plate"),
        ("libero_goal", GOAL_TASK)]
    assert all(f.bytes and len(f.sha256) == 64 for f in user.files) and user.root == "datasets"

    manifest = yaml.safe_load(tracked)
    manifest["split"] = {"train": [0, 0], "calibration": [1, 1], "evaluation": [2, 2]}
    (subset / "manifests" / "libero.yaml").write_text(yaml.safe_dump(manifest, sort_keys=False))
    done = dvc(folder, "repro")
    assert done.returncode == 0, (done.stdout + done.stderr)[-3000:]
    data = folder / "data"
    table = (data / "rollout" / "libero_spatial" / "table.md").read_text()
    assert all(f"| {p} |" in table for p in ("full", "noun", "fixed:50", "premover")), table
    info = json.loads((data / "rollout" / "libero_spatial" / "meta" / "info.json").read_text())
    assert info["details"]["delivery"]["kind"] == "speaking" and info["details"]["heads"]["recipe"] == "v2"
    assert (data / "calibrate" / "libero_spatial" / "plots" / "calibration.json").is_file()
    table2 = json.loads((data / "table2" / "libero_spatial" / "speaking" / "metrics.json").read_text())
    assert sorted(table2["seeds"]) == ["0", "1"] and "success_std" in table2["protocols"]["consensus"]
    table2_info = json.loads((data / "table2" / "libero_spatial" / "speaking" / "meta" / "info.json").read_text())
    assert (table2_info["config"]["weighting"], table2_info["config"]["alpha"]) == ("region", [0.4])
    rates = json.loads((data / "sweep" / "rates.json").read_text())
    assert [r["wpm"] for r in rates] == [300.0, 600.0] and {"full_success", "consensus_wall_s"} <= set(rates[0])
    schedule = json.loads((data / "speech" / "schedule.json").read_text())["instructions"]
    assert [len(times) for times in schedule.values()] == [17]  # LIBERO-Spatial task 0's words, each timed
    heard_by = json.loads((data / "speech" / "schedule.json").read_text())["recogniser"]
    assert heard_by == "faster-whisper 1.2.1 tiny.en, online, LocalAgreement-2"
    heard = (data / "table2" / "libero_spatial" / "hypotheses" / "table.md").read_text()
    assert "Committed on a revised word" in heard and "| consensus |" in heard, heard
    tables = {(r["condition"], r["method"]): r for r in json.loads((data / "tables" / "tables.json").read_text())[
        "table2"]}  # `show tables` over table2's folders: each condition's methods, the paper's beside
    assert set(tables) == {(c, m) for c in ("speaking", "hypotheses") for m in ("full", "consensus")}, tables
    assert tables["speaking", "consensus"]["seeds"] == 2 and tables["speaking", "consensus"]["paper_wall_s"] == 7.49
    assert tables["hypotheses", "full"]["recogniser"] == heard_by and tables["speaking", "full"]["recogniser"] == ""
    table3 = [(r["method"], r["suites"]) for r in json.loads((data / "table3" / "tables.json").read_text())["table2"]]
    assert table3 == [(m, ["libero_spatial"]) for m in ("full", "naive", "noun", "premover", "fixed:50", "gate")], table3
    table5 = json.loads((data / "table5" / "tables.json").read_text())
    assert [(r["condition"], r["method"]) for r in table5["table2"]] == [
        ("speaking", m) for m in ("full", "consensus", "fixed:50")] and table5["title"] == "Table 5"
    metrics = dvc(folder, "metrics", "show", "--json")
    assert metrics.returncode == 0 and "protocols" in metrics.stdout and "focus_iou" in metrics.stdout
    assert dvc(folder, "status").stdout.strip().endswith("Data and pipelines are up to date.")


def test_dvc_at_the_repository_root_sees_the_embedded_default_only():
    """The real pipelines are DVC projects of their own: the root's stages (and so its status, metrics and plots)
    are the embedded default's."""
    listed = dvc(REPO, "stage", "list", "--name-only")
    assert listed.returncode == 0, listed.stderr
    assert listed.stdout.split() == ["demos", "replay", "prefixes", "backbone", "cache-hidden", "train-heads",
                                     "evaluate", "rollout"]
    inside = dvc(REPO / "pipelines" / "libero", "stage", "list", "--name-only")
    assert inside.stdout.split()[:2] == ["verify", "replay"] and "rollout@libero_spatial" in inside.stdout.split()
