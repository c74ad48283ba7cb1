"""The backbone's choices, importable without torch (the CLI reads them for --help)."""

from __future__ import annotations

from enum import StrEnum

DEFAULT_LAYER = 12


class Backbone(StrEnum):
    pi05 = "pi05"  # LeRobot's pi05 (backbones/pi05.py): the embedded default's
    groot = "groot"  # LeRobot's GR00T-N1.7 (backbones/groot.py): needs the groot extra


class PromptFormat(StrEnum):
    auto = "auto"  # the checkpoint's own (backbones/prompts.py says how it is read)
    openpi = "openpi"  # openpi's pi05_libero (discrete_state_input=False): BOS, the text, then a tokenized "\n"
    openpi_state = "openpi_state"  # openpi's pi05 default (discrete_state_input=True): "Task: {text}, State:
    # {256-bin quantile-normalised state};\nAction: ", the state normalised with the checkpoint's norm_stats.json
    lerobot = "lerobot"  # LeRobot's pi05 processor: "Task: {text}, State: {256-bin state};\nAction: "

    @property
    def trained_by(self) -> str:
        """Whose training pipeline the format is: openpi's or LeRobot's (its image resize, transforms/resize.py)."""
        return "lerobot" if self == PromptFormat.lerobot else "openpi"


class Attention(StrEnum):
    eager = "eager"  # what LeRobot's pi05 runs the prefix with at inference (`sample_actions`)
    sdpa = "sdpa"  # faster; equal to float tolerance
