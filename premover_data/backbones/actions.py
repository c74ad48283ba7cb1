"""Actions as the checkpoint's own training pipeline turns the policy's output into the robot's commands.

pi05 predicts normalised actions, padded to its `max_action_dim` (32). What undoes the normalisation depends on who
trained the checkpoint:

- LeRobot (`lerobot-train`, and LeRobot's hub conversions): its saved postprocessor (`policy_postprocessor.json`
  with the unnormaliser's statistics beside it), run as LeRobot's own evaluation runs it.
- openpi (weights converted with openpi's `examples/convert_jax_model_to_pytorch.py`, which copies the training
  run's `assets/<asset_id>/norm_stats.json` beside them): openpi's `Unnormalize` with quantiles, pi05's default,
  `(x + 1) / 2 * (q99 - q01 + 1e-6) + q01` on the statistics' dimensions, the rest passed through.

Then LIBERO's (and VLA-Arena's) 7 action dims are kept, as openpi's `LiberoOutputs` and LeRobot's LIBERO
environment keep them. A checkpoint with neither, or whose postprocessor holds no action statistics (LeRobot's
pi05_base layout: `features: {}`), is refused: its actions would reach the simulator still normalised.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from premover_data.backbones.checkpoint import NORM_STATS, OPENPI_CONFIG, POSTPROCESSOR, Checkpoint, resolve
from premover_data.errors import ConfigError
from premover_data.transforms.steps import Chain, KeepDims, LeRobotPostprocessor, QuantileUnnormalize

ROBOT_ACTION_DIMS = 7  # LIBERO's and VLA-Arena's Panda: 6 OSC_POSE deltas and the gripper


def read_norm_stats(path: str | Path) -> dict[str, dict[str, np.ndarray]]:
    """openpi's `norm_stats.json` (`{"norm_stats": {"actions": {"mean", "std", "q01", "q99"}, "state": ...}}`) as
    arrays; anything else is one line."""
    path = Path(path)
    try:
        stats = json.loads(path.read_text())["norm_stats"]
        out = {key: {name: np.asarray(values, dtype=np.float32) for name, values in entry.items()
                     if values is not None} for key, entry in stats.items()}
        q01, q99 = out["actions"]["q01"], out["actions"]["q99"]
    except (OSError, json.JSONDecodeError, KeyError, TypeError, ValueError, AttributeError) as exc:
        raise ConfigError(f"{path}: not openpi's norm_stats.json with action quantiles ({exc.__class__.__name__}: "
                          f"{exc})") from None
    if q01.ndim != 1 or q01.shape != q99.shape or not np.all(np.isfinite(q01)) or not np.all(np.isfinite(q99)):
        raise ConfigError(f"{path}: actions q01 and q99 must be finite vectors of one length")
    return out


def write_norm_stats(stats: dict[str, dict[str, np.ndarray]], path: Path) -> None:
    """In openpi's layout (`openpi.shared.normalize.save`)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    body = {key: {name: np.asarray(v, dtype=np.float64).tolist() for name, v in entry.items()}
            for key, entry in stats.items()}
    path.write_text(json.dumps({"norm_stats": body}, indent=2) + "\n")


def norm_stats_from(states: np.ndarray, actions: np.ndarray) -> dict[str, dict[str, np.ndarray]]:
    """The statistics openpi's `compute_norm_stats.py` records, over every step of a dataset's (8-d) states and
    (7-d) actions."""
    def summary(x: np.ndarray) -> dict[str, np.ndarray]:
        x = np.asarray(x, dtype=np.float64)
        return {"mean": x.mean(0), "std": x.std(0), "q01": np.quantile(x, 0.01, axis=0),
                "q99": np.quantile(x, 0.99, axis=0)}

    return {"state": summary(states), "actions": summary(actions)}


def lerobot_postprocessor(checkpoint: Checkpoint | str) -> LeRobotPostprocessor:
    """The saved postprocessor, refused when its unnormaliser holds no action statistics."""
    from lerobot.configs.types import NormalizationMode
    from lerobot.processor import PolicyProcessorPipeline, UnnormalizerProcessorStep
    from lerobot.processor.converters import policy_action_to_transition, transition_to_policy_action

    pipeline = PolicyProcessorPipeline.from_pretrained(
        str(checkpoint), config_filename=POSTPROCESSOR, to_transition=policy_action_to_transition,
        to_output=transition_to_policy_action)
    steps = [s for s in pipeline.steps if isinstance(s, UnnormalizerProcessorStep)]
    mode = None
    for step in steps:
        feature = step.features.get("action")
        if feature is not None:
            mode = step.norm_map.get(feature.type, NormalizationMode.IDENTITY)
            if mode == NormalizationMode.IDENTITY or step.stats.get("action"):
                return LeRobotPostprocessor(pipeline, f"{checkpoint}/{POSTPROCESSOR}")
    raise ConfigError(f"{checkpoint}/{POSTPROCESSOR}: holds no action statistics (its unnormaliser "
                      f"{'has no action feature' if mode is None else f'has no {mode.value} statistics'}): the "
                      f"policy's actions would reach the simulator normalised; give openpi's statistics with "
                      f"--norm-stats")


def action_postprocessor(checkpoint: Checkpoint | str | Path, norm_stats: str | Path | None = None) -> Chain:
    """The chain from the policy's (B, chunk, max_action_dim) output to the robot's (B, chunk, 7) commands: its
    un-normalisation (`norm_stats`, openpi's file, when given, else the checkpoint's LeRobot postprocessor, else
    openpi's statistics beside it; neither is one line), then the robot's dims."""
    checkpoint = resolve(checkpoint)
    keep = KeepDims(ROBOT_ACTION_DIMS)
    if not norm_stats and checkpoint.has_postprocessor:
        return Chain((lerobot_postprocessor(checkpoint), keep))
    found = norm_stats or checkpoint.norm_stats
    if found is not None:
        stats = read_norm_stats(found)["actions"]
        return Chain((QuantileUnnormalize(stats["q01"], stats["q99"], str(found)), keep))
    raise ConfigError(f"{checkpoint}: no {POSTPROCESSOR} (LeRobot) and no {NORM_STATS} (openpi, in assets/<asset_id>/"
                      f"): nothing says how to un-normalise its actions; give openpi's file with --norm-stats")


OPENPI_REPLAN_STEPS = 5  # openpi's LIBERO client (examples/libero/main.py) and VLA-Arena's openpi evaluator


def replan_interval(checkpoint: Checkpoint | str | Path, trained_by: str,
                    allow_mismatch: bool = False) -> tuple[int, list[str]]:
    """How many actions of each predicted chunk the checkpoint's own evaluation executes before the next forward:
    LeRobot's `n_action_steps` (config.json) for a LeRobot-trained checkpoint, openpi's client's 5 for one converted
    from openpi. A config whose chunk disagrees with the horizon openpi trained it with (`action_horizon` in
    openpi's conversion config, kept as openpi_config.json) is refused in one line, or with `allow_mismatch` run as
    it is, with a warning: LeRobot users report 15-23 points of success lost that way (huggingface/lerobot issues
    2156, 4614)."""
    checkpoint = resolve(checkpoint)
    facts = checkpoint.facts
    warnings = []
    horizon = checkpoint.openpi_horizon if trained_by == "openpi" else None
    if horizon is not None and horizon != facts.chunk_size:
        problem = (f"{checkpoint}: config.json's chunk_size {facts.chunk_size} disagrees with the action_horizon "
                   f"{horizon} openpi trained it with ({OPENPI_CONFIG})")
        if not allow_mismatch:
            raise ConfigError(f"{problem}: set chunk_size to {horizon}, or pass --chunk-mismatch to run it as it is")
        warnings.append(f"warning: {problem}: set chunk_size to {horizon}")
    steps = facts.n_action_steps if trained_by == "lerobot" else OPENPI_REPLAN_STEPS
    return min(steps, facts.chunk_size), warnings
