"""The streaming clock, the gate, and the heads inside LeRobot pi05's own action forward (tiny checkpoint)."""

import numpy as np
import pytest
import torch

from premover_data.rollout.clock import Gate, Protocol, StreamingClock


def test_token_j_is_visible_from_step_12j_and_full_idles_12_steps_per_token():
    clock = StreamingClock(tokens=7)
    assert [clock.visible(12 * j) for j in range(9)] == [0, 1, 2, 3, 4, 5, 6, 7, 7]
    assert [clock.visible(12 * j - 1) for j in range(1, 8)] == [0, 1, 2, 3, 4, 5, 6]
    assert clock.complete_at == 84 and StreamingClock(3, steps_per_token=5).complete_at == 15
    full = Gate(Protocol.full, clock)
    assert [full.acts(t) for t in range(86)] == [False] * 84 + [True, True]
    assert full.committed_at == 84
    naive = Gate(Protocol.naive, clock)
    assert naive.acts(0) and naive.committed_at == 0


def test_premover_gate_holds_while_not_ready_and_commits_at_the_first_ready_step():
    gate = Gate(Protocol.premover, StreamingClock(tokens=7))
    readiness = [False, False, False, True, False, True]
    assert [gate.acts(t, ready) for t, ready in enumerate(readiness)] == [False, False, False, True, True, True]
    assert gate.committed_at == 3
    ablation = Gate(Protocol.gate, StreamingClock(tokens=7))
    assert [ablation.acts(t, ready) for t, ready in enumerate(readiness)] == [False, False, False, True, True, True]
    assert Gate(Protocol.inject, StreamingClock(tokens=7)).acts(0)
    assert [p for p in Protocol if p.injects] == [Protocol.premover, Protocol.inject]


@pytest.fixture(scope="module")
def premover(backbone_dir):
    pytest.importorskip("lerobot")
    from premover_data.backbones.pi05 import Pi05Prefix, load_policy
    from premover_data.backbones.tokenizer import SplintrGemma
    from premover_data.heads.model import HeadsConfig, PremoverHeads
    from premover_data.rollout.policy import PremoverPolicy

    policy = load_policy(backbone_dir)
    torch.manual_seed(0)
    heads = PremoverHeads(HeadsConfig(width=64, hidden=32, embedding=16)).eval()
    prefix = Pi05Prefix(policy, SplintrGemma(), layer=12)
    return PremoverPolicy(policy, heads, prefix, alpha=0.2)


def observation(seed: int):
    rng = np.random.default_rng(seed)
    images = {v: rng.integers(0, 256, (1, 224, 224, 3), dtype=np.uint8) for v in ("agentview", "eye_in_hand")}
    batch = {"observation.images.image": torch.as_tensor(images["agentview"]).permute(0, 3, 1, 2).float() / 255,
             "observation.images.wrist_image": torch.as_tensor(images["eye_in_hand"]).permute(0, 3, 1, 2).float() /
             255, "observation.state": torch.zeros((1, 8))}
    return images, batch


def noise_for(policy, seed: int):
    g = torch.Generator().manual_seed(seed)
    return torch.randn((1, policy.config.chunk_size, policy.config.max_action_dim), generator=g)


def test_without_injection_the_actions_are_lerobots_own(premover):
    premover.reset()
    _, batch = observation(0)
    tokens = premover.prefix.tokenize(["pick up the black bowl"], [None])
    noise = noise_for(premover.policy, 0)
    step = premover.step(batch, tokens, noise=noise.clone())
    with torch.inference_mode():
        reference = premover.policy.predict_action_chunk(
            {**batch, "observation.language.tokens": tokens.ids,
             "observation.language.attention_mask": tokens.mask}, noise=noise.clone())
    assert torch.equal(step.actions, reference) and step.actions.shape == (1, premover.policy.config.chunk_size, 7)
    assert step.focus.shape == (1, 512) and step.readiness.shape == (1,)


def test_the_heads_see_the_caches_features(premover):
    """The layer-k states captured inside the action forward are what cache-hidden stores for the same frame and
    prefix, so the heads act on what they were trained on."""
    premover.reset()
    images, batch = observation(1)
    tokens = premover.prefix.tokenize(["put the bowl"], [None])
    step = premover.step(batch, tokens, noise=noise_for(premover.policy, 1))
    embs, masks = premover.prefix.embed_images(images)
    cached = premover.prefix.hidden(embs, masks, tokens)
    a, e = tokens.spans[0]
    h_img, h_lang = cached[:, premover.prefix.view_tokens(256)], cached[:, 512 + a:512 + e]
    with torch.inference_mode():
        p, r = premover.heads(h_img, h_lang, torch.ones((1, e - a), dtype=torch.bool))
    torch.testing.assert_close(step.focus, p, rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(step.readiness, r, rtol=1e-5, atol=1e-5)


def test_injection_changes_only_the_image_token_embeddings_by_exactly_w(premover, monkeypatch):
    premover.reset()
    _, batch = observation(2)
    tokens = premover.prefix.tokenize(["pick up the black bowl"], [None])
    first = premover.step(batch, tokens, noise=noise_for(premover.policy, 2))
    seen = {}
    backbone = premover.policy.model.paligemma_with_expert
    original = backbone.forward

    def record(*args, inputs_embeds=None, **kwargs):
        if inputs_embeds[0] is not None:
            seen["prefix"] = inputs_embeds[0].clone()
        return original(*args, inputs_embeds=inputs_embeds, **kwargs)

    monkeypatch.setattr(backbone, "forward", record)
    second = premover.step(batch, tokens, noise=noise_for(premover.policy, 2))
    with torch.inference_mode():
        images, img_masks = premover.policy._preprocess_images(batch)
        plain, _, _ = premover.policy.model.embed_prefix(images, img_masks, tokens.ids, tokens.mask)
    w = 0.2 + 0.8 * first.focus  # VIEWS order = this checkpoint's slot order
    assert torch.equal(seen["prefix"][:, :512], plain[:, :512] * w[..., None])
    assert torch.equal(seen["prefix"][:, 512:], plain[:, 512:])
    assert not torch.equal(second.actions, first.actions)


def test_actions_are_unnormalised_by_the_checkpoints_own_postprocessor(tmp_path):
    """A LeRobot-trained checkpoint's saved postprocessor maps the policy's normalised actions back with its own
    statistics (QUANTILES: q01 + (a + 1) / 2 * (q99 - q01)); a checkpoint without one is passed through."""
    pytest.importorskip("lerobot")
    from safetensors.numpy import load_file

    from premover_data.backbones.tiny import make_tiny_checkpoint
    from premover_data.stages.rollout import postprocessor

    checkpoint = make_tiny_checkpoint(tmp_path / "q", state_normalization="QUANTILES")
    actions = torch.linspace(-1, 1, 7).repeat(1, 3, 1)
    out = postprocessor(str(checkpoint))(actions)
    stats = load_file(str(next(checkpoint.glob("policy_postprocessor_step_*unnormalizer*.safetensors"))))
    lo, hi = torch.as_tensor(stats["action.q01"]), torch.as_tensor(stats["action.q99"])
    torch.testing.assert_close(out, lo + (actions + 1) / 2 * (hi - lo), rtol=1e-5, atol=1e-5)
    plain = make_tiny_checkpoint(tmp_path / "plain")
    assert postprocessor(str(plain))(actions) is actions


def test_settings_sweep_alpha_only_where_it_injects_and_k_only_where_it_gates():
    pytest.importorskip("lerobot")
    from premover_data.stages.rollout import RolloutConfig

    config = RolloutConfig(alpha=(0.0, 0.5), top_k=(5, 10))
    assert config.settings(Protocol.naive) == config.settings(Protocol.full) == [(1.0, None)]
    assert config.settings(Protocol.inject) == [(0.0, None), (0.5, None)]
    assert config.settings(Protocol.gate) == [(1.0, 5), (1.0, 10)]
    assert config.settings(Protocol.premover) == [(0.0, 5), (0.0, 10), (0.5, 5), (0.5, 10)]


def test_calibration_picks_the_highest_success_then_the_shorter_clock():
    pytest.importorskip("lerobot")
    from premover_data.stages.rollout import calibration, chosen_rows

    def row(alpha, success, clock, protocol="premover"):
        return {"protocol": protocol, "alpha": alpha, "top_k": 10, "success": success, "wall_clock_s": clock}

    rows = [row(0.0, False, 10.0), row(0.0, True, 12.0),  # 50%
            row(0.2, True, 11.0), row(0.2, True, 13.0),  # 100%, 12 s
            row(0.4, True, 9.0), row(0.4, True, 10.0),  # 100%, 9.5 s: chosen
            row(1.0, True, 8.0), row(1.0, False, 8.0), row(1.0, False, 20.0, "full")]
    sweep = calibration(rows)
    assert list(sweep) == ["premover"]  # full ran one setting: nothing to calibrate
    assert sweep["premover"]["chosen"] == {"alpha": 0.4, "top_k": 10}
    assert [(m["alpha"], m["success"], m["wall_clock_all_s"]) for m in sweep["premover"]["settings"]] == [
        (0.0, 0.5, 11.0), (0.2, 1.0, 12.0), (0.4, 1.0, 9.5), (1.0, 0.5, 8.0)]
    assert [(r["protocol"], r["alpha"]) for r in chosen_rows(rows, sweep)] == [
        ("premover", 0.4), ("premover", 0.4), ("full", 1.0)]


def test_video_overlay_tints_exactly_the_patches_at_or_above_08():
    from premover_data.rollout.video import TINT, compose, overlay

    image = np.full((224, 224, 3), 100, dtype=np.uint8)
    focus = np.zeros(256)
    focus[0], focus[17], focus[255] = 0.8, 0.95, 0.79  # patch (0, 0), (1, 1), (15, 15)
    out = overlay(image, focus)
    tinted = np.round(100 * 0.5 + TINT * 0.5).astype(np.uint8)
    assert (out[:14, :14] == tinted).all() and (out[14:28, 14:28] == tinted).all()
    assert (out[210:, 210:] == 100).all() and (out[14:28, :14] == 100).all()
    assert ((out != 100).any(axis=-1)).sum() == 2 * 14 * 14
    frame = compose([image, image], [focus, None], 'typed: "pick up"', "premover | holding")
    assert frame.shape == (224 + 40, 448, 3)
    assert (frame[:224, 224:] == 100).all()  # the second view has no map yet


def test_a_calibration_file_sets_alpha_and_k_and_a_bad_one_is_one_line(tmp_path):
    pytest.importorskip("lerobot")
    import json

    from premover_data.errors import ConfigError
    from premover_data.stages.rollout import RolloutConfig

    good = tmp_path / "calibration.json"
    good.write_text(json.dumps({"premover": {"settings": [], "chosen": {"alpha": 0.3, "top_k": 5}}}))
    config = RolloutConfig(alpha=(0.0, 1.0), calibration=str(good))
    assert (config.alpha, config.top_k) == ((0.3,), (5,))
    bad = tmp_path / "table.md"
    bad.write_text("| Protocol |")
    with pytest.raises(ConfigError, match=r"^--calibration .*table.md: not a rollout calibration.json with a "
                                          r"chosen setting \(JSONDecodeError\)$"):
        RolloutConfig(calibration=str(bad))
