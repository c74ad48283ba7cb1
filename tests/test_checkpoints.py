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
from premover_data.backbones.pi05 import Pi05Prefix, backbone_identity, load_policy  # noqa: E402
from premover_data.backbones.prompts import LeRobotPrompts, detect_prompt_format, resolve_prompt_format  # noqa: E402
from premover_data.backbones.tiny import make_tiny_checkpoint, shrunk, TinySizes  # noqa: E402
from premover_data.backbones.tokenizer import PipelineTokenizer, SplintrGemma  # noqa: E402
from premover_data.errors import ConfigError  # noqa: E402
from premover_data.io import sha256_file  # noqa: E402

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
    assert backbone_identity(backbone_dir) == sha256_file(backbone_dir / "model.safetensors")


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
