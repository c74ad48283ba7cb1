"""The `premover_recorded` policy type's config (this package's __init__): the recording to serve."""

from __future__ import annotations

from dataclasses import dataclass

from lerobot.configs.policies import PreTrainedConfig
from lerobot.optim.optimizers import AdamWConfig


@PreTrainedConfig.register_subclass("premover_recorded")
@dataclass
class PremoverRecordedConfig(PreTrainedConfig):
    actions: str = ""  # a .npy of (steps, 7) robot commands, served in order
    push_to_hub: bool = False  # a recording is never uploaded

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.actions:
            raise ValueError("--policy.actions: the premover_recorded policy needs a .npy of recorded commands")

    @property
    def observation_delta_indices(self) -> None:
        return None

    @property
    def action_delta_indices(self) -> None:
        return None

    @property
    def reward_delta_indices(self) -> None:
        return None

    def get_optimizer_preset(self) -> AdamWConfig:
        return AdamWConfig(lr=0.0)  # nothing to train: LeRobot's interface asks for one

    def get_scheduler_preset(self) -> None:
        return None

    def validate_features(self) -> None:
        """Any observation will do: the commands do not depend on it."""
