"""The policy's transforms as named steps (transforms/steps.py): what each orientation is, the chains the stages
apply and the descriptions they record in meta/info.json."""

import json

import numpy as np
import pytest

from premover_data.transforms.orientation import Orientation
from premover_data.transforms.resize import Resize
from premover_data.transforms.steps import (ROBOT_STATE, Chain, KeepDims, Orient, RobosuiteFrame, policy_images,
                                            policy_masks)


def test_orientations_of_a_render():
    """From MuJoCo's top-down render: the policy's view is it mirrored left-right (robosuite's obs turned 180
    degrees), upright is the render itself, robosuite's is it upside down (GL rows), as LIBERO's files store it."""
    render = np.random.default_rng(0).integers(0, 255, (32, 32, 3), dtype=np.uint8)
    expected = {Orientation.policy: render[:, ::-1], Orientation.upright: render, Orientation.robosuite: render[::-1]}
    for orientation, image in expected.items():
        assert np.array_equal(policy_masks(orientation)(render), image), orientation
        assert np.array_equal(policy_images(32, Resize.openpi, orientation, rendered=True)(render), image)
    obs = RobosuiteFrame()(render)
    assert np.array_equal(Orient(Orientation.policy)(obs), obs[::-1, ::-1])  # openpi's client: obs[::-1, ::-1]


def test_chains_compose_in_order_and_describe_themselves():
    chain = policy_images(224, Resize.lerobot, rendered=True)
    assert [s["step"] for s in chain.describe()] == ["robosuite_frame", "orient", "resize"]
    assert chain.describe()[1]["orientation"] == "policy" and chain.describe()[2] == {
        "step": "resize", "size": 224, "method": "lerobot", "how": chain.steps[2].describe()["how"]}
    assert "cv2.INTER_LINEAR" in chain.describe()[2]["how"]
    assert np.asarray(chain(np.zeros((256, 256, 3), np.uint8))).shape == (224, 224, 3)
    assert Chain((KeepDims(3), KeepDims(2)))(np.arange(10)).tolist() == [0, 1]
    assert chain.then(KeepDims(1)).describe()[-1] == {"step": "keep_dims", "dims": 1, "how": KeepDims.how}
    json.dumps(chain.describe())  # what meta/info.json holds


def test_replay_records_the_chains_it_applied(replayed):
    """The frames' info names every step of the images', masks' and state's transforms, with their settings."""
    _, frames = replayed
    info = json.loads((frames / "meta" / "info.json").read_text())
    recorded = info["details"]["transforms"]
    assert [(s["step"], s.get("orientation"), s.get("size"), s.get("method")) for s in recorded["image"]] == [
        ("robosuite_frame", None, None, None), ("orient", "policy", None, None), ("resize", None, 224, "openpi")]
    assert [s["step"] for s in recorded["mask"]] == ["robosuite_frame", "orient"]
    assert recorded["state"] == ROBOT_STATE.describe()
    assert recorded["image"][2]["method"] == info["config"]["resize"] == info["details"]["resize"]["method"]


def test_cache_records_the_models_own_image_preprocessing(cached):
    _, out, _ = cached
    recorded = json.loads((out / "meta" / "info.json").read_text())["details"]["transforms"]
    assert recorded["image"] == [{"step": "model_input", "resolution": [224, 224],
                                  "how": recorded["image"][0]["how"]}]
    assert "_preprocess_images" in recorded["image"][0]["how"]


def test_the_action_chain_names_its_statistics(tmp_path):
    """openpi's statistics file, or the checkpoint's LeRobot postprocessor, then the robot's 7 dims."""
    pytest.importorskip("lerobot")
    from premover_data.backbones.actions import action_postprocessor, write_norm_stats
    from premover_data.backbones.tiny import make_tiny_checkpoint

    lerobot = make_tiny_checkpoint(tmp_path / "q", state_normalization="QUANTILES")
    described = action_postprocessor(str(lerobot)).describe()
    assert [s["step"] for s in described] == ["lerobot_postprocessor", "keep_dims"]
    assert described[0]["pipeline"] == f"{lerobot}/policy_postprocessor.json" and described[1]["dims"] == 7
    stats = tmp_path / "stats.json"
    write_norm_stats({"actions": {"q01": -np.ones(5), "q99": np.ones(5)}}, stats)
    described = action_postprocessor(str(make_tiny_checkpoint(tmp_path / "plain")), stats).describe()
    assert [(s["step"], s.get("statistics"), s["dims"]) for s in described] == [
        ("unnormalize", str(stats), 5), ("keep_dims", None, 7)]
