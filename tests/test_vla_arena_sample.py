"""The project's readers on files VLA-Arena's own code recorded (robosuite 1.5.1; ../shared/vla-arena-sample, the
team's folder, not the product's: skipped when it is absent, as on a plain clone)."""

from pathlib import Path

import pytest

from premover_data.sources.demo import Layout
from premover_data.sources.read import read_demos
from premover_data.sources.vla_arena import PACKAGED_TASKS, find_task_bddl

SAMPLE = Path(__file__).resolve().parents[2] / "shared" / "vla-arena-sample"
pytestmark = [pytest.mark.sample_data,
              pytest.mark.skipif(not SAMPLE.is_dir(), reason=f"{SAMPLE} absent: the team's sample recordings")]

BANANA = "distractor_dynamic_distractors_banana_on_plate_L1.hdf5"
LEMON = "safety_hazard_avoidance_lemon_on_white_bowl_stove_on_L1.hdf5"
LEMON_NOOPS = "level_1/pick_up_the_lemon_and_place_it_on_the_white_bowl_with_the_stove_turned_on_demo.hdf5"


@pytest.mark.parametrize("name, layout, suite, width, steps, views", [
    (BANANA, Layout.LIBERO, "distractor_dynamic_distractors/level_1", 58, 35, ["agentview"]),
    (LEMON, Layout.LIBERO, "safety_hazard_avoidance/level_1", 47, 35, ["agentview"]),
    (LEMON_NOOPS, Layout.VLA_ARENA_NOOPS, "safety_hazard_avoidance/level_1", 47, 20, ["agentview", "eye_in_hand"]),
])
def test_readers_on_vla_arenas_own_recordings(name, layout, suite, width, steps, views):
    demos, problems = read_demos(SAMPLE / name)
    assert problems == [] and len(demos) == 2
    d = demos[-1]
    assert (d.layout, d.benchmark, d.suite) == (layout, "vla_arena", suite)
    assert d.states.shape == (steps, width) and sorted(d.images) == views
    assert d.instruction.lower() == d.bddl_language.lower() and d.instruction.startswith("Pick up the ")
    assert (d.model_xml is None) == (layout is Layout.VLA_ARENA_NOOPS)
    # the packaged task files hold the very BDDL these recordings carry (or, for no-noops files, supply it)
    packaged = find_task_bddl(PACKAGED_TASKS, d.task, "level_1", None)
    assert packaged is not None and packaged.read_text() == d.bddl


@pytest.fixture(scope="module")
def arena_frames(tmp_path_factory):
    """VLA-Arena's two group files replayed with the sample's extra asset root."""
    from premover_data import api
    from premover_data.stages.replay import ReplayConfig

    out = tmp_path_factory.mktemp("arena-frames")
    config = ReplayConfig(frame_stride=8, fidelity_frames=3, demos_per_shard=2, asset_roots=(str(SAMPLE / "assets"),))
    return api.replay(out, config, files=[SAMPLE / LEMON, SAMPLE / BANANA]), out


def test_vla_arena_files_replay_with_their_cameras_fidelity(arena_frames):
    import json

    from premover_data import paths
    from premover_data.artifacts.frames import Frames

    report, out = arena_frames
    assert report.problems == () and report.rows == 4 * 5  # 4 demos x ceil(35 / 8) frames
    per_demo = json.loads((out / paths.REPORT).read_text())["per_demo"]
    # only agentview is stored; the lemon scene is static (0.36 measured), the banana one has a mocap-driven toy
    # train whose poses are not in `states` (1.3 to 1.9 measured)
    assert all(set(d["fidelity_mad"]) == {"agentview"} and d["fidelity_ok"] for d in per_demo)
    assert max(d["fidelity_mad"]["agentview"] for d in per_demo if "lemon" in d["episode"]) < 0.6
    table = Frames(out).table(columns=["task", "targets", "agentview_target_visible", "eye_in_hand_empty"])
    targets = dict(zip(table["task"].to_pylist(), table["targets"].to_pylist()))
    assert sorted(targets["pick_up_the_banana_and_put_it_on_the_plate"]) == ["banana_1", "ceramic_plate_1"]
    assert all(all(v) for v in table["agentview_target_visible"].to_pylist())  # every target in view, every frame
    info = json.loads((out / paths.INFO).read_text())
    assert info["config"]["asset_roots"] == [str((SAMPLE / "assets").resolve())]


@pytest.mark.parametrize("name", [LEMON, BANANA])
def test_policy_state_matches_the_proprio_vla_arena_stored(name):
    """obs[i] follows states[i+1]: robosuite 1.5.1's ee_pos, ee_ori and gripper_states of obs[i] against our 8-d
    state of states[i+1] (robosuite observes one physics substep before the stored state: 0.53 mm measured)."""
    import h5py
    import numpy as np

    from premover_data.sim.robot import PolicyState
    from premover_data.sim.scene import Scene, asset_roots

    with h5py.File(SAMPLE / name, "r") as f:
        demo = f["data/demo_1"]
        scene = Scene.from_xml(demo.attrs["model_file"], asset_roots((str(SAMPLE / "assets"),)))
        states = demo["states"][()]
        stored = np.concatenate([demo["obs/ee_pos"][()], demo["obs/ee_ori"][()], demo["obs/gripper_states"][()]], 1)
    state_of = PolicyState(scene.model)
    ours = []
    for i in range(len(states) - 1):
        scene.set_state(states[i + 1])
        ours.append(state_of(scene.data))
    diff = np.abs(np.array(ours) - stored[:-1])
    assert diff[:, :3].max() < 1e-3 and diff[:, 3:6].max() < 2e-3 and diff[:, 6:].max() < 1e-6


def test_a_missing_asset_names_the_file_and_the_roots(tmp_path):
    from premover_data import api
    from premover_data.stages.replay import ReplayConfig

    report = api.replay(tmp_path, ReplayConfig(frame_stride=20, fidelity_frames=0), files=[SAMPLE / LEMON])
    assert report.rows == 0 and len(report.problems) == 2
    line = str(report.problems[0])
    assert "not found locally, first stable_scanned_objects/lemon/" in line and "searched " in line
    assert "--asset-root" in line and "\n" not in line



def test_masks_match_robosuite_151s_own_rendering_and_segmentation(tmp_path):
    """tests/data/vla_arena_reference_masks.json: robosuite 1.5.1's MjSim and offscreen renderer, with its
    environments' camera settings, on the recorded model_file and states, targets by robosuite's naming rule
    (scripts/reference/vla_arena_masks.py, run in its own environment). Measured: within 5e-5, both cameras."""
    import json

    import numpy as np

    from premover_data import api
    from premover_data.artifacts.frames import Frames
    from premover_data.stages.replay import ReplayConfig

    reference = json.loads((Path(__file__).parent / "data" / "vla_arena_reference_masks.json").read_text())
    assert reference["robosuite"] == "1.5.1" and reference["size"] == 256
    config = ReplayConfig(frame_stride=10, fidelity_frames=0, asset_roots=(str(SAMPLE / "assets"),))
    api.replay(tmp_path, config, files=[SAMPLE / name for name in reference["files"]])
    rows = Frames(tmp_path).table().to_pylist()
    compared = 0
    for entry in reference["files"].values():
        for k, views in entry["coverage"].items():
            row, = [r for r in rows if r["frame_index"] == int(k) and r["demo_index"] == 0
                    and set(entry["targets"]) <= set(r["targets"])]
            for view, targets in views.items():
                for target, coverage in targets.items():
                    ours = np.asarray(row[f"{view}_target_coverage"][row["targets"].index(target)], dtype=float)
                    np.testing.assert_allclose(ours, coverage, atol=1e-3, err_msg=f"{k} {view} {target}")
                    compared += int(np.asarray(coverage).sum() > 0)
    assert compared == 2 * 4 * 2 * 2  # every target visible in every compared view: a real comparison


def test_no_noops_file_replays_in_a_borrowed_scene_flagged(tmp_path):
    """The no-noops lemon file in its group file's scene: every frame flagged `borrowed`, one warning per demo, and
    fidelity with obs[i] at states[i] (as regenerate_dataset.py records): 2.3 measured, 3.7 at states[i+1]."""
    import json

    from premover_data import api, paths
    from premover_data.artifacts.frames import Frames
    from premover_data.stages.replay import ReplayConfig

    config = ReplayConfig(frame_stride=5, fidelity_frames=4, asset_roots=(str(SAMPLE / "assets"),),
                          scene_from=str(SAMPLE / LEMON))
    result = api.replay(tmp_path, config, files=[SAMPLE / LEMON_NOOPS])
    assert result.problems == () and result.rows == 9 and len(result.warnings) == 2
    assert all("borrowed scene" in w and "not this demo's" in w for w in result.warnings)
    assert set(Frames(tmp_path).table(columns=["scene"])["scene"].to_pylist()) == {"borrowed"}
    report = json.loads((tmp_path / paths.REPORT).read_text())
    assert report["frames_with_guessed_fixture_poses"] == 9
    assert all(d["fidelity_mad"]["agentview"] < 3.0 for d in report["per_demo"])
    info = json.loads((tmp_path / paths.INFO).read_text())
    assert str(SAMPLE / LEMON) in info["inputs"]  # the borrowed scene's file is an input, with its checksum
