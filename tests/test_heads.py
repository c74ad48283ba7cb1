import json
import shutil

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import torch

from premover_data.heads.model import HeadsConfig, PremoverHeads, focus_loss, parameter_count, readiness_score


def test_paper_parameter_count():
    assert parameter_count(PremoverHeads(HeadsConfig(width=2048))) == 2 * (2048 * 512 + 512 + 512 * 256 + 256) + 1


def test_beta_weighting_against_hand_computation():
    p = torch.tensor([[0.9, 0.2, 0.4, 0.1]])
    m = torch.tensor([[1, 0, 0, 0]])
    # N+ = 1, N- = 3: beta = 3 on the positive, 1 on each negative
    terms = [-3 * np.log(0.9), -np.log(0.8), -np.log(0.6), -np.log(0.9)]
    assert focus_loss(p, m).item() == pytest.approx(sum(terms) / (3 + 1 + 1 + 1), rel=1e-6)
    # no positive: beta = 1 everywhere, the plain mean BCE
    assert focus_loss(p, torch.zeros_like(m)).item() == pytest.approx(
        -np.mean(np.log([0.1, 0.8, 0.6, 0.9])), rel=1e-6)


def test_top_k_readiness_against_hand_computation():
    p = torch.tensor([[0.9, 0.8, 0.1, 0.1, 0.1]])
    assert readiness_score(p, 2).item() == pytest.approx((0.9 + 0.8) / 2 - 0.4, rel=1e-6)
    assert readiness_score(p, 10).item() == pytest.approx(0.0, abs=1e-7)  # K >= N: top-K mean is the mean
    heads = PremoverHeads(HeadsConfig(width=4, top_k=2))
    two_views = torch.tensor([[0.9, 0.1, 0.1, 0.7, 0.3, 0.1]])  # views averaged: [0.8, 0.2, 0.1]
    assert heads.readiness(two_views).item() == pytest.approx(0.5 - (1.1 / 3), rel=1e-5)


def test_injection_and_decision():
    heads = PremoverHeads(HeadsConfig(width=4, alpha=0.2, tau_init=0.3))
    w = heads.injection_weights(torch.tensor([0.0, 0.5, 1.0]))
    assert torch.allclose(w, torch.tensor([0.2, 0.6, 1.0]))
    assert heads.ready(torch.tensor([0.29, 0.3, 0.5])).tolist() == [False, True, True]


def separable(n, d=16, patches=32, seed=0):
    """Patches of the target carry direction u; a ready prefix has a token along u, an early one does not."""
    g = torch.Generator().manual_seed(seed)
    u = torch.zeros(d)
    u[0] = 1.0
    h_img = torch.randn(n, patches, d, generator=g) * 0.1
    masks = torch.zeros(n, patches, dtype=torch.bool)
    for i in range(n):
        idx = torch.randperm(patches, generator=g)[:4]
        masks[i, idx] = True
        h_img[i, idx] += 3 * u
    labels = torch.arange(n) % 2 == 0
    h_lang = torch.randn(n, 3, d, generator=g) * 0.1
    h_lang[:, :, 0] = -1.0  # words that name nothing in view
    h_lang[labels, 1] += 4 * u  # the referent

    return h_img, h_lang, torch.ones(n, 3, dtype=torch.bool), masks, labels


def test_heads_solve_a_separable_problem_and_only_they_learn():
    torch.manual_seed(0)
    heads = PremoverHeads(HeadsConfig(width=16, hidden=32, embedding=16, top_k=4))
    h_img, h_lang, lang_mask, masks, labels = separable(256)
    opt = torch.optim.AdamW(heads.parameters(), lr=1e-2, weight_decay=1e-4)
    for _ in range(300):
        p, r = heads(h_img, h_lang, lang_mask, views=1)
        loss = heads.loss(p, r, masks, labels)["loss"]
        opt.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(heads.parameters(), 1.0)
        opt.step()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in heads.parameters())
    assert not h_img.requires_grad and h_img.grad is None and h_lang.grad is None
    h_img, h_lang, lang_mask, masks, labels = separable(64, seed=1)
    with torch.no_grad():
        p, r = heads(h_img, h_lang, lang_mask, views=1)
    ious = [((pi >= 0.5) & mi).sum().item() / ((pi >= 0.5) | mi).sum().item() for pi, mi, y in
            zip(p, masks, labels) if y]
    assert np.mean(ious) > 0.95
    assert (heads.ready(r) == labels).float().mean().item() == 1.0


@pytest.fixture(scope="module")
def split_cache(cached, tmp_path_factory):
    """The test cache with demo_1's pairs moved to the calibration split."""
    _, out, _ = cached
    copy = tmp_path_factory.mktemp("split") / "hidden"
    shutil.copytree(out, copy)
    for path in sorted((copy / "index").glob("*.parquet")):
        table = pq.read_table(path)
        splits = ["calibration" if "/demo_1/" in k else s for k, s in
                  zip(table["frame_key"].to_pylist(), table["split"].to_pylist())]
        table = table.set_column(table.schema.get_field_index("split"), "split", pa.array(splits))
        pq.write_table(table, path)
    return copy


def test_trained_heads_beat_untrained_on_calibration(split_cache, replayed, tmp_path):
    pytest.importorskip("lerobot")
    from premover_data.artifacts.heads import load_heads
    from premover_data.stages.train_heads import TrainConfig, train

    out = tmp_path / "heads"
    result = train(split_cache, replayed[1], out, TrainConfig(epochs=4, lr=1e-3, batch_size=16))
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["eval_loss"] < metrics["untrained"]["eval_loss"]
    assert metrics["eval_ready_accuracy"] >= metrics["untrained"]["eval_ready_accuracy"]
    config = json.loads((out / "config.json").read_text())
    assert config["heads"]["scale"] == 6.0 and config["train"]["epochs"] == 4 and config["cache"]["layer"] == 12
    assert len(json.loads((out / "plots" / "curves.json").read_text())) == 5
    assert result.eval_samples > 0 and len(result.curves) == 5
    heads = load_heads(out / "heads.safetensors")
    assert heads.config.width == 64
    again = tmp_path / "again"
    train(split_cache, replayed[1], again, TrainConfig(epochs=4, lr=1e-3, batch_size=16))
    assert (again / "heads.safetensors").read_bytes() == (out / "heads.safetensors").read_bytes()


def test_auroc_precision_and_timeline_against_hand_computation():
    from premover_data.heads.metrics import auroc, precision_at_k, seconds_for

    scores = np.array([0.9, 0.8, 0.3, 0.3, 0.1])
    truth = np.array([1, 0, 1, 0, 0])
    # positive ranks (1-based, ties averaged): 0.9 -> 5, 0.3 -> 2.5; (7.5 - 3) / (2 * 3)
    assert auroc(scores, truth) == pytest.approx(0.75)
    assert auroc(scores, np.zeros(5)) is None
    assert precision_at_k(scores, truth, 2) == 0.5
    assert seconds_for(13) == pytest.approx(12.0)  # 12 simulator steps per token at 13 Hz


def test_evaluate_trained_heads(split_cache, replayed, prefixes_dir, tmp_path):
    pytest.importorskip("lerobot")
    from premover_data.stages.evaluate import EvaluateConfig, evaluate
    from premover_data.stages.train_heads import TrainConfig, train

    train(split_cache, replayed[1], tmp_path / "heads", TrainConfig(epochs=2, lr=1e-3, batch_size=16))
    m = evaluate(tmp_path / "heads" / "heads.safetensors", split_cache, replayed[1], prefixes_dir, tmp_path / "eval",
                 EvaluateConfig(split="calibration", figures=2))
    assert m.pairs == 4 * m.frames > 0
    for key in ("focus_iou", "focus_auroc", "focus_precision_at_k", "ready_accuracy", "ready_f1"):
        assert 0.0 <= getattr(m, key) <= 1.0, key
    assert 0.0 <= m.never_committed_fraction <= 1.0 and m.seconds_saved_per_frame >= 0.0
    from premover_data.artifacts.hidden import HiddenCache

    episodes = {r["frame_key"].rsplit("/", 1)[0] for r in HiddenCache(split_cache).rows("calibration")}
    assert m.episodes == len(episodes) > 0
    assert 0.0 <= m.first_frame_never_committed_fraction <= 1.0 and m.first_frame_seconds_saved >= 0.0
    # the test task's target is named at word 5 and identified at word 11 (its scene has two black bowls)
    assert m.readiness == "identified" and 0.0 <= m.first_frame_commit_before_identified_fraction <= 1.0
    if m.commit_minus_emergence_words is not None:
        assert m.commit_minus_identified_words == pytest.approx(m.commit_minus_emergence_words - 6)
    assert json.loads((tmp_path / "eval" / "metrics.json").read_text())["pairs"] == m.pairs
    assert (tmp_path / "eval" / "focus.png").stat().st_size > 10_000


def test_train_heads_and_evaluate_follow_the_stage_protocol(split_cache, replayed, prefixes_dir, tmp_path):
    """Both record meta/info.json (stage, config, input checksums) and a completion marker; a re-run with the same
    inputs and parameters does nothing, a changed parameter runs again."""
    pytest.importorskip("lerobot")
    from premover_data import paths
    from premover_data.artifacts.base import StageInfo
    from premover_data.stages.base import run_stage
    from premover_data.stages.evaluate import EvaluateConfig, EvaluateStage
    from premover_data.stages.train_heads import TrainConfig, TrainStage

    out, config = tmp_path / "heads", TrainConfig(epochs=1, lr=1e-3, batch_size=16)
    first = run_stage(TrainStage(config, out, split_cache, replayed[1]))
    info = StageInfo.read(out)
    assert (first.shards, first.skipped, info.stage, info.config["epochs"]) == (1, 0, "train-heads", 1)
    assert sorted(info.inputs) == sorted(str(f / paths.INFO) for f in (split_cache, replayed[1]))
    assert sorted(info.shards[0].files) == ["config.json", "heads.safetensors", "metrics.json", "plots/curves.json"]
    weights = (out / "heads.safetensors").read_bytes()
    again = run_stage(TrainStage(config, out, split_cache, replayed[1]))
    assert again.skipped == 1 and again.headline == first.headline
    assert (out / "heads.safetensors").read_bytes() == weights
    changed = run_stage(TrainStage(TrainConfig(epochs=2, lr=1e-3, batch_size=16), out, split_cache, replayed[1]))
    assert changed.skipped == 0 and StageInfo.read(out).config["epochs"] == 2

    stage = EvaluateStage(EvaluateConfig(split="calibration", figures=1), tmp_path / "eval", out / "heads.safetensors",
                          split_cache, replayed[1], prefixes_dir)
    measured = run_stage(stage)
    assert StageInfo.read(tmp_path / "eval").stage == "evaluate" and measured.skipped == 0
    assert run_stage(stage).skipped == 1
    metrics = json.loads((tmp_path / "eval" / "metrics.json").read_text())
    assert measured.details["metrics"] == metrics and metrics["split"] == "calibration"
