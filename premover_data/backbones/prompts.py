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

import warnings
from pathlib import Path

import numpy as np

from premover_data.backbones.actions import read_norm_stats
from premover_data.backbones.checkpoint import PREPROCESSOR, Checkpoint, resolve
from premover_data.backbones.options import PromptFormat
from premover_data.errors import ConfigError
from premover_data.transforms.steps import QUANTILE_EPS

STATE_KEY = "observation.state"
TASK_LEAD = "Task: "  # both state prompts begin with it; the instruction follows at this offset


def clean(prefix: str) -> str:
    """As both openpi's tokenizer and LeRobot's state-prompt step clean a task string."""
    return prefix.strip().replace("_", " ").replace("\n", " ")


def resolve_prompt_format(requested: str, checkpoint: str | Path) -> PromptFormat:
    """`auto` -> the checkpoint's format; a forced format that disagrees with the checkpoint's is kept, with a
    warning."""
    detected = resolve(checkpoint).prompt_format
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

    def __init__(self, checkpoint: Checkpoint | str, norm_stats: str | Path | None = None):
        path = norm_stats or resolve(checkpoint).norm_stats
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

    def __init__(self, checkpoint: Checkpoint | str, tokenizer):
        from lerobot.processor import PolicyProcessorPipeline, TokenizerProcessorStep

        from premover_data.backbones.tokenizer import PipelineTokenizer

        if resolve(checkpoint).file(PREPROCESSOR) is None:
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


def prompts_for(prompt_format: str, checkpoint: Checkpoint | str, tokenizer, norm_stats: str | Path | None = None):
    if prompt_format == PromptFormat.auto:
        prompt_format = resolve(checkpoint).prompt_format
    if prompt_format == PromptFormat.lerobot:
        return LeRobotPrompts(checkpoint, tokenizer)
    if prompt_format == PromptFormat.openpi_state:
        return OpenpiStatePrompts(checkpoint, norm_stats)
    if prompt_format == PromptFormat.openpi:
        return OpenpiPrompts()
    raise ConfigError(f"prompt format must be one of {', '.join(PromptFormat)}, not {prompt_format!r}")
