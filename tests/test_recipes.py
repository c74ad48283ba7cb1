"""Recipe v2's replay (recipes.py, arXiv 2605.12160 Appendix A): the grasp step and the phase rule on hand-computed
cases, the destination from the goal, every instance's coverage against robosuite's own segmentation, the 0.02
threshold, and v1's record unchanged."""

import io
import json

import numpy as np
import pyarrow.dataset as ds
import pytest
from PIL import Image

from premover_data import api
from premover_data.errors import ConfigError
from premover_data.recipes import DESTINATION, TARGET, Recipe, frame_phase, grasp_step
from premover_data.schema import GRID, PATCHES
from premover_data.stages.replay import ReplayConfig
from tests.factories import SUITE, TASK, robosuite_observation


def test_the_grasp_is_the_first_closing_command_and_the_target_lasts_three_frames_after_it():
    actions = np.zeros((30, 7))
    actions[:, -1] = -1.0  # LIBERO's open
    assert grasp_step(actions) is None
    actions[9:14, -1], actions[20:, -1] = 1.0, 0.5
    assert grasp_step(actions) == 9
    assert [frame_phase(k, 9, "plate_1") for k in (0, 9, 12, 13, 29)] == [TARGET] * 3 + [DESTINATION] * 2
    assert frame_phase(29, None, "plate_1") == TARGET and frame_phase(29, 9, None) == TARGET


def test_the_destination_is_the_placement_goals_second_argument():
    from premover_data.sources import libero
    from premover_data.sources.bddl import read_bddl

    def destination(suite, task):
        return read_bddl(libero.bddl_path(suite, task)).destination

    assert destination(SUITE, TASK) == "plate_1"  # (On akita_black_bowl_1 plate_1)
    assert destination("libero_object", "pick_up_the_alphabet_soup_and_place_it_in_the_basket") == "basket_1"
    assert destination("libero_goal", "open_the_middle_drawer_of_the_cabinet") is None  # (Open ...): no placement


def test_a_region_is_the_patches_an_instance_covers_more_than_two_percent_of():
    from premover_data.artifacts.frames import instance_region, phase_region

    coverage = np.zeros(PATCHES)
    coverage[:3] = [5 / 256, 6 / 256, 0.02]  # 0.0195, 0.0234, exactly 0.02: only the middle one exceeds it
    row = {"scene_instances": ["plate_1", "akita_black_bowl_1"], "manipulated": "akita_black_bowl_1",
           "destination": "plate_1", "phase": DESTINATION,
           "agentview_instance_coverage": [coverage.astype(np.float16).tolist(), [1.0] * PATCHES]}
    assert np.flatnonzero(instance_region(row, "agentview", "plate_1")).tolist() == [1]
    assert np.array_equal(phase_region(row, "agentview"), instance_region(row, "agentview", "plate_1"))
    assert phase_region({**row, "phase": TARGET}, "agentview").all()
    assert not instance_region(row, "agentview", None).any() and not instance_region(row, "agentview", "x").any()


def test_every_instances_coverage_matches_robosuites_instance_segmentation(tmp_path):
    """Same scene, same state as robosuite renders it: each BDDL instance's patch coverage equals the one computed
    from robosuite's instance segmentation (turned as the policy sees it), objects and fixtures alike."""
    from premover_data.stages import replay as stage
    from premover_data.stages.replay import WorkerScene

    obs, robosuite_instances, demo, spec = robosuite_observation(tmp_path)
    config = ReplayConfig(image_size=256, fidelity_frames=0, recipe=Recipe.v2)
    with WorkerScene() as worker:
        rows, report = stage.replay_demo(worker, demo, stage.scene_for(worker, demo, config, {}), config, None)
    row = rows[0]
    assert row["scene_instances"] == list(spec.instances) and report["destination"] == "plate_1"
    compared = [name for name in spec.instances if name in robosuite_instances]
    assert {"akita_black_bowl_1", "akita_black_bowl_2", "plate_1", "wooden_cabinet_1"} <= set(compared)
    for view, key in (("agentview", "agentview"), ("eye_in_hand", "robot0_eye_in_hand")):
        seg = obs[f"{key}_segmentation_instance"][::-1, ::-1, 0]
        coverage = np.asarray(row[f"{view}_instance_coverage"], dtype=np.float64)
        assert coverage.shape == (len(spec.instances), PATCHES)
        for name in compared:
            mask = seg == robosuite_instances.index(name) + 1
            expected = mask.reshape(GRID, 16, GRID, 16).mean(axis=(1, 3)).reshape(-1)
            got = coverage[list(spec.instances).index(name)]
            assert np.abs(got - expected).max() < 0.02, (view, name)
        # the targets' own columns are the same coverage, computed from the targets alone
        for t, target in enumerate(row["targets"]):
            assert np.array_equal(row[f"{view}_target_coverage"][t],
                                  row[f"{view}_instance_coverage"][list(spec.instances).index(target)])
    assert coverage[list(spec.instances).index("plate_1")].sum() > 0  # the comparison saw real pixels


def test_a_demo_switches_to_the_destination_three_frames_after_its_grasp(v2_replayed, replayed, tmp_path):
    """demo_0's gripper closes first at step 9: frames through step 12 supervise the bowl, later ones the plate;
    demo_1 keeps its own recording's grasp. v2 records its recipe; v1 records none, and v2's frames carry v1's
    columns unchanged. `show frames` draws the switch."""
    from premover_data.show import frames_grid, phase_switch

    frames, own = v2_replayed
    rows = ds.dataset(frames / "data", format="parquet").to_table().to_pylist()
    demo0 = [r for r in rows if r["demo_index"] == 0]
    assert [(r["frame_index"], r["phase"]) for r in demo0] == [
        (0, TARGET), (8, TARGET), (16, DESTINATION), (24, DESTINATION), (32, DESTINATION)]
    assert {(r["grasp_step"], r["destination"]) for r in demo0} == {(9, "plate_1")}
    assert own is not None and {r["grasp_step"] for r in rows if r["demo_index"] == 1} == {own}
    info = json.loads((frames / "meta" / "info.json").read_text())
    assert info["config"]["recipe"] == "v2" and info["schema"]["name"] == "frames_v2"
    v1_info = json.loads((replayed[1] / "meta" / "info.json").read_text())
    assert "recipe" not in v1_info["config"] and v1_info["schema"]["name"] == "frames"
    v1 = {r["frame_key"]: r for r in ds.dataset(replayed[1] / "data", format="parquet").to_table().to_pylist()}
    for row in rows:
        assert {k: row[k] for k in v1[row["frame_key"]]} == v1[row["frame_key"]], row["frame_key"]
    picture = frames_grid(frames, tmp_path / "frames.png")
    assert Image.open(io.BytesIO(picture.read_bytes())).size[0] == 8 * 224  # two views x four tiles
    from premover_data.artifacts.frames import Frames

    table = Frames(frames).table()
    picked = [(table["frame_index"][i].as_py(), table["phase"][i].as_py()) for i in phase_switch(table)]
    assert picked == [(0, TARGET), (8, TARGET), (16, DESTINATION), (32, DESTINATION)]


INSTRUCTION = "pick up the black bowl between the plate and the ramekin and place it on the plate"  # 17 words


def test_v2_prefixes_keep_the_complete_instruction_and_both_sides_of_the_cutoff():
    from premover_data.language.prefixes import v2_frames, v2_word_counts

    for rank in range(6):
        counts = v2_word_counts(17, 11, "ep", rank)
        assert len(counts) == 8 == len(set(counts)) and {10, 11, 17} <= set(counts) and counts == sorted(counts)
    assert {1, 17} <= set(v2_word_counts(17, 1, "ep", 0)) and 0 not in v2_word_counts(17, 1, "ep", 0)
    assert v2_word_counts(3, 3, "ep", 0) == [1, 2, 3] and v2_word_counts(1, 1, "ep", 0) == [1]
    assert v2_frames(list(range(0, 40, 4))) == list(range(0, 40, 4))
    picked = v2_frames(list(range(100)))
    assert len(picked) == 16 and picked[0] == 0 and picked[-1] == 99


def test_what_a_prefix_identifies_and_the_status_of_every_other_object():
    """LIBERO-Spatial task 0's scene: the bowl is identified at word 11 ('... and the ramekin'), the plate as the
    destination only by the last word (its first mention is a landmark); the other bowl is named, then excluded."""
    from premover_data.language.referents import destination_identified, object_statuses
    from premover_data.sources import libero
    from premover_data.sources.bddl import read_bddl

    scene = read_bddl(libero.bddl_path(SUITE, TASK)).instances
    assert destination_identified(INSTRUCTION, "plate_1", scene, target_end=5) == 17
    assert destination_identified("put the bowl on the plate", "plate_1", scene, target_end=3) == 6
    assert destination_identified(INSTRUCTION, "flat_stove_1", scene, target_end=5) is None

    def statuses(count):
        prefix = " ".join(INSTRUCTION.split()[:count])
        named = object_statuses(prefix, scene, "akita_black_bowl_1", "plate_1", count >= 11, count >= 17)
        return dict(zip(scene, named))

    assert list(scene) == ["main_table", "wooden_cabinet_1", "flat_stove_1", "akita_black_bowl_1",
                           "akita_black_bowl_2", "cookies_1", "glazed_rim_porcelain_ramekin_1", "plate_1"]
    assert statuses(2) == {"main_table": "surface", "wooden_cabinet_1": "unnamed", "flat_stove_1": "unnamed",
                           "akita_black_bowl_1": "target", "akita_black_bowl_2": "unnamed", "cookies_1": "unnamed",
                           "glazed_rim_porcelain_ramekin_1": "unnamed", "plate_1": "destination"}
    assert statuses(5)["akita_black_bowl_2"] == "named"  # "black bowl": not told apart yet
    assert statuses(10)["glazed_rim_porcelain_ramekin_1"] == "unnamed"
    eleven = statuses(11)
    assert eleven["akita_black_bowl_2"] == "excluded" and eleven["glazed_rim_porcelain_ramekin_1"] == "named"


def test_the_regions_a_loss_gets(v2_replayed):
    """On the v2 prefixes of the v2 frames: the focus mask is the phase's region only once the prefix identifies
    it; the contrastive regions weight the other bowl 4 once excluded, an unnamed object 2, a landmark 1, and
    leave out the target, the destination and the table."""
    from premover_data.artifacts.frames import instance_region
    from premover_data.artifacts.regions import contrastive_regions, supervision_mask
    from premover_data.stages.prefixes import PrefixesConfig

    frames, _ = v2_replayed
    out = frames.parent / "prefixes"
    api.prefixes(frames, out, PrefixesConfig(recipe=Recipe.v2))
    info = json.loads((out / "meta" / "info.json").read_text())
    assert info["schema"]["name"] == "prefixes_v2" and info["config"]["recipe"] == "v2"
    prefixes = ds.dataset(out / "data", format="parquet").to_table().to_pylist()
    by_frame = {r["frame_key"]: r for r in ds.dataset(frames / "data", format="parquet").to_table().to_pylist()}
    assert len(prefixes) == 8 * len(by_frame)
    for p in prefixes:
        assert p["target_identified"] == (p["prefix_words"] >= 11) == p["label"]
        assert p["destination_identified"] == (p["prefix_words"] == 17) and p["destination_words"] == 17
    demo0 = {(by_frame[p["frame_key"]]["frame_index"], p["prefix_words"]): p for p in prefixes
             if by_frame[p["frame_key"]]["demo_index"] == 0}
    first, later = by_frame[next(k for k in by_frame if k.endswith("demo_0/00000"))], \
        by_frame[next(k for k in by_frame if k.endswith("demo_0/00016"))]

    def region(frame, instance):
        return np.concatenate([instance_region(frame, v, instance) for v in ("agentview", "eye_in_hand")])

    assert not supervision_mask(first, demo0[(0, 10)]).any()
    assert np.array_equal(supervision_mask(first, demo0[(0, 11)]), region(first, "akita_black_bowl_1"))
    assert not supervision_mask(later, demo0[(16, 11)]).any()  # the plate is not yet the destination
    assert np.array_equal(supervision_mask(later, demo0[(16, 17)]), region(later, "plate_1"))
    assert region(first, "akita_black_bowl_1").any() and region(later, "plate_1").any()
    regions = contrastive_regions(first, demo0[(0, 11)])
    assert np.array_equal(regions.positive, region(first, "akita_black_bowl_1")) and not regions.empty
    weights = dict(zip(regions.instances, regions.weights))
    assert weights.get("akita_black_bowl_2") == 4.0 and weights.get("glazed_rim_porcelain_ramekin_1") in (1.0, None)
    assert "main_table" not in weights and "plate_1" not in weights and "akita_black_bowl_1" not in weights
    assert set(weights.values()) <= {4.0, 2.0, 1.0} and 2.0 in weights.values()
    assert contrastive_regions(first, demo0[(0, 10)]).empty  # nothing identified: no positive, zero loss


def test_a_negative_region_mostly_inside_the_positive_one_is_dropped():
    from premover_data.artifacts.regions import contrastive_regions

    def coverage(patches):
        c = np.zeros(PATCHES)
        c[patches] = 0.5
        return c.tolist()

    frame = {"scene_instances": ["bowl", "plate", "cup", "lid"], "manipulated": "bowl", "destination": "plate",
             "phase": TARGET, "agentview_instance_coverage": [coverage([0, 1, 2, 3]), coverage([]),
                                                              coverage([2, 3, 4]), coverage([3, 4, 5, 6])]}
    prefix = {"target_identified": True, "destination_identified": False,
              "object_status": ["target", "destination", "named", "excluded"]}
    regions = contrastive_regions(frame, prefix, views=("agentview",))
    assert np.flatnonzero(regions.positive).tolist() == [0, 1, 2, 3]
    assert regions.instances == ["lid"] and regions.weights == [4.0]  # cup: 2 of its 3 patches overlap


def test_v2_stages_refuse_v1_inputs(replayed, prefixes_dir, backbone_dir, tmp_path):
    """prefixes on v1 frames, cache-hidden on v1 frames or prefixes: one line before any work, nothing written."""
    from premover_data.stages.cache_hidden import CacheConfig
    from premover_data.stages.prefixes import PrefixesConfig

    with pytest.raises(ConfigError, match=rf"^{replayed[1]}: a replay output of recipe v1, but prefixes --recipe v2 "
                                          rf"needs recipe v2's: re-run replay with --recipe v2$"):
        api.prefixes(replayed[1], tmp_path / "p", PrefixesConfig(recipe=Recipe.v2))
    with pytest.raises(ConfigError, match=r"a replay output of recipe v1, but cache-hidden --recipe v2"):
        api.cache_hidden(replayed[1], prefixes_dir, tmp_path / "h",
                         CacheConfig(checkpoint=str(backbone_dir), recipe=Recipe.v2))
    assert not (tmp_path / "p").exists() and not (tmp_path / "h").exists()


def test_a_v2_cache_holds_the_chosen_layers_as_single_layer_caches_do_and_every_layers_pooled_inputs(
        v2_replayed, v2_cached, cached, tmp_path):
    """Recipe v2 caching layers 3 and 12 in one forward through every layer: each stored layer's image and prefix
    states equal, bit for bit, a v1 cache of that one layer (the same pairs, the same batches); the pooled image
    input of a stored layer is the mean of its stored patch states; every one of the 18 layers has both pooled
    inputs."""
    import torch

    from premover_data.artifacts.hidden import HiddenCache
    from premover_data.errors import ArtifactError
    from premover_data.stages.cache_hidden import CacheConfig

    (frames, _), (prefixes, v2_out) = v2_replayed, v2_cached  # the v2 cache: layers 3 and 12, batches of 8
    v1_config = cached[2]
    by_layer = {}
    for layer in (12, 3):  # v1 caches of the same pairs
        by_layer[layer] = tmp_path / f"v1_layer{layer}"
        api.cache_hidden(frames, prefixes, by_layer[layer], CacheConfig(**{**vars(v1_config), "layer": layer}))
    v2, by_layer = HiddenCache(v2_out), {k: HiddenCache(v) for k, v in by_layer.items()}
    info = json.loads((v2_out / "meta" / "info.json").read_text())
    assert v2.layers == (3, 12) and info["details"]["depth"] == 18
    assert info["config"]["recipe"] == "v2" and info["config"]["layers"] == [3, 12]
    assert "recipe" not in json.loads((cached[1] / "meta" / "info.json").read_text())["config"]
    assert len(v2.index) == len(by_layer[12].index) > 0 and {r["layer"] for r in v2.index} == {-1}
    for i in range(len(v2.index)):
        for layer, single in by_layer.items():
            ours, theirs = v2.pair(i, layer), single.pair(i)
            assert torch.equal(ours[0], theirs[0]) and torch.equal(ours[1], theirs[1]), (i, layer)
        pooled_image, pooled_lang = v2.pooled(i)
        assert pooled_image.shape == pooled_lang.shape == (18, v2.width)
        assert torch.isfinite(pooled_lang).all() and torch.isfinite(pooled_image).all()
        assert torch.allclose(pooled_image[12], by_layer[12].pair(i)[0].float().mean(0), atol=1e-6)
    with pytest.raises(ArtifactError, match="a recipe v2 cache of layers \\[3, 12\\]: name one"):
        v2.pair(0)
    with pytest.raises(ArtifactError, match="a v1 cache holds no pooled readiness inputs"):
        by_layer[12].pooled(0)
    with pytest.raises(ConfigError, match="--layers 18: the backbone has layers 0..17"):
        api.cache_hidden(frames, prefixes, tmp_path / "x",
                         CacheConfig(**{**vars(v1_config), "recipe": Recipe.v2, "layers": (18,)}))
    with pytest.raises(ConfigError, match="--layers is recipe v2's"):
        CacheConfig(layers=(3,))


def test_replays_projection_counts_the_frames_and_pairs_recipe_v2_keeps():
    from premover_data.stages.replay import projection

    assert projection(2, "", 50) == ("2 demos: 50 frames, 200 (frame, prefix) pairs; a full-size pi05 bf16 cache of "
                                     "them: 0.4 GiB")
    # 32 frames kept (at most 16 a demo) x 8 prefixes; 256 x (512 + 12) tokens x 2048 x 2 bytes = 0.51 GiB
    assert projection(2, "", 50, 32) == ("2 demos: 50 frames, of which recipe v2's prefixes keep 32: at most 256 "
                                         "(frame, prefix) pairs; a full-size pi05 bf16 cache of them: 0.5 GiB per "
                                         "stored layer")
