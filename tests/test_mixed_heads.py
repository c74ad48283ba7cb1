"""Recipe v2's heads (heads/mixed.py, arXiv 2605.12160 Sections 3.1-3.2 and A.1-A.3): the layer mix, the readiness
MLP's start, the three losses against direct computations, the batches the cache's reader makes from the regions,
training on a v2 cache, the checkpoint's round trip, and evaluate's Figure 5 against a recomputation."""

import json
import math

import numpy as np
import pytest
import torch

from premover_data.errors import ArtifactError
from premover_data.heads.mixed import MixedHeads, MixedHeadsConfig, clipped_ready_fraction, contrastive_loss
from premover_data.heads.model import HeadsConfig, PremoverHeads, focus_loss, parameter_count


def test_the_heads_have_the_papers_sizes_and_start_at_a_uniform_mix_and_a_half_readiness():
    """At d = 2048 and 18 layers: the two projection heads of v1 (2.36 M), the readiness MLP on the 4096-d pooled
    features (hidden 256), 18 mix logits and tau. The zero-initialised last layer gives r = 0.5 for any input; tau
    starts at 0.1; the mix is uniform."""
    heads = MixedHeads(MixedHeadsConfig(width=2048, depth=18, layers=tuple(range(18))))
    projections = 2 * (2048 * 512 + 512 + 512 * 256 + 256)
    assert parameter_count(heads) == projections + (4096 * 256 + 256) + (256 + 1) + 18 + 1
    small = MixedHeads(MixedHeadsConfig(width=8, depth=4, layers=(1, 3)))
    torch.manual_seed(0)
    r = small.readiness(torch.randn(5, 4, 8), torch.randn(5, 4, 8))
    assert torch.equal(r, torch.full((5,), 0.5)) and small.tau.item() == pytest.approx(0.1)
    assert torch.allclose(small.mix(), torch.full((4,), 0.25))
    assert torch.allclose(small.stored_mix(), torch.full((2,), 0.5))


def test_the_focus_map_mixes_the_stored_layers_by_the_renormalised_softmax():
    """With logits gamma the focus map is v1's map (the same projection weights) of sum_s w_s h_s, w the softmax of
    the stored layers' logits; identical layers give v1's map of that layer."""
    torch.manual_seed(1)
    mixed = MixedHeads(MixedHeadsConfig(width=8, depth=5, layers=(0, 2, 4), hidden=16, embedding=4))
    with torch.no_grad():
        mixed.gamma.copy_(torch.tensor([0.3, -1.0, 1.2, 5.0, -0.4]))
    single = PremoverHeads(HeadsConfig(width=8, hidden=16, embedding=4))
    single.f_img.load_state_dict(mixed.f_img.state_dict())
    single.f_lang.load_state_dict(mixed.f_lang.state_dict())
    h_img, h_lang = torch.randn(2, 3, 6, 8), torch.randn(2, 3, 4, 8)
    lang_mask = torch.tensor([[True, True, True, False], [True, True, True, True]])
    w = torch.exp(torch.tensor([0.3, 1.2, -0.4]))
    w = w / w.sum()
    expected = single.focus((w[None, :, None, None] * h_img).sum(1), (w[None, :, None, None] * h_lang).sum(1),
                            lang_mask)
    assert torch.allclose(mixed.focus(h_img, h_lang, lang_mask), expected, atol=1e-6)
    same = h_img[:, :1].expand(-1, 3, -1, -1)
    assert torch.allclose(mixed.focus(same, h_lang[:, :1].expand(-1, 3, -1, -1), lang_mask),
                          single.focus(h_img[:, 0], h_lang[:, 0], lang_mask), atol=1e-6)


def test_the_readiness_input_is_the_omega_mixed_pooled_features_normalised_and_concatenated():
    torch.manual_seed(2)
    heads = MixedHeads(MixedHeadsConfig(width=6, depth=3, layers=(0, 1, 2), ready_hidden=5))
    with torch.no_grad():
        heads.gamma.copy_(torch.tensor([1.0, 0.0, -2.0]))
        heads.ready_mlp[-1].weight.normal_()
    img, lang = torch.randn(4, 3, 6), torch.randn(4, 3, 6)
    omega = torch.softmax(torch.tensor([1.0, 0.0, -2.0]), 0)

    def unit(x):
        return x / x.norm(dim=-1, keepdim=True)

    features = torch.cat([unit((omega[None, :, None] * img).sum(1)), unit((omega[None, :, None] * lang).sum(1))], -1)
    assert torch.allclose(heads.readiness(img, lang), torch.sigmoid(heads.ready_mlp(features).squeeze(-1)), atol=1e-6)


def test_the_contrastive_loss_against_a_direct_computation():
    """Pair 0: a positive region and two negatives (weights 4 and 1) -> the weighted mean of softplus(6 (mean_n -
    mean_+)); pair 1: no positive region -> 0; pair 2: no negative left (weights 0: padding) -> 0; the batch mean."""
    p = torch.tensor([[0.9, 0.8, 0.1, 0.4, 0.2, 0.7], [0.5] * 6, [0.3] * 6])
    positive = torch.tensor([[1, 1, 0, 0, 0, 0], [0] * 6, [1, 0, 0, 0, 0, 0]], dtype=torch.bool)
    negatives = torch.zeros((3, 2, 6), dtype=torch.bool)
    negatives[0, 0, [2, 3]] = True
    negatives[0, 1, [4, 5]] = True
    negatives[1, 0, [0]] = True
    weights = torch.tensor([[4.0, 1.0], [2.0, 0.0], [0.0, 0.0]])

    def softplus(x):
        return math.log1p(math.exp(x))

    pair0 = (4 * softplus(6 * (0.25 - 0.85)) + 1 * softplus(6 * (0.45 - 0.85))) / 5
    assert float(contrastive_loss(p, positive, negatives, weights, 6.0)) == pytest.approx(pair0 / 3, rel=1e-5)
    assert float(contrastive_loss(p[1:], positive[1:], negatives[1:], weights[1:], 6.0)) == 0.0


def test_the_readiness_loss_is_class_weighted_by_the_clipped_ready_fraction():
    assert clipped_ready_fraction([1, 1, 1, 1]) == 0.95 and clipped_ready_fraction([0, 0]) == 0.05
    assert clipped_ready_fraction([1, 0, 0, 0]) == 0.25
    heads = MixedHeads(MixedHeadsConfig(width=4, depth=2, layers=(0, 1), ready_fraction=0.25))
    r, y = torch.tensor([0.5, 0.05, 0.3]), torch.tensor([True, False, False])
    batch = {"labels": y, "masks": torch.zeros((3, 4), dtype=torch.bool), "positive": torch.zeros((3, 4), dtype=bool),
             "negatives": torch.zeros((3, 1, 4), dtype=bool), "negative_weights": torch.zeros((3, 1))}
    p = torch.full((3, 4), 0.2)
    terms = heads.objective(batch, p, r)

    def bce(z, label):
        return math.log1p(math.exp(-z)) if label else math.log1p(math.exp(z))

    expected = (2.0 * bce(4.0, True) + (2 / 3) * bce(-0.5, False) + (2 / 3) * bce(2.0, False)) / 3
    assert float(terms["ready"]) == pytest.approx(expected, rel=1e-5)
    assert float(terms["focus"]) == pytest.approx(float(focus_loss(p, batch["masks"])))  # all-zero masks count
    assert float(terms["contrast"]) == 0.0
    assert float(terms["loss"]) == pytest.approx(float(terms["ready"] + terms["focus"]), rel=1e-6)


def test_a_region_batch_carries_every_stored_layer_and_the_regions_of_each_pair(v2_replayed, v2_cached):
    """RegionSamples: h_img[:, s] is the cache's pair of stored layer s, pooled inputs are the cache's, masks are
    regions.supervision_mask and the negatives with their weights regions.contrastive_regions' (zero-padded)."""
    pytest.importorskip("lerobot")
    from premover_data.artifacts.frames import Frames
    from premover_data.artifacts.hidden import HiddenCache, RegionSamples
    from premover_data.artifacts.prefixes import Prefixes
    from premover_data.artifacts.regions import contrastive_regions, supervision_mask

    prefixes_dir, hidden_dir = v2_cached
    cache, frames, prefixes = HiddenCache(hidden_dir), Frames(v2_replayed[0]), Prefixes(prefixes_dir)
    samples = cache.samples("train", frames, prefixes)
    assert isinstance(samples, RegionSamples) and len(samples) == len(cache.rows("train")) > 0
    full = {(r["frame_key"], r["prefix_id"]): r for r in prefixes.table().to_pylist()}
    frame_rows = {r["frame_key"]: r for r in frames.table().to_pylist()}
    picks = list(range(0, len(samples), max(1, len(samples) // 6)))
    batch = samples.batch(picks)
    assert batch["h_img"].shape[:2] == (len(picks), 2) and batch["pooled_img"].shape == (len(picks), 18, cache.width)
    supervised = contrasted = 0
    for b, i in enumerate(picks):
        row = samples.rows[i]
        for s, layer in enumerate((3, 12)):
            image, lang = cache.pair(row, layer)
            assert torch.equal(batch["h_img"][b, s], image)
            assert torch.equal(batch["h_lang"][b, s, :len(lang)], lang)
            assert int(batch["lang_mask"][b].sum()) == len(lang)
        assert torch.equal(batch["pooled_lang"][b], cache.pooled(row)[1])
        frame, prefix = frame_rows[row["frame_key"]], full[(row["frame_key"], row["prefix_id"])]
        mask = supervision_mask(frame, prefix, cache.views)
        assert np.array_equal(batch["masks"][b].numpy(), mask)
        regions = contrastive_regions(frame, prefix, cache.views)
        n = len(regions.negatives)
        assert np.array_equal(batch["positive"][b].numpy(), regions.positive)
        assert batch["negative_weights"][b, :n].tolist() == regions.weights
        assert not batch["negative_weights"][b, n:].any()
        assert all(np.array_equal(batch["negatives"][b, j].numpy(), regions.negatives[j]) for j in range(n))
        supervised, contrasted = supervised + mask.any(), contrasted + (not regions.empty)
    assert supervised and contrasted  # the picks exercised both
    with pytest.raises(ArtifactError, match="a recipe v2 cache's heads learn the regions each prefix identifies"):
        cache.samples("train", frames)


def test_v2_heads_train_on_a_v2_cache_round_trip_and_evaluate_draws_figure_5(v2_replayed, v2_cached, tmp_path):
    """One pass on the v2 cache: the loss falls from the untrained heads', the checkpoint loads back as MixedHeads
    giving the same scores, config.json names the stored layers; evaluate's cutoff.json holds, per word position
    relative to the cutoff, the mean readiness, ready fraction and focus gap (top 16 patches against the rest)
    recomputed here from the heads."""
    pytest.importorskip("lerobot")
    from PIL import Image

    from premover_data import api
    from premover_data.artifacts.frames import Frames
    from premover_data.artifacts.heads import load_heads
    from premover_data.artifacts.hidden import HiddenCache
    from premover_data.artifacts.prefixes import Prefixes
    from premover_data.stages.evaluate import EvaluateConfig
    from premover_data.stages.train_heads import TrainConfig

    prefixes_dir, hidden_dir = v2_cached
    config = TrainConfig(epochs=1, lr=1e-3, batch_size=8, eval_split="train", device="cpu")
    with pytest.raises(ArtifactError, match="give the v2 prefixes folder it was built from"):
        api.train_heads(hidden_dir, v2_replayed[0], tmp_path / "nope", config)
    result = api.train_heads(hidden_dir, v2_replayed[0], tmp_path / "heads", config, prefixes_dir)
    curves = result.curves
    assert curves[1]["eval_loss"] < curves[0]["eval_loss"]
    heads = load_heads(tmp_path / "heads")
    assert isinstance(heads, MixedHeads) and heads.config.layers == (3, 12) and heads.config.depth == 18
    recorded = json.loads((tmp_path / "heads" / "config.json").read_text())
    assert recorded["cache"]["layers"] == [3, 12] and recorded["heads"]["ready_fraction"] == heads.config.ready_fraction
    samples = HiddenCache(hidden_dir).samples("train", Frames(v2_replayed[0]), Prefixes(prefixes_dir))
    labels = [r["label"] for r in samples.rows]
    assert heads.config.ready_fraction == pytest.approx(min(max(np.mean(labels), 0.05), 0.95))

    api.evaluate(tmp_path / "heads" / "heads.safetensors", hidden_dir, v2_replayed[0], prefixes_dir, tmp_path / "eval",
                 EvaluateConfig(split="train", device="cpu"))
    curve = json.loads((tmp_path / "eval" / "cutoff.json").read_text())
    words = {(p["frame_key"], p["prefix_id"]): p for p in Prefixes(prefixes_dir).table().to_pylist()}
    expected: dict[int, list] = {}
    with torch.no_grad():
        batch = samples.batch(range(len(samples)))
        p, r = heads.score(batch)
    for i, row in enumerate(samples.rows):
        prefix = words[(row["frame_key"], row["prefix_id"])]
        view_mean = p[i].reshape(2, -1).mean(0).numpy().astype(np.float64)
        top = np.argsort(-view_mean, kind="stable")[:16]
        gap = view_mean[top].mean() - np.delete(view_mean, top).mean()
        expected.setdefault(prefix["prefix_words"] - prefix["identified"], []).append(
            (float(r[i]), float(r[i] >= heads.tau), gap))
    assert [c["position"] for c in curve] == sorted(expected) and min(expected) < 0 <= max(expected)
    for c in curve:
        rows = expected[c["position"]]
        assert c["pairs"] == len(rows)
        assert c["readiness"] == pytest.approx(np.mean([x[0] for x in rows]), abs=1e-6)
        assert c["ready_fraction"] == pytest.approx(np.mean([x[1] for x in rows]))
        assert c["focus_gap"] == pytest.approx(np.mean([x[2] for x in rows]), abs=1e-6)
    assert Image.open(tmp_path / "eval" / "plots" / "cutoff.png").size[0] > 500
