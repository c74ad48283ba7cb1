"""replay against independent computations: robosuite's own observation and instance segmentation, MuJoCo's own
compiled models; plus resume after a kill, bad demos among good ones, determinism."""

import io
import json
import os
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pyarrow.dataset as ds
import pyarrow.parquet as pq
import pytest
from PIL import Image

from premover_data import api, paths
from premover_data.io import sha256_file
from premover_data.schema import FRAMES, GRID, PATCHES
from premover_data.stages.replay import ReplayConfig
from tests.factories import SUITE, TASK, copy_file, robosuite_observation



def read_frames(out):
    return ds.dataset(out / "data", format="parquet").to_table()


def test_frames_schema_keys_and_split(replayed, demo_file):
    result, out = replayed
    table = read_frames(out)
    FRAMES.validate(table.schema)
    n = h5py.File(demo_file, "r")["data/demo_0/states"].shape[0]
    expected = [f"libero/{SUITE}/{TASK}/demo_{d}/{k:05d}" for d in (0, 1) for k in range(0, n, 8)]
    assert table["frame_key"].to_pylist() == expected
    assert result.rows == len(expected) and result.problems == ()
    assert set(table["split"].to_pylist()) == {"train"}
    assert table["targets"][0].as_py() == ["akita_black_bowl_1", "plate_1"]
    assert table["manipulated"][0].as_py() == "akita_black_bowl_1"
    row = table.slice(0, 1).to_pylist()[0]
    assert len(row["agentview_coverage"]) == PATCHES and len(row["agentview_target_coverage"]) == 2
    assert row["agentview_mask"] == [c >= 0.25 for c in row["agentview_coverage"]]
    info = json.loads((out / paths.INFO).read_text())
    assert info["inputs"] == {str(demo_file): sha256_file(demo_file)}
    assert info["templates"]["shard"] == paths.SHARD and info["rows"] == len(expected)
    meta = pq.read_schema(paths.shard_path(out, 0)).metadata
    assert json.loads(meta[b"premover.config"])["frame_stride"] == 8
    assert json.loads(meta[b"premover.inputs"]) == {str(demo_file): sha256_file(demo_file)}
    assert [meta[b"premover.fingerprint"].decode()] == [s["fingerprint"] for s in info["shards"] if s["shard"] == 0]


def test_readable_by_hugging_face_datasets(replayed):
    datasets = pytest.importorskip("datasets")
    _, out = replayed
    loaded = datasets.load_dataset("parquet", data_files=str(out / "data" / "*.parquet"), split="train")
    assert loaded.num_rows == read_frames(out).num_rows
    assert len(loaded[0]["agentview_coverage"]) == PATCHES
    # the Image feature: decoded to the very pixels the PNG holds
    assert isinstance(loaded.features["agentview_image"], datasets.Image)
    stored = read_frames(out)["agentview_image"][0].as_py()["bytes"]
    assert np.array_equal(np.asarray(loaded[0]["agentview_image"]), np.asarray(Image.open(io.BytesIO(stored))))


def test_fidelity_against_stored_images(replayed):
    _, out = replayed
    report = json.loads((out / paths.REPORT).read_text())
    for demo in report["per_demo"]:
        assert set(demo["fidelity_mad"]) == {"agentview", "eye_in_hand"}
        assert 0 < demo["fidelity_mad"]["agentview"] < 1.5 and 0 < demo["fidelity_mad"]["eye_in_hand"] < 5, demo
        assert demo["fidelity_ok"]
    assert report["flagged_fidelity"] == []


def test_misplaced_fixture_is_caught_by_fidelity(demo_file, tmp_path):
    """A scene rebuilt wrong (a fixture moved 10 cm) shows in the fidelity report."""
    bad = copy_file(demo_file, tmp_path / f"{TASK}_demo.hdf5")
    with h5py.File(bad, "a") as f:
        for key in f["data"]:
            xml = f["data"][key].attrs["model_file"]
            start = xml.index('<body name="wooden_cabinet_1_main" pos="') + len('<body name="wooden_cabinet_1_main" pos="')
            x = float(xml[start:xml.index(" ", start)])
            f["data"][key].attrs["model_file"] = xml[:start] + f"{x + 0.3:.6f}" + xml[xml.index(" ", start):]
    result = api.replay(tmp_path / "out", ReplayConfig(frame_stride=40, fidelity_frames=2), files=[bad])
    report = json.loads((tmp_path / "out" / paths.REPORT).read_text())
    assert result.problems == ()
    assert min(d["fidelity_mad"]["agentview"] for d in report["per_demo"]) > 10.0
    assert len(report["flagged_fidelity"]) == 2


def test_masks_and_orientation_match_robosuites_own_observation(tmp_path):
    """Same scene, same state: our RGB equals robosuite's obs rotated 180 degrees (what pi0.5 sees), and our patch
    coverage equals the coverage computed from robosuite's instance segmentation, target by target."""
    from robosuite.utils.transform_utils import quat2axisangle

    from premover_data.stages import replay as stage
    from premover_data.stages.replay import WorkerScene

    obs, instance_names, demo, spec = robosuite_observation(tmp_path)
    config = ReplayConfig(image_size=256, fidelity_frames=0)
    with WorkerScene() as worker:
        scene = stage.scene_for(worker, demo, config, {})
        rows, _ = stage.replay_demo(worker, demo, scene, config, None)
    row = rows[0]
    for view, key in (("agentview", "agentview"), ("eye_in_hand", "robot0_eye_in_hand")):
        ours = np.asarray(Image.open(io.BytesIO(row[f"{view}_image"]["bytes"])).convert("RGB")).astype(int)
        theirs = obs[f"{key}_image"][::-1, ::-1].astype(int)
        assert np.abs(ours - theirs).mean() < 0.05, view
        seg = obs[f"{key}_segmentation_instance"][::-1, ::-1, 0]
        for t, target in enumerate(spec.targets):
            mask = seg == instance_names.index(target) + 1
            expected = mask.reshape(GRID, 16, GRID, 16).mean(axis=(1, 3)).reshape(-1)
            got = np.asarray(row[f"{view}_target_coverage"][t], dtype=np.float64)
            assert np.abs(got - expected).max() < 0.02, (view, target)
            assert got.sum() > 0 or expected.sum() == 0
    expected_state = np.concatenate([obs["robot0_eef_pos"], quat2axisangle(obs["robot0_eef_quat"]),
                                     obs["robot0_gripper_qpos"]])
    np.testing.assert_allclose(row["state"], expected_state, atol=1e-5)
    # the agentview mask is not empty in this scene: the orientation check above compared real pixels
    assert sum(row["agentview_mask"]) > 0


def test_bad_demo_among_good_ones(demo_file, tmp_path):
    bad = copy_file(demo_file, tmp_path / f"{TASK}_demo.hdf5")
    with h5py.File(bad, "a") as f:
        states = f["data/demo_0/states"][()]
        del f["data/demo_0/states"]
        f["data/demo_0"].create_dataset("states", data=states[:, :-2])
    result = api.replay(tmp_path / "out", ReplayConfig(frame_stride=20, fidelity_frames=0), files=[bad])
    assert [(p.demo, p.problem) for p in result.problems] == [
        ("demo_0", "states width 90, expected 1+nq+nv = 92 (nq=48, nv=43)")]
    keys = read_frames(tmp_path / "out")["episode"].to_pylist()
    assert set(keys) == {f"libero/{SUITE}/{TASK}/demo_1"}


def run_cli(args, **kwargs):
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    return subprocess.Popen([sys.executable, "-m", "premover_data.cli.app", *args], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, **kwargs)


def test_resume_after_kill_and_same_bytes(demo_file, tmp_path):
    args = ["replay", str(demo_file), "--frame-stride", "8", "--fidelity-frames", "0", "--demos-per-shard", "1"]
    killed = tmp_path / "killed"
    proc = run_cli([*args, "--out", str(killed)])
    first_marker = paths.done_path(killed, 0)
    deadline = time.time() + 120
    while not first_marker.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    assert first_marker.exists()
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not paths.done_path(killed, 1).exists()
    again = run_cli([*args, "--out", str(killed)])
    out, err = again.communicate(timeout=300)
    assert again.returncode == 0, err.decode()
    assert "(1 already done)" in out.decode()
    assert list(killed.rglob("*.tmp")) == []
    clean = tmp_path / "clean"
    full = run_cli([*args, "--out", str(clean)])
    full.communicate(timeout=300)
    for shard in (0, 1):
        assert sha256_file(paths.shard_path(killed, shard)) == sha256_file(paths.shard_path(clean, shard))


def test_manifest_split_rule_and_show_frames(demo_file, tmp_path):
    from premover_data.manifest import Manifest, ManifestFile
    from premover_data.show import frames_grid

    manifest = Manifest("t", "libero", str(demo_file.parent), {"train": (0, 0), "evaluation": (1, 1)},
                        (ManifestFile(demo_file.name),), tmp_path / "m.yaml")
    manifest.save()
    api.replay(tmp_path / "out", ReplayConfig(frame_stride=20, fidelity_frames=0), manifest=tmp_path / "m.yaml")
    table = read_frames(tmp_path / "out")
    splits = dict(zip(table["episode"].to_pylist(), table["split"].to_pylist()))
    assert splits == {f"libero/{SUITE}/{TASK}/demo_0": "train", f"libero/{SUITE}/{TASK}/demo_1": "evaluation"}
    png = frames_grid(tmp_path / "out", tmp_path / "grid.png", count=2)
    grid = np.asarray(Image.open(png))
    assert grid.shape == (18 + 2 * (18 + 224), 6 * 224, 3)


def test_unresolvable_assets_fall_back_to_libero_bddl_scene(demo_file, tmp_path):
    """A demo whose model XML names assets this machine does not have is rebuilt from its BDDL through LIBERO;
    its fixture poses still come from the demo's XML."""
    bad = copy_file(demo_file, tmp_path / f"{TASK}_demo.hdf5")
    with h5py.File(bad, "a") as f:
        for key in f["data"]:
            xml = f["data"][key].attrs["model_file"]
            f["data"][key].attrs["model_file"] = xml.replace("/assets/", "/gone/", 1)
    result = api.replay(tmp_path / "out", ReplayConfig(frame_stride=40, fidelity_frames=2), files=[bad])
    report = json.loads((tmp_path / "out" / paths.REPORT).read_text())
    assert result.problems == ()
    assert all(d["scene_note"].startswith("built from LIBERO's BDDL (1 asset(s) not found locally")
               for d in report["per_demo"][:1])
    assert {d["scene"] for d in report["per_demo"]} == {"recorded-poses"} and report["warnings"] == []
    assert all(d["fidelity_ok"] for d in report["per_demo"])


def test_robosuite_15_mount_meshes_resolve_to_14s_folder():
    from premover_data.sim.scene import asset_roots, resolve_asset

    recorded = "/home/arena/envs/robosuite/models/assets/bases/meshes/rethink_mount/pedestal.stl"
    local = resolve_asset(recorded, asset_roots(()))
    assert local is not None and local.parts[-4:] == ("mounts", "meshes", "rethink_mount", "pedestal.stl")


def test_a_demo_without_model_file_needs_a_named_scene_of_its_task(demo_file, tmp_path):
    from tests.factories import to_noops_layout

    noops = to_noops_layout(demo_file, tmp_path / "noops")
    config = ReplayConfig(frame_stride=20, fidelity_frames=0)
    unnamed = api.replay(tmp_path / "a", config, files=[noops])
    assert unnamed.rows == 0 and all("name its scene with --scene-from" in str(p) for p in unnamed.problems)
    other_task = api.replay(tmp_path / "b", ReplayConfig(frame_stride=20, fidelity_frames=0,
                                                         scene_from=str(demo_file)), files=[noops])
    assert other_task.rows == 0 and len(other_task.problems) == 2
    assert f"is task {TASK}, not pick_the_apple_and_place_it_on_the_bowl_1" in str(other_task.problems[0])
