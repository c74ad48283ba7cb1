"""The `premover_recorded` policy (this package's __init__): each `select_action` the next recorded command, for
every environment of the batch; LIBERO's dummy action once the recording is spent."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from lerobot.policies.pretrained import PreTrainedPolicy
from premover_data.benchmarks import HOLD_ACTION
from premover_data.rollout.lerobot_recorded.configuration_premover_recorded import PremoverRecordedConfig


class PremoverRecordedPolicy(PreTrainedPolicy):
    config_class = PremoverRecordedConfig
    name = "premover_recorded"

    def __init__(self, config: PremoverRecordedConfig, **kwargs):
        super().__init__(config)
        path = Path(config.actions)
        try:
            actions = np.load(path)
        except (OSError, ValueError) as exc:
            raise ValueError(f"--policy.actions {path}: not a .npy of recorded commands ({exc})") from None
        if actions.ndim != 2 or actions.shape[1] != len(HOLD_ACTION) or not np.isfinite(actions).all():
            raise ValueError(f"--policy.actions {path}: {actions.shape} is not (steps, {len(HOLD_ACTION)}) of "
                             f"finite robot commands")
        # float64, as recorded: LIBERO's env.step takes the commands as they are, so float32 would round them
        self.register_buffer("actions", torch.as_tensor(actions, dtype=torch.float64), persistent=False)
        self.served = 0

    def reset(self) -> None:
        self.served = 0

    def select_action(self, batch: dict[str, torch.Tensor], **kwargs) -> torch.Tensor:
        action = (self.actions[self.served] if self.served < len(self.actions)
                  else torch.tensor(HOLD_ACTION, dtype=torch.float64))
        self.served += 1
        return action.expand(len(batch["observation.state"]), -1).clone()

    def predict_action_chunk(self, batch: dict[str, torch.Tensor], **kwargs) -> torch.Tensor:
        """The rest of the recording, as one chunk per environment."""
        return self.actions[self.served:][None].expand(len(batch["observation.state"]), -1, -1).clone()

    def forward(self, batch: dict[str, torch.Tensor]):
        raise NotImplementedError("premover_recorded serves a recording: there is nothing to train")

    def get_optim_params(self) -> dict:
        return {}
