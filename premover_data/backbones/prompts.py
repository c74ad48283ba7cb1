"""The prompt a checkpoint was trained with, and the text of each (frame, prefix) pair's prompt.

`auto` reads the checkpoint, and refuses to guess:
- a saved LeRobot preprocessor (`policy_preprocessor.json`) whose steps include LeRobot's pi05 state-prompt step:
  LeRobot prompts the checkpoint, when it trains it and when it evaluates it, with
  `Task: {text}, State: {256-bin state};\\nAction: ` -> `lerobot`;
- a preprocessor without that step, or no preprocessor beside LeRobot's other training files (`train_config.json`,
  `policy_postprocessor.json`): a LeRobot-trained checkpoint copied without what its prompt is built with -> one
  line, never a guess;
- none of LeRobot's files: weights converted from openpi. openpi's pi05 configs say in `discrete_state_input`
  whether the state is part of the prompt; the conversion's own config (`openpi_config.json` here, since LeRobot's
  loader needs config.json) says so when it carries the key -> `openpi_state` (`Task: {text}, State: {256-bin
  quantile-normalised state};\\nAction: `, openpi's tokenizer, the state normalised with the checkpoint's
  norm_stats.json); otherwise pi05_libero's setting, discrete_state_input=False (the text, then "\\n") -> `openpi`.

For `lerobot` the text is built by LeRobot's own saved pipeline, every step before its tokenizer (renames, the
normaliser with the checkpoint's own statistics and normalization mapping, the state-prompt step), so MEAN_STD and
QUANTILES checkpoints each get their own discretised state.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import numpy as np

from premover_data.backbones.options import PromptFormat
from premover_data.errors import ConfigError

PREPROCESSOR = "policy_preprocessor.json"
LEROBOT_TRAINING_FILES = ("train_config.json", "policy_postprocessor.json")
OPENPI_CONFIG = "openpi_config.json"  # openpi's conversion's config.json, kept under this name
STATE_PROMPT_STEP = "pi05_prepare_state_tokenizer_processor_step"
STATE_KEY = "observation.state"
TASK_LEAD = "Task: "  # both state prompts begin with it; the instruction follows at this offset


def clean(prefix: str) -> str:
    """As both openpi's tokenizer and LeRobot's state-prompt step clean a task string."""
    return prefix.strip().replace("_", " ").replace("\n", " ")


def _preprocessor_file(checkpoint: str | Path) -> Path | None:
    from premover_data.backbones.hub import checkpoint_file

    return checkpoint_file(checkpoint, PREPROCESSOR)


def detect_prompt_format(checkpoint: str | Path) -> PromptFormat:
    path = _preprocessor_file(checkpoint)
    local = Path(checkpoint)
    if path is None:
        lerobot = [name for name in LEROBOT_TRAINING_FILES if (local / name).is_file()]
        if lerobot:
            raise ConfigError(f"{checkpoint}: has LeRobot's {', '.join(lerobot)} but no {PREPROCESSOR}, which its "
                              f"prompt is built with: copy the checkpoint with its processor files, or force "
                              f"--prompt-format")
        return openpi_format(local)
    try:
        steps = [s.get("registry_name") for s in json.loads(path.read_text())["steps"]]
    except (OSError, json.JSONDecodeError, KeyError, TypeError, AttributeError) as exc:
        raise ConfigError(f"{path}: not a LeRobot processor config ({exc.__class__.__name__}: {exc})") from None
    if STATE_PROMPT_STEP not in steps:
        raise ConfigError(f"{path}: a LeRobot preprocessor without pi05's state-prompt step ({STATE_PROMPT_STEP}; "
                          f"steps: {', '.join(map(str, steps))}): its prompt cannot be told; force --prompt-format")
    return PromptFormat.lerobot


def openpi_format(checkpoint: Path) -> PromptFormat:
    """openpi's format for a converted checkpoint: its openpi config's `discrete_state_input` when it has one."""
    config = checkpoint / OPENPI_CONFIG
    if not config.is_file():
        return PromptFormat.openpi
    try:
        discrete = json.loads(config.read_text()).get("discrete_state_input")
    except (OSError, json.JSONDecodeError, AttributeError) as exc:
        raise ConfigError(f"{config}: not openpi's config ({exc.__class__.__name__}: {exc})") from None
    if discrete not in (None, True, False):
        raise ConfigError(f"{config}: discrete_state_input must be true or false, not {discrete!r}")
    return PromptFormat.openpi_state if discrete else PromptFormat.openpi


def resolve_prompt_format(requested: str, checkpoint: str | Path) -> PromptFormat:
    """`auto` -> the checkpoint's format; a forced format that disagrees with the checkpoint's is kept, with a
    warning."""
    detected = detect_prompt_format(checkpoint)
    if requested == PromptFormat.auto:
        return detected
    forced = PromptFormat(requested)
    if forced != detected:
        warnings.warn(f"--prompt-format {forced} forced, but {checkpoint} was trained with the {detected} prompt "
                      f"(see premover_data/backbones/prompts.py)", stacklevel=2)
    return forced


class OpenpiPrompts:
    """openpi's pi05_libero: the cleaned text alone; the tokens end with a separately tokenized "\\n"."""

    newline_suffix = True

    def __call__(self, prefixes: list[str], states) -> list[tuple[str, int]]:
        return [(clean(p), 0) for p in prefixes]


STATE_BINS = np.linspace(-1, 1, 256 + 1)[:-1]  # openpi's tokenizer and LeRobot's state-prompt step


def state_prompt(text: str, normalised_state: np.ndarray) -> tuple[str, int]:
    """openpi's pi05 prompt with the state (`PaligemmaTokenizer.tokenize(prompt, state)`): the 256-bin index of each
    normalised state dim, and the offset of the instruction in it."""
    bins = np.digitize(normalised_state, bins=STATE_BINS) - 1
    return f"{TASK_LEAD}{clean(text)}, State: {' '.join(map(str, bins))};\nAction: ", len(TASK_LEAD)


class OpenpiStatePrompts:
    """openpi's pi05 with discrete_state_input=True: the state quantile-normalised with the checkpoint's
    norm_stats.json (openpi's `Normalize(use_quantiles=True)`, before padding), in the text."""

    newline_suffix = False

    def __init__(self, checkpoint: str | Path, norm_stats: str | Path | None = None):
        from premover_data.backbones.actions import QUANTILE_EPS, find_norm_stats, read_norm_stats

        path = norm_stats or find_norm_stats(checkpoint)
        if path is None:
            raise ConfigError(f"{checkpoint}: the openpi_state prompt needs the state's statistics, and there is no "
                              f"norm_stats.json beside it; give it with --norm-stats")
        state = read_norm_stats(path).get("state", {})
        if "q01" not in state or "q99" not in state:
            raise ConfigError(f"{path}: no state q01/q99, which the openpi_state prompt normalises the state with")
        self.q01, self.q99, self.eps = state["q01"], state["q99"], QUANTILE_EPS

    def __call__(self, prefixes: list[str], states) -> list[tuple[str, int]]:
        out = []
        for prefix, state in zip(prefixes, states):
            x = np.asarray(state, dtype=np.float32)
            q01, q99 = self.q01[:x.shape[-1]], self.q99[:x.shape[-1]]
            out.append(state_prompt(prefix, (x - q01) / (q99 - q01 + self.eps) * 2.0 - 1.0))
        return out


class LeRobotPrompts:
    """LeRobot's saved preprocessor pipeline, run up to (not including) its tokenizer step."""

    newline_suffix = False

    def __init__(self, checkpoint: str | Path, tokenizer):
        from lerobot.processor import PolicyProcessorPipeline, TokenizerProcessorStep

        from premover_data.backbones.tokenizer import PipelineTokenizer

        if _preprocessor_file(checkpoint) is None:
            raise ConfigError(f"{checkpoint}: no {PREPROCESSOR}, which the lerobot prompt format is built with; "
                              f"use --prompt-format openpi (or auto)")
        # the tokenizer step would download PaliGemma's gated tokenizer; it is never run, the ids come from ours
        self.pipeline = PolicyProcessorPipeline.from_pretrained(
            str(checkpoint), config_filename=PREPROCESSOR,
            overrides={"tokenizer_processor": {"tokenizer": PipelineTokenizer(tokenizer)}})
        steps = self.pipeline.steps
        cut = next((i for i, s in enumerate(steps) if isinstance(s, TokenizerProcessorStep)), len(steps))
        self.steps = steps[:cut]

    def __call__(self, prefixes: list[str], states) -> list[tuple[str, int]]:
        import torch
        from lerobot.lerobot_types import TransitionKey

        batch = {STATE_KEY: torch.as_tensor(np.stack(states), dtype=torch.float32), "task": list(prefixes)}
        transition = self.pipeline.to_transition(batch)
        for step in self.steps:
            transition = step(transition)
        texts = transition[TransitionKey.COMPLEMENTARY_DATA]["task"]
        out = []
        for prefix, text in zip(prefixes, texts):
            # the instruction sits at a fixed place in the template, never searched for ("a" is inside "Task: ")
            if not text.startswith(f"{TASK_LEAD}{clean(prefix)}, State: "):
                raise ConfigError(f"LeRobot's preprocessor turned {prefix!r} into {text!r}, not pi05's "
                                  f"'{TASK_LEAD}<text>, State: ...' prompt; the prefix's tokens cannot be located")
            out.append((text, len(TASK_LEAD)))
        return out


def prompts_for(prompt_format: str, checkpoint: str | Path, tokenizer, norm_stats: str | Path | None = None):
    if prompt_format == PromptFormat.auto:
        prompt_format = detect_prompt_format(checkpoint)
    if prompt_format == PromptFormat.lerobot:
        return LeRobotPrompts(checkpoint, tokenizer)
    if prompt_format == PromptFormat.openpi_state:
        return OpenpiStatePrompts(checkpoint, norm_stats)
    if prompt_format == PromptFormat.openpi:
        return OpenpiPrompts()
    raise ConfigError(f"prompt format must be one of {', '.join(PromptFormat)}, not {prompt_format!r}")
