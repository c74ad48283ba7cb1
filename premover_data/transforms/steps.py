"""The policy's observation and action transforms as named, composable steps: one definition for replay,
cache-hidden and the rollout, as openpi's `transforms.py` composes its around a checkpoint.

A `Chain` applies its steps in order and describes itself (each step's name, settings and what it reproduces);
the stages record those descriptions in their meta/info.json under `transforms`:

- replay: a MuJoCo render (top-down) -> `RobosuiteFrame` (robosuite's bottom-up observation) -> `Orient` (what the
  policy sees) -> `ResizeTo` (as the checkpoint's training pipeline resized); a mask takes the first two steps, so
  it labels the pixels it covers; the state is `RobotState` of the robot's proprioception (sim/robot.py reads it
  from the MuJoCo state as robosuite's observables do).
- the rollout: robosuite's observation -> `Orient` -> `ResizeTo` -> `UnitFloat` (LeRobot's image feature), and
  `RobotState` of the observation; the policy's actions -> `QuantileUnnormalize` (openpi's) or
  `LeRobotPostprocessor` (the checkpoint's saved one), chosen by backbones/actions.py -> `KeepDims` (the robot's 7).
- cache-hidden: the stored frames -> `ModelInput` (LeRobot pi05's own image preprocessing).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from premover_data.transforms.orientation import Orientation
from premover_data.transforms.resize import DESCRIPTIONS, Resize, resize

QUANTILE_EPS = 1e-6  # openpi's


@dataclass(frozen=True)
class Step:
    """One named transform; `settings()` is what its description records besides its name and `how`."""

    name: ClassVar[str] = ""
    how: ClassVar[str] = ""

    def __call__(self, x): raise NotImplementedError

    def settings(self) -> dict[str, Any]:
        return {}

    def describe(self) -> dict[str, Any]:
        return {"step": self.name, **self.settings(), "how": self.how}


@dataclass(frozen=True)
class Chain:
    """Steps applied in order."""

    steps: tuple[Step, ...]

    def __call__(self, x):
        for step in self.steps:
            x = step(x)
        return x

    def then(self, *steps: Step) -> Chain:
        return Chain((*self.steps, *steps))

    def describe(self) -> list[dict[str, Any]]:
        return [step.describe() for step in self.steps]


# -- images -------------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class RobosuiteFrame(Step):
    name: ClassVar[str] = "robosuite_frame"
    how: ClassVar[str] = "img[::-1]: MuJoCo's Renderer image is top-down, robosuite's observation bottom-up (GL rows)"

    def __call__(self, image):
        return image[::-1]


# robosuite's bottom-up observation -> the orientation named
FROM_ROBOSUITE = {
    Orientation.policy: lambda img: img[::-1, ::-1],
    Orientation.upright: lambda img: img[::-1],
    Orientation.robosuite: lambda img: img,
}
ORIENT_HOW = {
    Orientation.policy: "obs[::-1, ::-1]: robosuite's image turned 180 degrees, as openpi's LIBERO client and "
                        "VLA-Arena's openpi evaluator feed pi0.5",
    Orientation.upright: "obs[::-1]: the scene upright, as MuJoCo renders it",
    Orientation.robosuite: "obs: robosuite's own bottom-up image, as LIBERO's HDF5 files store it",
}


@dataclass(frozen=True)
class Orient(Step):
    """robosuite's observation image (or a mask in its frame) in the orientation named."""

    orientation: Orientation = Orientation.policy
    name: ClassVar[str] = "orient"

    def __call__(self, image):
        return FROM_ROBOSUITE[self.orientation](image)

    def settings(self) -> dict[str, Any]:
        return {"orientation": str(self.orientation)}

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "how": ORIENT_HOW[self.orientation]}


@dataclass(frozen=True)
class ResizeTo(Step):
    """(H, W, 3) uint8 -> (size, size, 3) uint8, as the checkpoint's training pipeline resized (resize.py)."""

    size: int
    method: Resize
    name: ClassVar[str] = "resize"

    def __call__(self, image):
        return resize(np.ascontiguousarray(image), self.size, self.method)

    def settings(self) -> dict[str, Any]:
        return {"size": self.size, "method": str(self.method)}

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "how": DESCRIPTIONS[self.method]}


@dataclass(frozen=True)
class UnitFloat(Step):
    name: ClassVar[str] = "unit_float"
    how: ClassVar[str] = "(H, W, 3) uint8 -> (1, 3, H, W) float in [0, 1]: a LeRobot image feature"

    def __call__(self, image):
        import torch

        return torch.from_numpy(np.array(image)).permute(2, 0, 1)[None].float() / 255.0


@dataclass(frozen=True)
class ModelInput(Step):
    """(B, H, W, 3) uint8 -> (B, 3, h, w) float in [-1, 1] on `device`, as LeRobot pi05's `_preprocess_images`."""

    resolution: tuple[int, int]
    device: Any = "cpu"
    name: ClassVar[str] = "model_input"
    how: ClassVar[str] = ("uint8 / 255, resize_with_pad_torch where the size differs, x 2 - 1, channels first: "
                          "LeRobot pi05's _preprocess_images")

    def __call__(self, images):
        import torch
        from lerobot.policies.common.vla_utils import resize_with_pad_torch

        img = torch.as_tensor(images, device=self.device).to(torch.float32) / 255.0
        if tuple(img.shape[1:3]) != tuple(self.resolution):
            img = resize_with_pad_torch(img, *self.resolution)
        return (img * 2.0 - 1.0).permute(0, 3, 1, 2)

    def settings(self) -> dict[str, Any]:
        return {"resolution": list(self.resolution)}


def policy_images(size: int, method: Resize, orientation: Orientation = Orientation.policy,
                  rendered: bool = False) -> Chain:
    """robosuite's observation image (`rendered`: a MuJoCo render) as the policy sees it, uint8."""
    first = (RobosuiteFrame(),) if rendered else ()
    return Chain((*first, Orient(orientation), ResizeTo(size, method)))


def policy_masks(orientation: Orientation = Orientation.policy) -> Chain:
    """A per-pixel map of a MuJoCo render in the frame of `policy_images(..., rendered=True)`'s pixels."""
    return Chain((RobosuiteFrame(), Orient(orientation)))


# -- state --------------------------------------------------------------------------------------------------------

PROPRIOCEPTION = ("robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos")  # robosuite's keys (quat: xyzw)


def quat2axisangle(quat_xyzw: np.ndarray) -> np.ndarray:
    """robosuite's transform_utils.quat2axisangle."""
    w = min(max(float(quat_xyzw[3]), -1.0), 1.0)
    den = math.sqrt(1.0 - w * w)
    if math.isclose(den, 0.0):
        return np.zeros(3)
    return quat_xyzw[:3] * 2.0 * math.acos(w) / den


@dataclass(frozen=True)
class RobotState(Step):
    name: ClassVar[str] = "robot_state"
    how: ClassVar[str] = ("float32 (8,): robot0_eef_pos, quat2axisangle(robot0_eef_quat), robot0_gripper_qpos, as "
                          "openpi's LIBERO client sends observation/state")

    def __call__(self, obs):
        return np.concatenate([obs["robot0_eef_pos"], quat2axisangle(np.asarray(obs["robot0_eef_quat"])),
                               obs["robot0_gripper_qpos"]]).astype(np.float32)


ROBOT_STATE = Chain((RobotState(),))


# -- actions ------------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class QuantileUnnormalize(Step):
    """openpi's quantile `Unnormalize` on the statistics' dimensions, the rest passed through (numpy, float32)."""

    q01: np.ndarray
    q99: np.ndarray
    source: str
    name: ClassVar[str] = "unnormalize"
    how: ClassVar[str] = "(x + 1) / 2 * (q99 - q01 + 1e-6) + q01: openpi's Unnormalize(use_quantiles=True)"

    def __call__(self, actions) -> np.ndarray:
        x = np.asarray(actions.float().cpu().numpy() if hasattr(actions, "cpu") else actions, dtype=np.float32)
        dim = self.q01.shape[-1]
        head = (x[..., :dim] + 1.0) / 2.0 * (self.q99 - self.q01 + QUANTILE_EPS) + self.q01
        return np.concatenate([head, x[..., dim:]], axis=-1)

    def settings(self) -> dict[str, Any]:
        return {"statistics": self.source, "dims": int(self.q01.shape[-1])}


@dataclass(frozen=True)
class LeRobotPostprocessor(Step):
    """The checkpoint's saved LeRobot postprocessor pipeline (numpy, float32)."""

    pipeline: object
    source: str
    name: ClassVar[str] = "lerobot_postprocessor"
    how: ClassVar[str] = "the checkpoint's PolicyProcessorPipeline (its unnormaliser), as LeRobot's evaluation runs it"

    def __call__(self, actions) -> np.ndarray:
        return np.asarray(self.pipeline(actions.cpu()).float().numpy(), dtype=np.float32)

    def settings(self) -> dict[str, Any]:
        return {"pipeline": self.source}


@dataclass(frozen=True)
class KeepDims(Step):
    dims: int
    name: ClassVar[str] = "keep_dims"
    how: ClassVar[str] = "x[..., :dims]: the robot's action dims, as openpi's LiberoOutputs and LeRobot's LIBERO env"

    def __call__(self, actions):
        return actions[..., :self.dims]

    def settings(self) -> dict[str, Any]:
        return {"dims": self.dims}
