"""GR00T-N1.7 through LeRobot's own GR00T policy (`lerobot.policies.groot`): its checkpoint, a tiny random-init
one of the exact design, and its language layers' hidden states.

A GR00T-N1.7 checkpoint is NVIDIA's raw layout, as `--policy.base_model_path` takes it: `config.json` (model_type
Gr00tN1d7), the weights, and the sidecars LeRobot's processors read (`processor_config.json`: per embodiment its
cameras, state and action keys and the action horizon; `statistics.json`: the statistics that normalise the state
and un-normalise the actions; `embodiment_id.json`). Its backbone is a Qwen3-VL (Cosmos-Reason2-2B) cut after
`select_layer` language layers; the processor loads Qwen3-VL's tokenizer and image processor from `model_name`.

The tiny checkpoint (`make_tiny_groot`) is LeRobot's `GR00TN17` built from a config with small widths, the real
151,936-token vocabulary, 16 px patches and 2x2 merge (a 256 px camera is 64 image tokens, as the real one's), and
its processor files in `backbone/` (backbones/qwen_assets.py); its config names that folder relative to the
checkpoint (`model_name: "backbone"`), which `load_model` and `processors` resolve, so the folder can move.
"""

from __future__ import annotations

import contextlib
import json
from dataclasses import asdict, dataclass
from pathlib import Path

from premover_data import paths
from premover_data.errors import ConfigError

EMBODIMENT = "libero_sim"  # the released LIBERO checkpoints' (nvidia/GR00T-N1.7-LIBERO/<suite>)
MODEL_TYPE = "Gr00tN1d7"
BACKBONE_FOLDER = "backbone"  # the tiny checkpoint's Qwen3-VL config and processor files
WEIGHTS_INDEX = "model.safetensors.index.json"
SIDECARS = ("processor_config.json", "statistics.json")  # LeRobot's processors cannot run without them
STATE_KEYS = ("x", "y", "z", "roll", "pitch", "yaw", "gripper")  # LIBERO's 8-d state: the gripper is 2-d
STATE_WIDTHS = (1, 1, 1, 1, 1, 1, 2)
ACTION_KEYS = STATE_KEYS  # LIBERO's 7-d action
CAMERAS = ("image", "wrist_image")  # LeRobot's LIBERO cameras, observation.images.<name>
ACTION_HORIZON = 16  # of the 40 steps the model predicts, the ones the LIBERO checkpoints keep


@dataclass(frozen=True)
class TinyGrootSizes:
    text_width: int = 64  # Cosmos-Reason2-2B: 2048
    text_layers: int = 6  # 28, of which select_layer keeps 16
    select_layer: int = 4
    text_heads: int = 2
    head_dim: int = 16  # mrope_section below sums to head_dim / 2
    mlp_dim: int = 128
    vision_width: int = 32  # 1024
    vision_layers: int = 3  # 24; deepstack taps three of them, as the real one's [5, 11, 17]
    vision_heads: int = 2
    action_width: int = 32  # hidden_size 1024
    dit_heads: int = 2  # 32 x 48 = input_embedding_dim 1536
    dit_head_dim: int = 16
    dit_layers: int = 4  # 32


@contextlib.contextmanager
def own_backbone_folder():
    """While active, LeRobot does not warn that a local Qwen3-VL folder's name is not Cosmos-Reason2's or Qwen's:
    the tiny checkpoint's backbone is such a folder, by design."""
    import logging

    def keep(record) -> bool:
        return "Unrecognized GR00T N1.7 backbone model name" not in record.getMessage()

    log = logging.getLogger("lerobot.policies.groot.groot_n1_7")
    log.addFilter(keep)
    try:
        yield
    finally:
        log.removeFilter(keep)


def qwen3_vl_config(sizes: TinyGrootSizes | None):
    """Cosmos-Reason2-2B's Qwen3-VL config (LeRobot's hard-coded copy) with these sizes (None: its own)."""
    from lerobot.policies.groot.groot_n1_7 import _cosmos_reason2_qwen3_vl_config

    config = _cosmos_reason2_qwen3_vl_config()
    if sizes is None:
        return config
    text, vision = config.text_config, config.vision_config
    text.hidden_size, text.intermediate_size = sizes.text_width, sizes.mlp_dim
    text.num_hidden_layers, text.num_attention_heads = sizes.text_layers, sizes.text_heads
    text.num_key_value_heads = 1
    text.head_dim = sizes.head_dim
    half = sizes.head_dim // 2  # Qwen3-VL's split of the rotary frequencies over time, height and width
    section = [half - 2 * (half // 4), half // 4, half // 4]
    text.rope_parameters = {**text.rope_parameters, "mrope_section": section}
    vision.hidden_size, vision.intermediate_size = sizes.vision_width, 2 * sizes.vision_width
    vision.depth, vision.num_heads, vision.out_hidden_size = sizes.vision_layers, sizes.vision_heads, sizes.text_width
    vision.deepstack_visual_indexes = list(range(min(3, sizes.vision_layers)))
    return config


def groot_config(sizes: TinyGrootSizes | None):
    """GR00T-N1.7's config (LeRobot's defaults, the public checkpoint's) with these sizes (None: its own)."""
    from lerobot.policies.groot.groot_n1_7 import GR00T_N1_7_DEFAULTS, GR00TN17Config

    defaults = GR00T_N1_7_DEFAULTS
    if sizes is None:
        return GR00TN17Config(model_name=BACKBONE_FOLDER, architectures=[MODEL_TYPE])
    return GR00TN17Config(
        model_name=BACKBONE_FOLDER, select_layer=sizes.select_layer, backbone_embedding_dim=sizes.text_width,
        hidden_size=sizes.action_width, input_embedding_dim=sizes.dit_heads * sizes.dit_head_dim,
        diffusion_model_cfg={**defaults["diffusion_model_cfg"], "num_layers": sizes.dit_layers,
                             "num_attention_heads": sizes.dit_heads, "attention_head_dim": sizes.dit_head_dim,
                             "output_dim": sizes.action_width},
        vl_self_attention_cfg={**defaults["vl_self_attention_cfg"], "num_layers": 1,
                               "num_attention_heads": sizes.text_heads,
                               "attention_head_dim": sizes.text_width // sizes.text_heads},
        model_dtype="float32", dtype="float32", architectures=[MODEL_TYPE])


def _stats(values, spread):
    import numpy as np

    values, spread = np.asarray(values, dtype=np.float64), np.asarray(spread, dtype=np.float64)
    return {"min": (values - 3 * spread).tolist(), "max": (values + 3 * spread).tolist(), "mean": values.tolist(),
            "std": spread.tolist(), "q01": (values - 2 * spread).tolist(), "q99": (values + 2 * spread).tolist()}


def statistics(state=None, actions=None, seed: int = 0) -> dict:
    """statistics.json for LIBERO's keys: from (N, 8) states and (N, 7) actions when given, else seeded."""
    import numpy as np

    rng = np.random.default_rng(seed)
    out = {}
    for group, rows, keys, widths in (("state", state, STATE_KEYS, STATE_WIDTHS),
                                      ("action", actions, ACTION_KEYS, (1,) * len(ACTION_KEYS))):
        at = 0
        out[group] = {}
        for key, width in zip(keys, widths):
            if rows is None:
                out[group][key] = _stats(rng.normal(0, 0.3, width), rng.uniform(0.05, 0.5, width))
            else:
                part = np.asarray(rows, dtype=np.float64)[:, at:at + width]
                quantiles = np.quantile(part, [0.01, 0.99], axis=0)
                out[group][key] = {"min": part.min(0).tolist(), "max": part.max(0).tolist(),
                                   "mean": part.mean(0).tolist(), "std": part.std(0).tolist(),
                                   "q01": quantiles[0].tolist(), "q99": quantiles[1].tolist()}
            at += width
    return {EMBODIMENT: out}


def processor_config() -> dict:
    """processor_config.json for the LIBERO embodiment, as LeRobot's processors read NVIDIA's."""
    keys = list(STATE_KEYS)
    return {"processor_class": "Gr00tN1d7Processor", "processor_kwargs": {
        "clip_outliers": True, "formalize_language": True, "image_crop_size": [230, 230],
        "image_target_size": [256, 256], "use_albumentations": False, "letter_box_transform": False,
        "max_action_horizon": 40, "max_state_dim": 132, "max_action_dim": 132, "use_percentiles": True,
        "use_relative_action": False, "modality_configs": {EMBODIMENT: {
            "video": {"delta_indices": [0], "modality_keys": list(CAMERAS)},
            "state": {"delta_indices": [0], "modality_keys": keys},
            "action": {"delta_indices": list(range(ACTION_HORIZON)), "modality_keys": keys},
            "language": {"delta_indices": [0], "modality_keys": ["annotation.human.action.task_description"]}}}}}


def random_init_model(backbone: Path, sizes: TinyGrootSizes | None = TinyGrootSizes(), seed: int = 0,
                      device: str = "cpu"):
    """LeRobot's `GR00TN17`, seeded random-init, of these sizes (None: the real ones, 3.1B parameters), built on
    `device`; its Qwen3-VL config and processor files written to the folder `backbone`, which its config names
    relative to the checkpoint (`model_name: "backbone"`)."""
    import torch
    from lerobot.policies.groot.groot_n1_7 import GR00TN17

    from premover_data.backbones.qwen_assets import write_processor_assets

    write_processor_assets(backbone)
    qwen3_vl_config(sizes).save_pretrained(backbone)
    torch.manual_seed(seed)
    config = groot_config(sizes)
    config.model_name = str(backbone)
    with own_backbone_folder(), torch.device(device):
        model = GR00TN17(config, load_backbone_weights=False)
    model.config.model_name = BACKBONE_FOLDER
    return model.eval()


def make_tiny_groot(out: Path, seed: int = 0, sizes: TinyGrootSizes = TinyGrootSizes(), stats: dict | None = None
                    ) -> Path:
    """Write a seeded random-init tiny GR00T-N1.7 checkpoint to `out` (idempotent for its arguments)."""
    from premover_data.backbones.tiny import building
    from premover_data.io import config_hash

    out = Path(out)
    stats = stats if stats is not None else statistics(seed=seed)
    record = {"kind": "tiny-random-init", "backbone": "groot-n1.7", "seed": seed, "sizes": asdict(sizes),
              "statistics": config_hash(stats)}
    marker = out / paths.BACKBONE_MARKER
    if marker.is_file() and json.loads(marker.read_text()) == record and (out / WEIGHTS_INDEX).is_file():
        return out
    with building(out) as build:
        model = random_init_model(build / BACKBONE_FOLDER, sizes, seed)
        # sharded, as NVIDIA's checkpoints are: LeRobot takes a folder with one model.safetensors for its own
        # fine-tuned layout, not a raw GR00T-N1.7 one
        model.save_pretrained(build, max_shard_size="24MB")
        for name, content in (("processor_config.json", processor_config()), ("statistics.json", stats),
                              ("embodiment_id.json", {EMBODIMENT: 0})):
            (build / name).write_text(json.dumps(content, indent=2, sort_keys=True) + "\n")
        (build / paths.BACKBONE_MARKER).write_text(json.dumps(record, indent=2) + "\n")
    return out


def is_groot(folder: Path) -> bool:
    """A folder whose config.json is a GR00T-N1.7's (LeRobot's own test: its model_type or model_version)."""
    from lerobot.policies.groot.configuration_groot import GROOT_N1_7, infer_groot_model_version

    return infer_groot_model_version(str(folder)) == GROOT_N1_7


def backbone_source(folder: Path) -> str:
    """Where a checkpoint folder's processor files are: its config's `model_name`, a folder relative to the
    checkpoint when one is there (the tiny checkpoint's), else as written (a hub id)."""
    config = json.loads((Path(folder) / "config.json").read_text())
    name = config.get("model_name", "nvidia/Cosmos-Reason2-2B")
    local = Path(folder) / name
    return str(local) if local.is_dir() else name


def require_extra(what) -> None:
    """One line when LeRobot's GR00T cannot import: what its `groot` extra installs (diffusers, dm-tree)."""
    try:
        import diffusers  # noqa: F401
        import tree  # noqa: F401
    except ImportError as exc:
        raise ConfigError(f"{what}: GR00T needs the groot extra ({exc.name} is missing): "
                          f"pip install -e '.[groot]'") from None


def check_checkpoint(checkpoint: str | Path) -> Path:
    """The checkpoint's local folder (hub.py: a local folder, or a hub repository's snapshot or subfolder); one line
    before any work for what LeRobot's GR00T cannot use: no GR00T extra, not a GR00T-N1.7 folder, no sidecars, no
    statistics for LIBERO's embodiment, no processor files."""
    from premover_data.backbones.hub import checkpoint_folder

    require_extra(checkpoint)
    path = checkpoint_folder(checkpoint)
    if not (path / "config.json").is_file() or not is_groot(path):
        raise ConfigError(f"{checkpoint}: not a GR00T-N1.7 checkpoint (no config.json of model_type {MODEL_TYPE})")
    missing = [name for name in SIDECARS if not (path / name).is_file()]
    if missing:
        raise ConfigError(f"{checkpoint}: no {', '.join(missing)}: LeRobot's GR00T processors read the cameras, "
                          f"action horizon and statistics from them")
    stats = json.loads((path / "statistics.json").read_text())
    if not isinstance(stats.get(EMBODIMENT), dict) or not stats[EMBODIMENT].get("action"):
        raise ConfigError(f"{path / 'statistics.json'}: no action statistics for {EMBODIMENT}, LIBERO's embodiment "
                          f"(it has: {', '.join(sorted(stats)) or 'none'})")
    source = backbone_source(path)
    if Path(source).is_dir() and not (Path(source) / "tokenizer.json").is_file():
        raise ConfigError(f"{source}: no tokenizer.json: the Qwen3-VL processor files GR00T's preprocessing loads")
    return path


@dataclass(frozen=True)
class GrootFacts:
    """What a GR00T-N1.7 checkpoint's files say, read without its weights."""

    depth: int  # language layers kept (select_layer): hidden states exist for layers 0..depth-1
    width: int  # the language model's width (backbone_embedding_dim)
    action_horizon: int  # actions a chunk keeps for the embodiment (LeRobot's infer_groot_n1_7_action_horizon)
    replan_interval: int  # of them, executed before the next chunk (infer_groot_n1_7_action_execution_horizon)
    cameras: tuple[str, ...]  # observation.images.<name>, in the checkpoint's order
    image_size: int  # each camera is resized to this square before patching
    token_grid: int  # image tokens per camera side: image_size / patch / merge (8 at 256 px, so 64 a camera)


def facts(checkpoint: str | Path) -> GrootFacts:
    from lerobot.policies.groot.configuration_groot import (infer_groot_n1_7_action_execution_horizon,
                                                             infer_groot_n1_7_action_horizon)

    from premover_data.backbones.qwen_assets import IMAGE_PROCESSOR

    path = check_checkpoint(checkpoint)
    config = json.loads((path / "config.json").read_text())
    kwargs = json.loads((path / "processor_config.json").read_text()).get("processor_kwargs", {})
    cameras = kwargs.get("modality_configs", {}).get(EMBODIMENT, {}).get("video", {}).get("modality_keys")
    size = (kwargs.get("image_target_size") or config.get("image_target_size") or [256, 256])[0]
    source = Path(backbone_source(path))
    image = json.loads((source / "preprocessor_config.json").read_text()) if source.is_dir() else IMAGE_PROCESSOR
    horizon = infer_groot_n1_7_action_horizon(path, EMBODIMENT)
    replan = infer_groot_n1_7_action_execution_horizon(path, EMBODIMENT)
    if not cameras or horizon is None or replan is None:
        raise ConfigError(f"{path / 'processor_config.json'}: no {EMBODIMENT} cameras or action horizon "
                          f"(processor_kwargs.modality_configs.{EMBODIMENT}.video / .action)")
    return GrootFacts(int(config.get("select_layer", 16)), int(config.get("backbone_embedding_dim", 2048)),
                      int(horizon), int(replan), tuple(cameras), int(size),
                      int(size) // (int(image["patch_size"]) * int(image["merge_size"])))


def identity(checkpoint: str | Path, precision: str) -> str:
    """What the backbone is: the sha256 of every file that changes its hidden states, prompt or actions (config,
    weights, sidecars, the processor files of a local backbone folder), by their path in the checkpoint, and the
    precision it runs in. The same in any folder."""
    import hashlib

    from premover_data.io import canonical_json, sha256_file

    path = check_checkpoint(checkpoint)
    names = ["config.json", *SIDECARS, "embodiment_id.json", WEIGHTS_INDEX, "model.safetensors"]
    files = [path / n for n in names] + sorted(path.glob("model-*.safetensors"))
    source = Path(backbone_source(path))
    if source.is_dir():
        files += sorted(p for p in source.rglob("*") if p.is_file())
    record = {"files": {p.relative_to(path).as_posix() if path in p.parents else str(p): sha256_file(p)
                        for p in files if p.is_file()}, "precision": precision}
    return hashlib.sha256(canonical_json(record).encode()).hexdigest()


def load_model(checkpoint: str | Path, device: str = "cpu"):
    """LeRobot's `GR00TN17.from_pretrained` on the checkpoint, its backbone config found as `backbone_source`
    says; fp32, as LeRobot's GrootPolicy casts it (`model_params_fp32`)."""
    from lerobot.policies.groot.groot_n1_7 import GR00TN17, _tie_unused_qwen_lm_head

    path = check_checkpoint(checkpoint)
    with own_backbone_folder():
        model = GR00TN17.from_pretrained(str(path), model_name=backbone_source(path))
    _tie_unused_qwen_lm_head(model.backbone.model)  # as GrootPolicy does after loading: the unused head saved none
    return model.float().to(device).eval()


def policy_config(checkpoint: str | Path, device: str = "cpu"):
    """LeRobot's GrootConfig for the checkpoint on LIBERO: its cameras, the 8-d state, the 7-d action, fp32."""
    from lerobot.configs import FeatureType, PolicyFeature
    from lerobot.policies.groot.configuration_groot import GrootConfig

    path = check_checkpoint(checkpoint)
    features = {f"observation.images.{name}": PolicyFeature(type=FeatureType.VISUAL, shape=(3, 256, 256))
                for name in facts(path).cameras}
    features["observation.state"] = PolicyFeature(type=FeatureType.STATE, shape=(sum(STATE_WIDTHS),))
    return GrootConfig(base_model_path=str(path), embodiment_tag=EMBODIMENT, input_features=features,
                       output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(len(ACTION_KEYS),))},
                       device=device, use_bf16=False)


def processors(checkpoint: str | Path, device: str = "cpu"):
    """LeRobot's own GR00T pre- and postprocessor for the checkpoint (`make_pre_post_processors`, as lerobot-eval
    makes them), its Qwen3-VL processor files from `backbone_source`."""
    from lerobot.policies.factory import make_pre_post_processors

    path = check_checkpoint(checkpoint)
    overrides = {"groot_n1_7_vlm_encode_v1": {"model_name": backbone_source(path)}}
    return make_pre_post_processors(policy_config(path, device), pretrained_path=str(path),
                                    preprocessor_overrides=overrides)


def layer_states(model, batch: dict, layers) -> tuple[dict, dict]:
    """One forward of LeRobot's GR00T backbone (`Qwen3Backbone.forward`) on a preprocessed batch, with a hook on
    each of `layers`' language layers: {k: layer k's output (B, S, D)} (what transformers records as
    `hidden_states[k + 1]`; Qwen3-VL's deepstack adds its vision features to the image positions after layers
    0-2 return), and LeRobot's own backbone output (`backbone_features`, `image_mask`, `backbone_attention_mask`)."""
    import torch

    decoder, layers = model.backbone.language_model.layers, list(layers)
    outside = [k for k in layers if not 0 <= k < len(decoder)]
    if outside:
        raise ConfigError(f"layer {outside[0]}: GR00T's backbone keeps language layers 0..{len(decoder) - 1} "
                          f"(select_layer {len(decoder)})")
    captured = {}
    hooks = [decoder[k].register_forward_hook(
        lambda _m, _i, out, k=k: captured.__setitem__(k, out[0] if isinstance(out, tuple) else out)) for k in layers]
    try:
        with torch.no_grad():
            backbone_inputs, _ = model.prepare_input(batch)
            output = model.backbone(backbone_inputs)
    finally:
        for hook in hooks:
            hook.remove()
    return {k: captured[k] for k in layers}, dict(output)


def last_language_token(input_ids):
    """Per row, the position of the last visible language token: the one before the row's last <|im_end|> (GR00T's
    prompts are left-padded and end `...instruction<|im_end|>\\n`)."""
    import torch

    from premover_data.backbones.qwen_assets import IM_END_ID

    ends = (input_ids == IM_END_ID).int()
    if not bool((ends.sum(1) > 0).all()):
        raise ValueError("a GR00T prompt row without <|im_end|>")
    last = input_ids.shape[1] - 1 - torch.flip(ends, [1]).argmax(1)
    return last - 1


def model_inputs(batch: dict) -> dict:
    """A preprocessed batch as LeRobot's GrootPolicy hands it to the model for an action chunk: its own filter
    (`_filter_groot_inputs`, without the action: it is predicted)."""
    from lerobot.policies.groot.modeling_groot import GrootPolicy

    return GrootPolicy._filter_groot_inputs(None, batch, include_action=False)
