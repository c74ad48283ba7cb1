"""Real checkpoints, checked on tiny ones: refused when any weight would stay random, prompted and normalised as LeRobot
prompts them, LeRobot's dtype policy, cameras by name. References are LeRobot's own loader, processor and
`_preprocess_images`."""

import json
import shutil
import warnings

import numpy as np
import pytest
import torch

pytest.importorskip("lerobot")

from premover_data.backbones.cameras import camera_slots  # noqa: E402
from premover_data.backbones.options import PromptFormat  # noqa: E402
from premover_data.backbones.checkpoint import backbone_identity, detect_prompt_format  # noqa: E402
from premover_data.backbones.pi05 import Pi05Prefix, load_policy  # noqa: E402
from premover_data.backbones.prompts import LeRobotPrompts, resolve_prompt_format  # noqa: E402
from premover_data.backbones.tiny import make_tiny_checkpoint, shrunk, TinySizes  # noqa: E402
from premover_data.backbones.tokenizer import PipelineTokenizer, SplintrGemma  # noqa: E402
from premover_data.errors import ConfigError  # noqa: E402

OPENPI_CAMERAS = ("observation.images.base_0_rgb", "observation.images.left_wrist_0_rgb",
                  "observation.images.right_wrist_0_rgb")


def edited_copy(backbone_dir, tmp_path, edit):
    from safetensors.torch import load_file, save_file

    out = tmp_path / "edited"
    shutil.copytree(backbone_dir, out)
    tensors = load_file(str(backbone_dir / "model.safetensors"))
    edit(tensors)
    save_file(tensors, str(out / "model.safetensors"))
    return out


LAYER3 = "model.paligemma_with_expert.paligemma.model.language_model.layers.3.mlp.down_proj.weight"


@pytest.mark.parametrize("edit, said", [
    (lambda t: t.pop(LAYER3), rf"1 parameters missing \(first: {LAYER3}\)"),
    (lambda t: t.__setitem__(LAYER3.replace("down_proj", "down_projection"), t.pop(LAYER3)),
     r"1 parameters missing .* 1 unexpected tensors \(first: .*down_projection.weight\)"),
    (lambda t: t.__setitem__(LAYER3, t[LAYER3][:, :-1].contiguous()), r"1 tensors of the wrong shape"),
])
def test_a_checkpoint_that_leaves_a_weight_random_is_refused_in_one_line(backbone_dir, tmp_path, edit, said):
    with pytest.raises(ConfigError, match=said) as caught:
        load_policy(edited_copy(backbone_dir, tmp_path, edit))
    assert "\n" not in str(caught.value) and "refusing a partly random-init policy" in str(caught.value)


def test_missing_weights_file_is_refused(backbone_dir, tmp_path):
    out = tmp_path / "noweights"
    shutil.copytree(backbone_dir, out)
    (out / "model.safetensors").unlink()
    with pytest.raises(ConfigError, match="no model.safetensors"):
        load_policy(out)


def test_loaded_weights_equal_the_file_and_identity_is_their_sha256(backbone_dir):
    from safetensors.torch import load_file

    policy = load_policy(backbone_dir)
    stored = load_file(str(backbone_dir / "model.safetensors"))
    state = policy.state_dict()
    assert stored.keys() == state.keys()
    assert all(torch.equal(stored[k], state[k]) for k in stored)


def test_the_identity_covers_weights_config_statistics_and_precision(backbone_dir, tmp_path):
    """Whatever changes the hidden states, the prompt or the actions changes the identity; a README does not."""
    from premover_data.backbones.checkpoint import identity_files

    assert list(identity_files(backbone_dir)) == ["assets/premover/tiny/norm_stats.json", "config.json",
                                                 "model.safetensors"]
    base = backbone_identity(backbone_dir, "float32")
    assert backbone_identity(backbone_dir, "bfloat16") != base
    copy = tmp_path / "copy"
    shutil.copytree(backbone_dir, copy)
    assert backbone_identity(copy, "float32") == base  # the same files anywhere
    (copy / "README.md").write_text("notes")
    assert backbone_identity(copy, "float32") == base
    for name in ("config.json", "assets/premover/tiny/norm_stats.json"):
        edited = tmp_path / name.replace("/", "_")
        shutil.copytree(backbone_dir, edited)
        (edited / name).write_text((edited / name).read_text().replace("0", "1", 1))
        assert backbone_identity(edited, "float32") != base, name


def test_a_weight_file_lerobot_fails_to_read_is_refused_not_loaded_random(backbone_dir, monkeypatch):
    """LeRobot's from_pretrained prints 'Could not load state dict' and returns its random-init model when its own
    read of model.safetensors fails; the values check refuses it and quotes LeRobot."""
    import safetensors.torch

    def unreadable(*_args, **_kwargs):
        raise OSError("simulated read failure")

    monkeypatch.setattr(safetensors.torch, "load_file", unreadable)
    with pytest.raises(ConfigError, match=r"tensors whose values differ from the file .* LeRobot said: Returning "
                                          r"model without loading pretrained weights; refusing") as caught:
        load_policy(backbone_dir)
    assert "\n" not in str(caught.value)


def test_bfloat16_follows_lerobots_own_loader(backbone_dir):
    """LeRobot's dtype policy: bf16 except the vision tower, projector and norms. The reference is LeRobot's own
    from_pretrained with config.dtype = bfloat16, not a cast of the whole policy."""
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.policies.pi05.modeling_pi05 import PI05Policy

    ours = {k: v.dtype for k, v in load_policy(backbone_dir, precision="bfloat16").named_parameters()}
    config = PreTrainedConfig.from_pretrained(str(backbone_dir))
    config.dtype = "bfloat16"
    with shrunk(TinySizes()):
        reference = PI05Policy.from_pretrained(str(backbone_dir), config=config)
    assert ours == {k: v.dtype for k, v in reference.named_parameters()}
    assert {v for k, v in ours.items() if "vision_tower" in k or "layernorm" in k} == {torch.float32}
    assert {v for k, v in ours.items() if "language_model" in k and "q_proj" in k} == {torch.bfloat16}
    with pytest.raises(ConfigError, match="dtype must be one of bfloat16, float32"):
        load_policy(backbone_dir, precision="float16")


def test_camera_slots_by_name():
    assert camera_slots(["observation.images.image", "observation.images.wrist_image"]) == ("agentview",
                                                                                           "eye_in_hand")
    assert camera_slots(["observation.images.image2", "observation.images.image"]) == ("eye_in_hand", "agentview")
    assert camera_slots(OPENPI_CAMERAS) == ("agentview", "eye_in_hand", None)
    assert camera_slots(["observation.images.image"]) == ("agentview",)
    with pytest.raises(ConfigError, match="'observation.images.cam_high' is not a known camera name"):
        camera_slots(["observation.images.cam_high"])
    with pytest.raises(ConfigError, match="take the same view"):
        camera_slots(["observation.images.image", "observation.images.base_0_rgb"])


@pytest.mark.parametrize("cameras, views", [
    (OPENPI_CAMERAS, ("agentview", "eye_in_hand")),
    (("observation.images.wrist_image", "observation.images.image"), ("agentview", "eye_in_hand")),
    (("observation.images.image",), ("agentview",)),
])
def test_cameras_feed_the_slots_as_lerobots_preprocess_images(tmp_path, cameras, views):
    """The prefix our views build equals the one LeRobot's `_preprocess_images` + `embed_prefix` build from a batch
    keyed by the checkpoint's own camera names (missing slots: LeRobot's -1 image and zero mask), and the cached
    image tokens are the views' own, in VIEWS order."""
    from lerobot.policies.common.vla_utils import make_att_2d_masks, prepare_attention_masks_4d

    checkpoint = make_tiny_checkpoint(tmp_path / "ckpt", cameras=cameras)
    policy = load_policy(checkpoint)
    encoder = Pi05Prefix(policy, SplintrGemma(), layer=12)
    assert encoder.views == views
    rng = np.random.default_rng(1)
    images = {"agentview": rng.integers(0, 256, (2, 224, 224, 3), dtype=np.uint8),
              "eye_in_hand": rng.integers(0, 256, (2, 224, 224, 3), dtype=np.uint8)}
    tokens = encoder.tokenize(["pick up the black bowl", "pick up"], [None, None])
    embs, masks = encoder.embed_images(images)
    ours = encoder.hidden(embs, masks, tokens)
    name_of = dict(zip(encoder.slots, cameras))
    batch = {name_of[v]: torch.as_tensor(images[v]).permute(0, 3, 1, 2).float() / 255 for v in views}
    with torch.inference_mode():
        lr_images, lr_masks = policy._preprocess_images(batch)
        full, pad, att = policy.model.embed_prefix(lr_images, lr_masks, tokens.ids, tokens.mask)
        out = encoder.lm.forward(inputs_embeds=full, attention_mask=prepare_attention_masks_4d(
            make_att_2d_masks(pad, att)), position_ids=torch.cumsum(pad, 1) - 1, output_hidden_states=True,
            use_cache=False)
    torch.testing.assert_close(ours, out.hidden_states[13], rtol=0, atol=0)
    stored = ours[:, encoder.view_tokens(256)]
    assert stored.shape[1] == 256 * len(views)
    for i, view in enumerate(views):  # each stored view is its own image's, whatever its slot
        alone = policy.model.paligemma_with_expert.embed_image(encoder.preprocess(images[view]))
        position = encoder.embedding_order().index(view)
        torch.testing.assert_close(embs[:, position * 256:(position + 1) * 256], alone, rtol=0, atol=0)
        torch.testing.assert_close(stored[:, i * 256:(i + 1) * 256], ours[:, position * 256:(position + 1) * 256])


@pytest.fixture(scope="module", params=["MEAN_STD", "QUANTILES"])
def lerobot_checkpoint(request, tmp_path_factory):
    return make_tiny_checkpoint(tmp_path_factory.mktemp(request.param), state_normalization=request.param)


def test_auto_prompt_format_reads_the_checkpoint(lerobot_checkpoint, backbone_dir):
    assert detect_prompt_format(lerobot_checkpoint) == PromptFormat.lerobot
    assert detect_prompt_format(backbone_dir) == PromptFormat.openpi
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert resolve_prompt_format("auto", lerobot_checkpoint) == PromptFormat.lerobot
    with pytest.warns(UserWarning, match="--prompt-format openpi forced, but .* trained with the lerobot prompt"):
        assert resolve_prompt_format("openpi", lerobot_checkpoint) == PromptFormat.openpi
    with pytest.raises(ConfigError, match="no policy_preprocessor.json"):
        LeRobotPrompts(backbone_dir, SplintrGemma())


def test_lerobot_prompt_tokens_equal_lerobots_own_preprocessor(lerobot_checkpoint):
    """The token ids our encoder feeds equal what the checkpoint's saved LeRobot preprocessor gives (its normaliser
    with its own mapping and statistics, its state-prompt step, its tokenizer step), for raw LIBERO-scale states."""
    from lerobot.processor import PolicyProcessorPipeline

    tokenizer = SplintrGemma()
    encoder = Pi05Prefix(load_policy(lerobot_checkpoint), tokenizer, layer=12,
                         prompts=LeRobotPrompts(lerobot_checkpoint, tokenizer))
    reference = PolicyProcessorPipeline.from_pretrained(
        str(lerobot_checkpoint), config_filename="policy_preprocessor.json",
        overrides={"tokenizer_processor": {"tokenizer": PipelineTokenizer(tokenizer)}})
    rng = np.random.default_rng(2)
    states = [rng.normal(0, 0.3, 8).astype(np.float32) for _ in range(3)]
    prefixes = ["pick up the black bowl", "put both the alphabet soup and", "open_the top\ndrawer"]
    tokens = encoder.tokenize(prefixes, states)
    out = reference({"observation.state": torch.as_tensor(np.stack(states)), "task": prefixes})
    ids, mask = out["observation.language.tokens"], out["observation.language.attention_mask"]
    for i in range(3):
        assert tokens.ids[i][tokens.mask[i]].tolist() == ids[i][mask[i]].tolist()
        a, e = tokens.spans[i]
        assert tokenizer._tok.decode(tokens.ids[i, a:e].tolist()).strip() == prefixes[i].replace("_", " ").replace(
            "\n", " ")
    mapping = json.loads((lerobot_checkpoint / "policy_preprocessor.json").read_text())
    norm = next(s for s in mapping["steps"] if s["registry_name"] == "normalizer_processor")["config"]["norm_map"]
    stats_file = next(lerobot_checkpoint.glob("policy_preprocessor_step_*_normalizer_processor.safetensors"))
    from safetensors.numpy import load_file

    stats = load_file(str(stats_file))
    if norm["STATE"] == "MEAN_STD":
        expected = (states[0] - stats["observation.state.mean"]) / (stats["observation.state.std"] + 1e-8)
    else:
        lo, hi = stats["observation.state.q01"], stats["observation.state.q99"]
        expected = 2 * (states[0] - lo) / (hi - lo + 1e-8) - 1
    bins = np.digitize(expected, bins=np.linspace(-1, 1, 257)[:-1]) - 1
    assert f"State: {' '.join(map(str, bins))};" in tokenizer._tok.decode(tokens.ids[0].tolist())


def test_auto_refuses_to_guess_for_a_lerobot_checkpoint_without_its_preprocessor(lerobot_checkpoint, tmp_path):
    copied = tmp_path / "copied"
    shutil.copytree(lerobot_checkpoint, copied)
    (copied / "policy_preprocessor.json").unlink()
    with pytest.raises(ConfigError, match=r"copied: has LeRobot's policy_postprocessor.json but no "
                                          r"policy_preprocessor.json, which its prompt is built with"):
        detect_prompt_format(copied)
    renamed = tmp_path / "renamed"
    shutil.copytree(lerobot_checkpoint, renamed)
    saved = json.loads((renamed / "policy_preprocessor.json").read_text())
    for step in saved["steps"]:
        if step.get("registry_name") == "pi05_prepare_state_tokenizer_processor_step":
            step["registry_name"] = "my_pi05_prompt_step"
    (renamed / "policy_preprocessor.json").write_text(json.dumps(saved))
    with pytest.raises(ConfigError, match=r"a LeRobot preprocessor without pi05's state-prompt step .* steps: .*"
                                          r"my_pi05_prompt_step.*force --prompt-format"):
        detect_prompt_format(renamed)


def test_openpi_state_prompt_is_openpis_discrete_state_prompt(backbone_dir, tmp_path):
    """openpi's pi05 default (discrete_state_input=True), chosen where the conversion's config says so: the state
    quantile-normalised with the checkpoint's norm_stats.json (openpi's Normalize: (x - q01) / (q99 - q01 + 1e-6)
    * 2 - 1), then the text of openpi's PaligemmaTokenizer.tokenize(prompt, state), as LeRobot's port of it
    (Pi05PrepareStateTokenizerProcessorStep) writes it; the instruction's tokens found at their place."""
    from lerobot.lerobot_types import TransitionKey
    from lerobot.policies.pi05.processor_pi05 import Pi05PrepareStateTokenizerProcessorStep

    from premover_data.backbones.actions import read_norm_stats
    from premover_data.backbones.checkpoint import find_norm_stats
    from premover_data.backbones.prompts import OpenpiStatePrompts

    checkpoint = tmp_path / "openpi_state"
    shutil.copytree(backbone_dir, checkpoint)
    (checkpoint / "openpi_config.json").write_text(json.dumps({"action_horizon": 10, "discrete_state_input": True}))
    assert detect_prompt_format(checkpoint) == PromptFormat.openpi_state
    stats = read_norm_stats(find_norm_stats(checkpoint))["state"]
    rng = np.random.default_rng(3)
    states = [stats["mean"] + rng.normal(0, 1, 8).astype(np.float32) * stats["std"] for _ in range(3)]
    prefixes = ["a", "pick up the black bowl", "open_the top\ndrawer"]
    ours = OpenpiStatePrompts(checkpoint)(prefixes, states)
    normalised = np.stack([(s - stats["q01"]) / (stats["q99"] - stats["q01"] + 1e-6) * 2.0 - 1.0 for s in states])
    transition = {TransitionKey.OBSERVATION: {"observation.state": torch.as_tensor(normalised)},
                  TransitionKey.COMPLEMENTARY_DATA: {"task": prefixes}}
    theirs = Pi05PrepareStateTokenizerProcessorStep()(transition)[TransitionKey.COMPLEMENTARY_DATA]["task"]
    assert [text for text, _ in ours] == theirs and {start for _, start in ours} == {len("Task: ")}
    tokenizer = SplintrGemma()
    encoder = Pi05Prefix(load_policy(checkpoint), tokenizer, layer=12, prompts=OpenpiStatePrompts(checkpoint))
    tokens = encoder.tokenize(prefixes, states)
    for i, prefix in enumerate(prefixes):
        a, e = tokens.spans[i]
        assert tokenizer._tok.decode(tokens.ids[i, a:e].tolist()).strip() == prefix.replace("_", " ").replace("\n", " ")
    assert tokens.spans[0][1] - tokens.spans[0][0] == 1  # "a": its own token, not the "a" inside "Task: "
    (checkpoint / "openpi_config.json").write_text(json.dumps({"discrete_state_input": False}))
    assert detect_prompt_format(checkpoint) == PromptFormat.openpi


def test_the_replan_interval_is_the_checkpoints_own(lerobot_checkpoint, backbone_dir, tmp_path):
    from premover_data.backbones.actions import replan_interval

    assert replan_interval(backbone_dir, "openpi") == (5, [])
    config = json.loads((lerobot_checkpoint / "config.json").read_text())
    assert replan_interval(lerobot_checkpoint, "lerobot") == (config["n_action_steps"], [])
    converted = tmp_path / "converted"
    shutil.copytree(backbone_dir, converted)
    (converted / "openpi_config.json").write_text(json.dumps({"action_horizon": 10}))
    with pytest.raises(ConfigError, match=r"chunk_size 50 disagrees with the action_horizon 10 openpi trained it "
                                          r"with \(openpi_config.json\): set chunk_size to 10, or pass "
                                          r"--chunk-mismatch"):
        replan_interval(converted, "openpi")
    steps, warned = replan_interval(converted, "openpi", allow_mismatch=True)
    assert steps == 5 and len(warned) == 1
    assert warned[0].startswith("warning: ") and "chunk_size 50 disagrees with the action_horizon 10" in warned[0]


@pytest.mark.parametrize("checkpoint", ["../../data/checkpoints/pi05_libero", "tests/no_such_checkpoint", "ckpt"])
def test_a_checkpoint_path_that_does_not_exist_is_one_line_without_a_hub_request(checkpoint, monkeypatch):
    """What is plainly a path (dots, or a first folder that exists here, or no <org>/<name> shape) is never sent
    to the hub: both possibilities are named at once."""
    import huggingface_hub

    from premover_data.backbones.checkpoint import weights_file

    def no_hub(*_args, **_kwargs):
        raise AssertionError("a hub request for a local path")

    monkeypatch.setattr(huggingface_hub, "hf_hub_download", no_hub)
    for probe in (weights_file, detect_prompt_format):
        with pytest.raises(ConfigError, match=rf"^{checkpoint}: no such checkpoint directory, and not a hub id "
                                              rf"\(<org>/<name>\): put the checkpoint there, or name it by its hub "
                                              rf"id$"):
            probe(checkpoint)


def test_a_hub_id_the_hub_cannot_serve_is_one_line_after_one_connection_attempt(monkeypatch, tmp_path):
    """A hub id not in the hub cache while the hub is unreachable (HF_HUB_OFFLINE here, as on a machine without
    network) is refused at once, not after the hub client's retries."""
    import time

    from premover_data.backbones import hub

    monkeypatch.setenv("HF_HUB_CACHE", str(tmp_path))
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    hub.hub_reachable.cache_clear()
    started = time.perf_counter()
    with pytest.raises(ConfigError, match=r"^premover-test/no-such-pi05: no such checkpoint directory, and as a hub "
                                          r"id not in the hub cache while the hub cannot be reached \(offline\?\): "
                                          r"download it once, or give its local directory$"):
        hub.checkpoint_file("premover-test/no-such-pi05", "config.json")
    assert time.perf_counter() - started < 5
    hub.hub_reachable.cache_clear()
