"""Bad input never crashes a run, never corrupts data in silence, never destroys a folder. Every case builds its own
damaged copy of the synthesized demo file (no binary fixtures) and checks the one-line message, the exit code, that
the good input beside it was processed, and that no file under a final name is partial."""

import json
import os
import subprocess
import sys

import h5py
import numpy as np
import pytest

from premover_data import api, paths
from premover_data.artifacts.frames import Frames
from premover_data.errors import EXIT_OK, EXIT_REJECTED, EXIT_USAGE
from premover_data.stages.replay import ReplayConfig
from tests.factories import SUITE, TASK, copy_file

FAST = ReplayConfig(frame_stride=20, fidelity_frames=0)
FAST_ARGS = ["--frame-stride", "20", "--fidelity-frames", "0"]


def damaged(demo_file, tmp_path, name, edit):
    """A copy of the demo file under `name`, changed by `edit(h5py.File)`."""
    path = copy_file(demo_file, tmp_path / "bad" / name / f"{TASK}_demo.hdf5")
    with h5py.File(path, "a") as f:
        edit(f)
    return path


def set_attr(key, value):
    def edit(f):
        f["data"].attrs[key] = value
    return edit


def ghost_goal(f):
    bddl = f["data"].attrs["bddl_file_content"]
    f["data"].attrs["bddl_file_content"] = bddl.replace("(On akita_black_bowl_1 plate_1)", "(On ghost_1 plate_1)")


def nan_state(f):
    states = f["data/demo_0/states"]
    states[3, 5] = np.nan


def no_demos(f):
    for key in list(f["data"]):
        del f["data"][key]


FILE_CASES = {
    "goal-undeclared": (ghost_goal, "data.attrs['bddl_file_content']: 'ghost_1' names no object, fixture or region"),
    "problem-info-list": (set_attr("problem_info", "[1, 2]"), "data.attrs['problem_info'] is JSON list, expected an "
                                                             "object"),
    "env-args-not-json": (set_attr("env_args", "{not json"), "data.attrs['env_args'] is not JSON"),
    "not-utf8": (set_attr("bddl_file_content", np.bytes_(b"(define \xff\xfe")), "data.attrs['bddl_file_content'] is "
                                                                                 "not UTF-8 text"),
    "no-demos": (no_demos, "the file holds no demo_<n> groups"),
}


def assert_no_partial_files(out):
    assert list(out.rglob("*.tmp")) == []
    if (out / paths.INFO).is_file():
        Frames(out)  # every listed shard opens, carries its fingerprint and matches the schema


@pytest.mark.parametrize("case", sorted(FILE_CASES))
def test_a_bad_file_is_one_line_and_the_good_one_is_replayed(case, demo_file, tmp_path):
    edit, message = FILE_CASES[case]
    bad = damaged(demo_file, tmp_path, case, edit)
    result = api.replay(tmp_path / "out", FAST, files=[bad, demo_file])
    assert [p.demo for p in result.problems] == [None]
    assert str(result.problems[0]).startswith(f"{bad}: ") and message in str(result.problems[0])
    assert "\n" not in str(result.problems[0])
    episodes = set(Frames(tmp_path / "out").table(columns=["episode"])["episode"].to_pylist())
    assert episodes == {f"libero/{SUITE}/{TASK}/demo_{d}" for d in (0, 1)}  # the good file, whole
    assert_no_partial_files(tmp_path / "out")
    report = json.loads((tmp_path / "out" / paths.REPORT).read_text())
    assert [p["file"] for p in report["problems"]] == [str(bad)]


def test_nan_in_states_skips_that_demo_only(demo_file, tmp_path):
    bad = damaged(demo_file, tmp_path, "nan", nan_state)
    result = api.replay(tmp_path / "out", FAST, files=[bad])
    assert [(p.demo, p.problem) for p in result.problems] == [
        ("demo_0", "states has 1 non-finite values (NaN or inf), the first at step 3")]
    assert set(Frames(tmp_path / "out").table(columns=["episode"])["episode"].to_pylist()) == {
        f"libero/{SUITE}/{TASK}/demo_1"}


@pytest.mark.parametrize("content, message", [
    (b"", "truncated or unreadable HDF5 file"),
    (b"<!DOCTYPE html><html><body>rate limited</body></html>", "truncated or unreadable HDF5 file"),
    (None, "truncated or unreadable HDF5 file"),
])
def test_unreadable_files_in_replay_and_verify(content, message, demo_file, tmp_path):
    from premover_data.manifest import Manifest, ManifestFile, load_manifest, verify_manifest

    bad = tmp_path / "files" / f"{TASK}_demo.hdf5"
    bad.parent.mkdir()
    bad.write_bytes(demo_file.read_bytes()[: demo_file.stat().st_size // 2] if content is None else content)
    result = api.replay(tmp_path / "out", FAST, files=[bad])
    assert result.rows == 0 and len(result.problems) == 1 and message in str(result.problems[0])
    Manifest("t", "libero", "files", {"train": (0, 9)}, (ManifestFile(bad.name),), tmp_path / "m.yaml").save()
    _, checks = verify_manifest(load_manifest(tmp_path / "m.yaml"))
    assert checks[0].status == "bad-file" and message in checks[0].detail
    assert load_manifest(tmp_path / "m.yaml").files[0].sha256 is None  # refused, not pinned


def test_the_same_task_file_twice_is_refused(demo_file, tmp_path):
    twin = copy_file(demo_file, tmp_path / "twin" / demo_file.name)
    result = api.replay(tmp_path / "out", FAST, files=[demo_file, twin])
    assert [p.path for p in result.problems] == [twin]
    assert f"repeats 2 episodes of {demo_file}" in result.problems[0].problem
    keys = Frames(tmp_path / "out").table(columns=["frame_key"])["frame_key"].to_pylist()
    assert len(keys) == len(set(keys)) > 0


def test_a_manifest_file_changed_after_pinning_is_refused(demo_file, tmp_path):
    from premover_data.manifest import Manifest, ManifestFile, load_manifest, verify_manifest

    files = tmp_path / "files"
    same_size, shorter = (copy_file(demo_file, files / name / demo_file.name) for name in ("a", "b"))
    good = copy_file(demo_file, files / "c" / f"{TASK.replace('black', 'white')}_demo.hdf5")
    manifest = Manifest("t", "libero", "files", {"train": (0, 9)},
                        tuple(ManifestFile(str(p.relative_to(files))) for p in (same_size, shorter, good)),
                        tmp_path / "m.yaml")
    manifest.save()
    updated, checks = verify_manifest(load_manifest(tmp_path / "m.yaml"))
    assert [c.status for c in checks] == ["measured"] * 3 and all(f.mtime_ns for f in updated.files)
    updated.save()
    data = bytearray(same_size.read_bytes())
    data[-100] ^= 0xFF  # same size, other bytes, new mtime
    same_size.write_bytes(bytes(data))
    shorter.write_bytes(shorter.read_bytes()[:-10])
    result = api.replay(tmp_path / "out", FAST, manifest=tmp_path / "m.yaml")
    lines = {p.path: p.problem for p in result.problems}
    assert "the file changed since it was pinned" in lines[same_size]
    assert "re-download it" in lines[shorter] and set(lines) == {same_size, shorter}
    info = json.loads((tmp_path / "out" / paths.INFO).read_text())
    assert list(info["inputs"]) == [str(good)]  # the provenance names only what was read


def test_a_target_never_in_view_is_flagged_per_demo(demo_file, tmp_path):
    """The plate moved 10 m below the table in every state of demo_1: one warning per view, counted."""
    from premover_data.sim.scene import compile_model

    def sink_plate(f):
        model = compile_model(f["data/demo_1"].attrs["model_file"])
        z = 1 + model.jnt_qposadr[model.joint("plate_1_joint0").id] + 2
        states = f["data/demo_1/states"][()]
        states[:, z] -= 10.0
        f["data/demo_1/states"][...] = states

    bad = damaged(demo_file, tmp_path, "sunk", sink_plate)
    result = api.replay(tmp_path / "out", FAST, files=[bad])
    sunk = [w for w in result.warnings if "demo_1" in w and "plate_1" in w]
    assert len(sunk) == 2 and all("never in the" in w for w in sunk)
    report = json.loads((tmp_path / "out" / paths.REPORT).read_text())
    demo_1 = next(d for d in report["per_demo"] if d["episode"].endswith("demo_1"))
    assert {v: "plate_1" in names for v, names in demo_1["targets_never_visible"].items()} == {
        "agentview": True, "eye_in_hand": True}
    assert report["demos_with_a_target_never_visible"] >= 1 and result.problems == ()


def cli(*args, **kwargs):
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    return subprocess.run([sys.executable, "-m", "premover_data.cli.app", *map(str, args)], capture_output=True,
                          text=True, timeout=600, env=env, **kwargs)


def test_exit_codes(demo_file, tmp_path):
    good = cli("replay", demo_file, "--out", tmp_path / "good", *FAST_ARGS)
    assert good.returncode == EXIT_OK, good.stderr
    bad = damaged(demo_file, tmp_path, "env", set_attr("env_args", "{not json"))
    mixed = cli("replay", bad, demo_file, "--out", tmp_path / "mixed", *FAST_ARGS)
    assert mixed.returncode == EXIT_REJECTED and "Traceback" not in mixed.stderr
    assert f"{bad}: data.attrs['env_args'] is not JSON" in mixed.stderr
    assert json.loads((tmp_path / "mixed" / paths.REPORT).read_text())["rows"] > 0
    usage = cli("replay", demo_file, "--out", tmp_path / "u", "--render-size", "250")
    assert usage.returncode == EXIT_USAGE and usage.stderr.strip() == "error: render-size 250 is not a multiple of 16"
    inspect = cli("inspect", bad)
    assert inspect.returncode == EXIT_REJECTED and "Traceback" not in inspect.stderr


@pytest.mark.parametrize("args, message", [
    (["prefixes", "{frames}", "--out", "{frames}"], "would write into the input folder"),
    (["prefixes", "{frames}", "--out", "{file}"], "is a file, not a folder"),
    (["prefixes", "{empty}", "--out", "{tmp}/p"], "so not a finished replay output"),
    (["prefixes", "{tmp}/nowhere", "--out", "{tmp}/p"], "no such folder; run `premover-data replay`"),
    (["train-heads", "{frames}", "{frames}", "--out", "{tmp}/h"], "a replay output, expected a cache-hidden output"),
    (["verify", "{tmp}"], "a folder, not a manifest"),
    (["verify", "{binary}"], "not a text file, so not a manifest"),
    (["verify", "{split}"], "must be one of ('train', 'calibration', 'evaluation') with [first, last] demo indices"),
])
def test_bad_folders_options_and_manifests_are_one_line_exit_2(args, message, replayed, tmp_path):
    (tmp_path / "empty").mkdir()
    (tmp_path / "afile").write_text("x")
    (tmp_path / "binary.yaml").write_bytes(b"\xff\xfe\x00\x01")
    (tmp_path / "split.yaml").write_text("name: x\nbenchmark: libero\nsplit: {train: [a, 9]}\nfiles: []\n")
    names = {"frames": replayed[1], "file": tmp_path / "afile", "empty": tmp_path / "empty", "tmp": tmp_path,
             "binary": tmp_path / "binary.yaml", "split": tmp_path / "split.yaml"}
    done = cli(*[a.format(**names) for a in args])
    assert done.returncode == EXIT_USAGE, done.stderr
    assert done.stderr.startswith("error: ") and message in done.stderr and done.stderr.count("\n") == 1
    assert sorted(p.name for p in (replayed[1] / "data").iterdir()) == ["shard-00000.parquet", "shard-00001.parquet"]


def test_a_truncated_shard_in_an_input_folder_is_one_line(replayed, tmp_path):
    import shutil

    from premover_data.errors import ArtifactError

    copy = tmp_path / "frames"
    shutil.copytree(replayed[1], copy)
    shard = paths.shard_path(copy, 1)
    shard.write_bytes(shard.read_bytes()[:1000])
    with pytest.raises(ArtifactError, match=r"shard-00001.parquet: cannot be read .*truncated or damaged"):
        Frames(copy)


def test_backbone_statistics_from_a_file_that_is_no_demo_file_is_one_line(demo_file, tmp_path):
    """`backbone --demos` needs every file's states and actions: a page saved as .hdf5 stops it in one line, exit 2,
    and nothing is written."""
    folder = tmp_path / "demos"
    copy_file(demo_file, folder / demo_file.name)
    (folder / "download.hdf5").write_text("<html>not found</html>")
    result = subprocess.run([sys.executable, "-m", "premover_data.cli.app", "backbone", "--out",
                             str(tmp_path / "out"), "--demos", str(folder)], capture_output=True, text=True)
    assert result.returncode == EXIT_USAGE
    assert result.stderr.strip().splitlines() == [
        f"error: {folder / 'download.hdf5'}: not a LIBERO-layout demo file with obs/ee_states, obs/gripper_states "
        f"and actions (OSError: Unable to synchronously open file (file signature not found))"]
    assert not (tmp_path / "out").exists()


def test_a_stage_never_runs_on_nothing(demo_file, cached, replayed, tmp_path):
    """Every input refused: replay exits 3 with 0 frames, and the stages after it stop in one line instead of
    writing 0 rows; heads whose evaluation split is empty stop before training instead of reporting nan."""
    from premover_data.errors import ArtifactError
    from premover_data.stages.train_heads import TrainConfig
    from premover_data.stages.prefixes import PrefixesConfig

    bad = damaged(demo_file, tmp_path, "empty", no_demos)
    assert api.replay(tmp_path / "frames", FAST, files=[bad]).rows == 0
    with pytest.raises(ArtifactError, match=rf"^{tmp_path / 'frames'}: 0 rows \(replay made none: its "
                                            rf"meta/report.json says why\), so nothing for prefixes$"):
        api.prefixes(tmp_path / "frames", tmp_path / "prefixes", PrefixesConfig())
    _, hidden, config = cached
    with pytest.raises(ArtifactError, match=r"so nothing for cache-hidden$"):
        api.cache_hidden(tmp_path / "frames", tmp_path / "nowhere", tmp_path / "hidden", config)
    with pytest.raises(ArtifactError, match=rf"^{hidden}: no cached pairs in split 'calibration', which train-heads "
                                            rf"evaluates after every epoch: give it demos \(replay's manifest, "
                                            rf"`split.calibration`\) and re-run replay$"):
        api.train_heads(hidden, replayed[1], tmp_path / "heads", TrainConfig(epochs=1))
    assert not (tmp_path / "heads").exists()


def test_replay_without_a_manifest_says_which_split_its_demos_get(demo_file, tmp_path, capsys):
    api.replay(tmp_path / "out", FAST, files=[demo_file])
    assert ("replay: no manifest, so each benchmark's own split rule (LIBERO: train 0-9, calibration 10-14, "
            "evaluation 15-49; VLA-Arena: train 0-7, calibration 10-14, evaluation 15-49): 2 train, 0 calibration, "
            "0 evaluation; --manifest chooses the rule") in capsys.readouterr().err
