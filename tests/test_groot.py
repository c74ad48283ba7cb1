"""GR00T-N1.7 as LeRobot builds and runs it, on the tiny random-init checkpoint of its exact design
(backbones/groot.py): the offline Qwen3 tokenizer against splintr's, LeRobot's own policy and processors acting
from the checkpoint, the hooked layers against transformers' recorded hidden states, the facts, the refusals."""

import json
import shutil

import numpy as np
import pytest
import torch

pytest.importorskip("diffusers")

from premover_data.backbones import groot  # noqa: E402
from premover_data.backbones.qwen_assets import IM_END_ID, IMAGE_TOKEN_ID, splintr_qwen3  # noqa: E402
from premover_data.errors import ConfigError  # noqa: E402

TASKS = ["Put the black bowl on the plate.", "pick up the alphabet soup and place it in the basket"]


def observation(seed: int, tasks: list[str]) -> dict:
    """A LIBERO observation as LeRobot's environment gives it: two 256 px cameras in [0, 1], the 8-d state."""
    gen = torch.Generator().manual_seed(seed)
    n = len(tasks)
    return {"observation.images.image": torch.rand(n, 3, 256, 256, generator=gen),
            "observation.images.wrist_image": torch.rand(n, 3, 256, 256, generator=gen),
            "observation.state": torch.randn(n, 8, generator=gen), "task": list(tasks)}


@pytest.fixture(scope="module")
def pipeline(groot_dir):
    pre, post = groot.processors(groot_dir)
    return pre, post


@pytest.fixture(scope="module")
def lerobot_policy(groot_dir):
    """LeRobot's GrootPolicy on the checkpoint, as lerobot-eval's --policy.base_model_path loads it. The tiny
    config names its backbone folder relative to the checkpoint, so LeRobot (which takes `model_name` as given)
    is run from inside it."""
    import os

    from lerobot.policies.groot.modeling_groot import GrootPolicy

    here = os.getcwd()
    os.chdir(groot_dir)
    try:
        with groot.own_backbone_folder():
            return GrootPolicy.from_pretrained(str(groot_dir), config=groot.policy_config(groot_dir)).eval()
    finally:
        os.chdir(here)


def test_the_offline_tokenizer_gives_qwen3s_ids_for_every_instruction(groot_dir):
    from transformers import AutoTokenizer

    from premover_data.rollout.tasks import suite_tasks
    from premover_data.speech.language_model import benchmark_instructions

    ours, reference = AutoTokenizer.from_pretrained(str(groot_dir / "backbone")), splintr_qwen3()
    raw = [t.instruction for s in ("libero_spatial", "libero_10", "libero_goal") for t in suite_tasks(s)]
    texts = [*benchmark_instructions(), *raw, "It's 12,345 items: café naïve, “quoted”\n\tend"]
    assert len(texts) > 150
    for text in texts:
        assert ours(text, add_special_tokens=False)["input_ids"] == reference.encode(text), text
    assert ours.convert_tokens_to_ids(["<|image_pad|>", "<|im_end|>", "<|endoftext|>"]) == [151655, 151645, 151643]


def test_lerobots_own_policy_and_processors_act_from_the_tiny_checkpoint(groot_dir, pipeline, lerobot_policy):
    pre, post = pipeline
    batch = pre(observation(0, TASKS[:1]))
    ids = batch["input_ids"][0].tolist()
    assert batch["language"] == ["put the black bowl on the plate"]  # GR00T lower-cases and strips punctuation
    assert ids.count(IMAGE_TOKEN_ID) == 2 * 8 * 8  # two 256 px cameras, 16 px patches, 2x2 merge
    words = splintr_qwen3().encode("put the black bowl on the plate")
    assert ids[-len(words) - 2:] == [*words, IM_END_ID, 198]  # ...instruction<|im_end|>\n
    facts = groot.facts(groot_dir)
    assert lerobot_policy._action_queue_steps == facts.replan_interval == 8
    torch.manual_seed(0)
    action = post(lerobot_policy.select_action(batch))
    assert action.shape == (1, 7)
    assert action[0, -1].abs().item() == 1.0  # LIBERO's gripper decode: -1 or +1
    assert len(lerobot_policy._action_queue) == facts.replan_interval - 1


def test_the_hooked_layers_are_transformers_hidden_states_and_the_last_lerobots_features(groot_dir, pipeline,
                                                                                          lerobot_policy):
    pre, _ = pipeline
    batch = pre(observation(1, TASKS))
    assert (batch["attention_mask"][0] == 0).any()  # left-padded: the shorter prompt
    model = lerobot_policy._groot_model
    recorded = {}
    hook = model.backbone.model.register_forward_hook(lambda _m, _i, out: recorded.setdefault("out", out))
    try:
        states, output = groot.layer_states(model, batch, range(4))
    finally:
        hook.remove()
    hidden = recorded["out"].hidden_states
    assert len(hidden) == 5  # the embeddings and select_layer 4's kept layers
    for k in range(3):
        torch.testing.assert_close(states[k], hidden[k + 1], rtol=0, atol=0)
    torch.testing.assert_close(states[3], output["backbone_features"], rtol=0, atol=0)  # the action head's input
    assert not torch.equal(states[3], hidden[4])  # transformers records the last one after the final norm
    ours, _ = groot.layer_states(groot.load_model(groot_dir), batch, [3])
    torch.testing.assert_close(ours[3], states[3], rtol=0, atol=0)
    with pytest.raises(ConfigError, match=r"^layer 4: GR00T's backbone keeps language layers 0\.\.3"):
        groot.layer_states(model, batch, [4])


def test_the_last_visible_language_token_is_the_instructions_last(pipeline):
    pre, _ = pipeline
    batch = pre(observation(2, TASKS))
    last = groot.last_language_token(batch["input_ids"])
    ends = [splintr_qwen3().encode(t)[-1] for t in ("put the black bowl on the plate", "in the basket")]
    assert batch["input_ids"][torch.arange(2), last].tolist() == ends
    assert last.tolist() == [batch["input_ids"].shape[1] - 3] * 2  # both rows end ...<|im_end|>\n
    with pytest.raises(ValueError, match="without <|im_end|>"):
        groot.last_language_token(torch.zeros(1, 4, dtype=torch.long))


def test_facts_and_identity(groot_dir, tmp_path):
    facts = groot.facts(groot_dir)
    assert facts == groot.GrootFacts(depth=4, width=64, action_horizon=16, replan_interval=8,
                                     cameras=("image", "wrist_image"), image_size=256, token_grid=8)
    copy = shutil.copytree(groot_dir, tmp_path / "elsewhere")
    assert groot.identity(copy, "float32") == groot.identity(groot_dir, "float32")
    assert groot.identity(copy, "bfloat16") != groot.identity(copy, "float32")
    stats = json.loads((copy / "statistics.json").read_text())
    stats["libero_sim"]["action"]["x"]["q99"] = [9.0]
    (copy / "statistics.json").write_text(json.dumps(stats))
    assert groot.identity(copy, "float32") != groot.identity(groot_dir, "float32")


def test_the_statistics_are_the_demos(groot_dir, demo_file):
    from premover_data.sources.libero import proprio_and_actions

    state, actions = proprio_and_actions(demo_file)
    stats = json.loads((groot_dir / "statistics.json").read_text())["libero_sim"]
    assert stats["state"]["gripper"]["max"] == pytest.approx(state[:, 6:8].max(0).tolist())
    assert stats["action"]["yaw"]["q01"] == pytest.approx([float(np.quantile(actions[:, 5], 0.01))])


def sidecars_only(groot_dir, out):
    """The checkpoint's small files (what the refusals read), not its weights."""
    out.mkdir()
    for name in ("config.json", "processor_config.json", "statistics.json", "embodiment_id.json"):
        shutil.copy(groot_dir / name, out / name)
    shutil.copytree(groot_dir / "backbone", out / "backbone")
    return out


def test_what_lerobots_groot_cannot_use_is_one_line_each(groot_dir, backbone_dir, tmp_path, monkeypatch):
    def refused(path, pattern):
        with pytest.raises(ConfigError, match=pattern) as info:
            groot.check_checkpoint(path)
        assert "\n" not in str(info.value)

    refused(backbone_dir, r"not a GR00T-N1\.7 checkpoint \(no config\.json of model_type Gr00tN1d7\)")
    from premover_data.backbones.checkpoint import resolve

    with pytest.raises(ConfigError, match=r"a GR00T-N1\.7 checkpoint; this command runs pi05 only so far"):
        resolve(groot_dir)  # what cache-hidden and the rollout resolve their --checkpoint with
    bare = sidecars_only(groot_dir, tmp_path / "bare")
    groot.check_checkpoint(bare)
    (bare / "statistics.json").write_text(json.dumps({"gr1": {"action": {"x": {}}}}))
    refused(bare, r"statistics\.json: no action statistics for libero_sim, LIBERO's embodiment \(it has: gr1\)")
    (bare / "statistics.json").unlink()
    refused(bare, r"no statistics\.json: LeRobot's GR00T processors read")
    other = sidecars_only(groot_dir, tmp_path / "other")
    (other / "backbone" / "tokenizer.json").unlink()
    refused(other, r"backbone: no tokenizer\.json")
    monkeypatch.setitem(__import__("sys").modules, "diffusers", None)
    refused(groot_dir, r"GR00T needs the groot extra \(diffusers is missing\): pip install")


@pytest.mark.slow(seconds=30)
def test_the_backbone_command_writes_the_same_bytes_in_another_folder(groot_dir, demo_file, tmp_path):
    from premover_data import api

    again = api.make_backbone(tmp_path / "groot", demos=demo_file.parent, backbone="groot")
    files = sorted(p.relative_to(groot_dir) for p in groot_dir.rglob("*") if p.is_file())
    assert sorted(p.relative_to(again) for p in again.rglob("*") if p.is_file()) == files
    assert [p for p in files if (groot_dir / p).read_bytes() != (again / p).read_bytes()] == []


def test_a_hub_checkpoint_in_a_subfolder_resolves_from_the_hub_cache(groot_dir, tmp_path, monkeypatch):
    """NVIDIA's LIBERO checkpoints are subfolders of one hub repository (nvidia/GR00T-N1.7-LIBERO/<suite>): found
    in huggingface_hub's own cache layout (refs/main -> snapshots/<commit>/<suite>), offline."""
    import huggingface_hub.constants

    from premover_data.backbones.hub import hub_reachable

    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_CACHE", str(tmp_path))
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    hub_reachable.cache_clear()
    repo = tmp_path / "models--nvidia--GR00T-N1.7-LIBERO"
    (repo / "refs").mkdir(parents=True)
    (repo / "refs" / "main").write_text("a" * 40)
    (repo / "snapshots" / ("a" * 40)).mkdir(parents=True)
    suite = sidecars_only(groot_dir, repo / "snapshots" / ("a" * 40) / "libero_spatial")
    try:
        assert groot.check_checkpoint("nvidia/GR00T-N1.7-LIBERO/libero_spatial") == suite
        assert groot.facts("nvidia/GR00T-N1.7-LIBERO/libero_spatial") == groot.facts(groot_dir)
        with pytest.raises(ConfigError, match=r"^nvidia/GR00T-N1\.7-LIBERO/libero_goal: the hub repository "
                                              r"nvidia/GR00T-N1\.7-LIBERO has no folder libero_goal$"):
            groot.check_checkpoint("nvidia/GR00T-N1.7-LIBERO/libero_goal")
        with pytest.raises(ConfigError, match=r"^nvidia/other: not in the hub cache, and the hub cannot be reached"):
            groot.check_checkpoint("nvidia/other")
    finally:
        hub_reachable.cache_clear()
