"""The backbone's choices, importable without torch (the CLI reads them for --help)."""

from __future__ import annotations

from enum import StrEnum

DEFAULT_LAYER = 12


class PromptFormat(StrEnum):
    auto = "auto"  # the checkpoint's own (backbones/prompts.py says how it is read)
    openpi = "openpi"  # openpi's pi05_libero: BOS, the text, then a separately tokenized "\n"
    lerobot = "lerobot"  # LeRobot's pi05 processor: "Task: {text}, State: {256-bin state};\nAction: "


class Attention(StrEnum):
    eager = "eager"  # what LeRobot's pi05 runs the prefix with at inference (`sample_actions`)
    sdpa = "sdpa"  # faster; equal to float tolerance
