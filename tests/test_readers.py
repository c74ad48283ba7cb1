import json

import h5py
import numpy as np

from premover_data.sources.demo import Demo, DemoProblem, Layout
from premover_data.sources.model_xml import joint_dims
from premover_data.sources.read import iter_demos, read_demos
from premover_data.sources.vla_arena import default_tasks_root
from tests.factories import (ARENA_LEVEL, ARENA_SUITE, ARENA_TASK, SUITE, TASK, copy_file, to_noops_layout,
                             to_raw_layout)

RELEASED_DATA_ATTRS = {"env_name", "problem_info", "macros_image_convention", "bddl_file_name", "bddl_file_content",
                       "env_args", "num_demos", "total"}
RELEASED_OBS = {"agentview_rgb", "eye_in_hand_rgb", "gripper_states", "joint_states", "ee_states", "ee_pos", "ee_ori"}


def test_synthesized_file_is_in_the_released_libero_layout(demo_file):
    """Checked with h5py alone, key by key, against LIBERO's create_dataset.py."""
    with h5py.File(demo_file, "r") as f:
        data = f["data"]
        assert set(data.attrs) == RELEASED_DATA_ATTRS
        assert json.loads(data.attrs["problem_info"])["problem_name"] == "libero_tabletop_manipulation"
        assert data.attrs["num_demos"] == 2
        assert sorted(data) == ["demo_0", "demo_1"]
        total = 0
        for key in data:
            demo = data[key]
            assert set(demo) == {"actions", "states", "robot_states", "rewards", "dones", "obs"}
            assert set(demo["obs"]) == RELEASED_OBS
            assert set(demo.attrs) == {"num_samples", "model_file", "init_state"}
            n = demo.attrs["num_samples"]
            total += n
            assert demo["states"].shape == (n, 92) and demo["actions"].shape == (n, 7)
            assert demo["obs/agentview_rgb"].shape == (n, 128, 128, 3)
            assert demo["obs/agentview_rgb"].dtype == np.uint8
            assert demo["robot_states"].shape == (n, 9)
            assert demo["dones"][()].tolist() == [0] * (n - 1) + [1]
            np.testing.assert_array_equal(demo.attrs["init_state"], demo["states"][0])
        assert data.attrs["total"] == total


def test_released_layout_round_trip(demo_file):
    demos, problems = read_demos(demo_file)
    assert problems == []
    assert [d.demo_index for d in demos] == [0, 1]
    d = demos[0]
    assert (d.layout, d.benchmark, d.suite, d.task) == (Layout.LIBERO, "libero", SUITE, TASK)
    assert d.instruction == "pick up the black bowl between the plate and the ramekin and place it on the plate"
    assert d.bddl_language == "pick the akita black bowl between the plate and the ramekin and place it on the plate"
    assert d.episode == f"libero/{SUITE}/{TASK}/demo_0"
    with h5py.File(demo_file, "r") as f:
        np.testing.assert_array_equal(d.states, f["data/demo_0/states"][()])
        np.testing.assert_array_equal(d.actions, f["data/demo_0/actions"][()])
        np.testing.assert_array_equal(d.images["agentview"], f["data/demo_0/obs/agentview_rgb"][()])
        np.testing.assert_array_equal(d.images["eye_in_hand"], f["data/demo_0/obs/eye_in_hand_rgb"][()])
        assert d.model_xml == f["data/demo_0"].attrs["model_file"]
        assert d.bddl == f["data"].attrs["bddl_file_content"]
    assert d.image_convention == "opengl"


def test_joint_dims_equal_mujocos_compiled_model(demo_file):
    from premover_data.sim.scene import compile_model

    xml = read_demos(demo_file, images=False)[0][0].model_xml
    model = compile_model(xml)  # the recorder's asset paths remapped, as for any recorded file
    assert joint_dims(xml) == (model.nq, model.nv) == (48, 43)


def test_raw_layout(demo_file, tmp_path):
    raw = to_raw_layout(demo_file, tmp_path / "demo.hdf5")
    demos, problems = read_demos(raw)
    assert problems == []
    assert [d.layout for d in demos] == [Layout.LIBERO_RAW] * 2
    assert demos[0].images == {} and demos[0].task == TASK
    np.testing.assert_array_equal(demos[1].states, read_demos(demo_file)[0][1].states)


def test_vla_arena_libero_layout(demo_file, tmp_path):
    root = default_tasks_root()
    bddl_path = root / "bddl_files" / ARENA_SUITE / ARENA_LEVEL / f"{ARENA_TASK}.bddl"
    path = copy_file(demo_file, tmp_path / f"{ARENA_TASK}_demo.hdf5")
    with h5py.File(path, "a") as f:
        f["data"].attrs["bddl_file_name"] = f"/home/x/VLA-Arena/vla_arena/vla_arena/bddl_files/{ARENA_SUITE}/" \
                                            f"{ARENA_LEVEL}/{ARENA_TASK}.bddl"
        f["data"].attrs["bddl_file_content"] = bddl_path.read_text()
    demos, problems = read_demos(path)
    assert problems == []
    d = demos[0]
    assert (d.benchmark, d.suite, d.task) == ("vla_arena", f"{ARENA_SUITE}/{ARENA_LEVEL}", ARENA_TASK)
    assert d.instruction == "Pick the apple and place it on the bowl"


def test_vla_arena_noops_layout(demo_file, tmp_path):
    path = to_noops_layout(demo_file, tmp_path)
    demos, problems = read_demos(path)
    assert problems == []
    d = demos[1]
    assert d.layout is Layout.VLA_ARENA_NOOPS
    assert (d.benchmark, d.suite, d.task, d.demo_index) == ("vla_arena", f"{ARENA_SUITE}/{ARENA_LEVEL}", ARENA_TASK, 1)
    assert d.stored_instruction == "Pick the apple and place it on the bowl"
    assert d.instruction == d.bddl_language == "Pick the apple and place it on the bowl"
    assert "(:cost" in d.bddl and d.model_xml is None
    assert set(d.images) == {"agentview", "eye_in_hand"}


# --- bad input: one line naming the file, the demo and the problem; the other demos still read ---------------

def corrupt(demo_file, tmp_path, edit):
    path = copy_file(demo_file, tmp_path / "bad_demo.hdf5")
    with h5py.File(path, "a") as f:
        edit(f)
    return path


def replace_dataset(group, name, data):
    del group[name]
    group.create_dataset(name, data=data)


def test_wrong_states_width_skips_only_that_demo(demo_file, tmp_path):
    def widen(f):
        states = f["data/demo_1/states"][()]
        replace_dataset(f["data/demo_1"], "states", np.hstack([states, states[:, :1]]))

    demos, problems = read_demos(corrupt(demo_file, tmp_path, widen))
    assert [d.demo_key for d in demos] == ["demo_0"]
    assert len(problems) == 1
    assert str(problems[0]) == f"{tmp_path / 'bad_demo.hdf5'}: demo_1: states width 93, expected 1+nq+nv = 92 (nq=48, nv=43)"


def test_empty_demo_is_reported(demo_file, tmp_path):
    def empty(f):
        replace_dataset(f["data/demo_0"], "states", np.zeros((0, 92)))
        replace_dataset(f["data/demo_0"], "actions", np.zeros((0, 7)))
        replace_dataset(f["data/demo_0/obs"], "agentview_rgb", np.zeros((0, 128, 128, 3), np.uint8))
        replace_dataset(f["data/demo_0/obs"], "eye_in_hand_rgb", np.zeros((0, 128, 128, 3), np.uint8))

    demos, problems = read_demos(corrupt(demo_file, tmp_path, empty))
    assert [d.demo_key for d in demos] == ["demo_1"]
    assert [(p.demo, p.problem) for p in problems] == [("demo_0", "empty demo: states has shape (0, 92)")]


def test_missing_model_file_attribute(demo_file, tmp_path):
    demos, problems = read_demos(corrupt(demo_file, tmp_path, lambda f: f["data/demo_1"].attrs.__delitem__("model_file")))
    assert [d.demo_key for d in demos] == ["demo_0"]
    assert [(p.demo, p.problem) for p in problems] == [("demo_1", "missing attribute 'model_file'")]


def test_missing_file_attribute_is_a_file_problem(demo_file, tmp_path):
    path = corrupt(demo_file, tmp_path, lambda f: f["data"].attrs.__delitem__("bddl_file_content"))
    demos, problems = read_demos(path)
    assert demos == []
    assert [str(p) for p in problems] == [f"{path}: missing attribute data.attrs['bddl_file_content']"]


def test_truncated_file(demo_file, tmp_path):
    path = tmp_path / "truncated_demo.hdf5"
    blob = demo_file.read_bytes()
    path.write_bytes(blob[: len(blob) // 2])
    demos, problems = read_demos(path)
    assert demos == []
    assert len(problems) == 1 and problems[0].demo is None
    assert str(problems[0]).startswith(f"{path}: truncated or unreadable HDF5 file")


def test_not_a_demo_file_and_missing_file(tmp_path):
    other = tmp_path / "other.hdf5"
    with h5py.File(other, "w") as f:
        f.create_dataset("x", data=[1])
    assert [p.problem for p in read_demos(other)[1]] == ["no 'data' group: not a LIBERO or VLA-Arena demo file"]
    assert read_demos(tmp_path / "nope.hdf5")[1][0].problem.startswith("no such file")


def test_iter_demos_is_lazy_per_demo(demo_file):
    items = iter_demos(demo_file, images=False)
    first = next(items)
    assert isinstance(first, Demo) and first.images == {}
    assert not isinstance(next(items), DemoProblem)


def test_both_generations_of_vla_arena_suite_names_map_to_one():
    from premover_data.sources.libero import suite_of_bddl_path
    from premover_data.sources.vla_arena import PACKAGED_TASKS, SUITE_RENAMES, canonical_suite

    old = "/home/x/VLA-Arena/vla_arena/vla_arena/bddl_files/robustness_dynamic_distractors/level_1/t.bddl"
    new = "/home/y/vla_arena/bddl_files/distractor_dynamic_distractors/level_1/t.bddl"
    assert suite_of_bddl_path(old) == suite_of_bddl_path(new) == ("vla_arena", "distractor_dynamic_distractors/level_1")
    packaged = sorted(p.name for p in (PACKAGED_TASKS / "bddl_files").iterdir())
    canonical = sorted({canonical_suite(name) for name in packaged})
    assert len(canonical) == len(packaged) == 11 and not set(canonical) & set(SUITE_RENAMES)
    assert canonical_suite("safety_risk_aware_grasping/level_0") == "safety_cautious_grasp/level_0"


def test_vla_arena_manifest_uses_the_canonical_names():
    from pathlib import Path

    from premover_data.manifest import load_manifest
    from premover_data.sources.vla_arena import canonical_suite

    manifest = load_manifest(Path(__file__).parent.parent / "manifests" / "vla_arena.yaml")
    assert manifest.suite_names == "vla-arena-1.0.0" and len(manifest.files) == 55
    assert all(canonical_suite(f.path) == f.path for f in manifest.files)


def test_an_init_state_file_is_read_without_running_its_code(tmp_path):
    """VLA-Arena's init-state files are torch pickles: read weights-only, numpy's arrays admitted, anything else
    refused in one line naming the file, and its code never runs."""
    import pickle
    import warnings

    import pytest
    import torch

    from premover_data.errors import InputError
    from premover_data.sources.vla_arena import init_states, read_init_states

    states = np.random.default_rng(0).random((2, 47))
    good = tmp_path / "good.pruned_init"
    torch.save(states, good)
    np.testing.assert_array_equal(np.asarray(read_init_states(good)), states)

    ran = tmp_path / "ran"

    class Payload:
        def __reduce__(self):
            return open, (str(ran), "w")

    bad = tmp_path / "bad.pruned_init"
    torch.save([states[0], Payload()], bad)
    with pytest.raises(InputError) as caught:
        read_init_states(bad)
    assert not ran.exists()
    assert str(caught.value) == (f"{bad}: not an init-state file of numeric arrays: it holds _io.open, refused "
                                 f"unread (a pickle can run code)")
    legacy = tmp_path / "legacy.pruned_init"  # a plain pickle of protocol 4, not torch's zip: torch warns of it
    legacy.write_bytes(pickle.dumps([states[0], Payload()], protocol=4))
    with pytest.raises(InputError) as caught, warnings.catch_warnings(record=True) as warned:
        warnings.simplefilter("always")
        read_init_states(legacy)
    assert not ran.exists() and [str(w.message) for w in warned] == []  # the refusal's line alone
    assert str(caught.value) == (f"{legacy}: not an init-state file of numeric arrays: it holds other objects, "
                                 f"refused unread (a pickle can run code)")
    packaged = next((default_tasks_root() / "bddl_files").glob("*/level_0/*.bddl"))
    assert np.asarray(init_states(packaged)).dtype == np.float64  # a packaged file, as VLA-Arena saved it
