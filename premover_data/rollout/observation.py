"""What the policy sees of a simulator observation: each view upright and resized as the prompt format's training
pipeline resized its frames, the 8-d robot state, as LeRobot's policy batch (the rollout's episodes and the openpi
server's requests both build it here)."""

from __future__ import annotations

import numpy as np
import torch

from premover_data.transforms.resize import Resize
from premover_data.transforms.steps import ROBOT_STATE, UnitFloat, policy_images


def policy_image(obs: dict, view: str, method: Resize, size: int = 224) -> np.ndarray:
    """A view's picture as the policy sees it: upright as openpi turns it, resized as the prompt format's training
    pipeline resized its frames (uint8, H x W x 3)."""
    raw = obs["agentview_image"] if view == "agentview" else obs["robot0_eye_in_hand_image"]
    return np.asarray(policy_images(size, method)(raw))


def policy_batch(images: dict[str, np.ndarray], state: np.ndarray, slots) -> dict:
    """LeRobot's policy batch from the views as the policy sees them (uint8 H x W x 3 by view name) and the 8-d
    state: images keyed by the checkpoint's camera names, float in [0, 1], channels first; `observation.state`."""
    batch = {"observation.state": torch.as_tensor(np.asarray(state, dtype=np.float32))[None]}
    for name, view in slots:
        if view is not None:
            batch[name] = UnitFloat()(images[view])
    return batch


def observation(obs: dict, slots, method: Resize, size: int = 224) -> tuple[dict, np.ndarray]:
    """LeRobot's policy batch of a simulator observation and the raw 8-d state (eef position, eef axis-angle,
    gripper qpos)."""
    state = ROBOT_STATE(obs)
    images = {view: policy_image(obs, view, method, size) for _, view in slots if view is not None}
    return policy_batch(images, state, slots), state


def observation_transforms(method: Resize, size: int = 224) -> dict[str, list]:
    """What `observation` applies, as the stage's meta/info.json records it."""
    return {"image": policy_images(size, method).then(UnitFloat()).describe(), "state": ROBOT_STATE.describe()}
