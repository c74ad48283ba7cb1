"""The prompt a checkpoint was trained with, and the text of each (frame, prefix) pair's prompt.

`auto` reads the checkpoint: a saved LeRobot preprocessor (`policy_preprocessor.json`) whose steps include LeRobot's
pi05 state-prompt step means LeRobot prompts the checkpoint, when it trains it and when it evaluates it, with
`Task: {text}, State: {256-bin state};\\nAction: ` -> `lerobot`. No saved preprocessor means weights converted from
openpi alone, prompted as openpi's pi05_libero (discrete_state_input=False: the text, then "\\n") -> `openpi`.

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
STATE_PROMPT_STEP = "pi05_prepare_state_tokenizer_processor_step"
STATE_KEY = "observation.state"


def clean(prefix: str) -> str:
    """As both openpi's tokenizer and LeRobot's state-prompt step clean a task string."""
    return prefix.strip().replace("_", " ").replace("\n", " ")


def _preprocessor_file(checkpoint: str | Path) -> Path | None:
    local = Path(checkpoint)
    if local.is_dir():
        return local / PREPROCESSOR if (local / PREPROCESSOR).is_file() else None
    from huggingface_hub import hf_hub_download
    from huggingface_hub.errors import EntryNotFoundError

    try:
        return Path(hf_hub_download(str(checkpoint), PREPROCESSOR))
    except EntryNotFoundError:
        return None


def detect_prompt_format(checkpoint: str | Path) -> PromptFormat:
    path = _preprocessor_file(checkpoint)
    if path is None:
        return PromptFormat.openpi
    try:
        steps = json.loads(path.read_text())["steps"]
    except (OSError, json.JSONDecodeError, KeyError, TypeError) as exc:
        raise ConfigError(f"{path}: not a LeRobot processor config ({exc.__class__.__name__}: {exc})") from None
    return PromptFormat.lerobot if any(s.get("registry_name") == STATE_PROMPT_STEP for s in steps) \
        else PromptFormat.openpi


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
            start = text.find(clean(prefix))
            if start < 0:
                raise ConfigError(f"LeRobot's preprocessor turned {prefix!r} into {text!r}, which does not contain "
                                  f"it; the prefix's tokens cannot be located")
            out.append((text, start))
        return out


def prompts_for(prompt_format: str, checkpoint: str | Path, tokenizer):
    if prompt_format == PromptFormat.auto:
        prompt_format = detect_prompt_format(checkpoint)
    if prompt_format == PromptFormat.lerobot:
        return LeRobotPrompts(checkpoint, tokenizer)
    if prompt_format == PromptFormat.openpi:
        return OpenpiPrompts()
    raise ConfigError(f"prompt format must be one of {', '.join(PromptFormat)}, not {prompt_format!r}")
