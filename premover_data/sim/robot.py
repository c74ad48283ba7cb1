"""The robot state the pi0.5 LIBERO policies are prompted with, computed from a MuJoCo state as robosuite does."""

from __future__ import annotations

import math

import numpy as np

from premover_data.errors import SceneError
from premover_data.sim.scene import mujoco

# The robot's parts by robosuite generation: 1.4 (LIBERO's files) names the gripper `gripper0_*`, 1.5 (VLA-Arena's
# files) `gripper0_right_*`; the arm's hand is `robot0_right_hand` in both.
EEF_SITES = ("gripper0_grip_site", "gripper0_right_grip_site")  # robosuite's robot0_eef_pos
EEF_BODY = "robot0_right_hand"  # robosuite's robot0_eef_quat is this body's orientation
FINGER_JOINTS = (("gripper0_finger_joint1", "gripper0_finger_joint2"),  # robosuite's robot0_gripper_qpos
                 ("gripper0_right_finger_joint1", "gripper0_right_finger_joint2"))


def first_named(model: mujoco.MjModel, kind: mujoco.mjtObj, names) -> str:
    """The first of `names` that the model has, of either generation."""
    for name in names:
        if mujoco.mj_name2id(model, kind, name) >= 0:
            return name
    raise SceneError(f"the model has none of {', '.join(names)}: not a robosuite 1.4 or 1.5 Panda scene")


def quat2axisangle(quat_xyzw: np.ndarray) -> np.ndarray:
    """robosuite's transform_utils.quat2axisangle."""
    w = min(max(float(quat_xyzw[3]), -1.0), 1.0)
    den = math.sqrt(1.0 - w * w)
    if math.isclose(den, 0.0):
        return np.zeros(3)
    return quat_xyzw[:3] * 2.0 * math.acos(w) / den


class PolicyState:
    """Indices resolved once per model; `__call__` reads the 8-d state from data."""

    def __init__(self, model: mujoco.MjModel):
        self.site = model.site(first_named(model, mujoco.mjtObj.mjOBJ_SITE, EEF_SITES)).id
        self.body = model.body(first_named(model, mujoco.mjtObj.mjOBJ_BODY, [EEF_BODY])).id
        first = first_named(model, mujoco.mjtObj.mjOBJ_JOINT, [pair[0] for pair in FINGER_JOINTS])
        fingers = next(pair for pair in FINGER_JOINTS if pair[0] == first)
        self.fingers = [model.jnt_qposadr[model.joint(name).id] for name in fingers]

    def __call__(self, data: mujoco.MjData) -> np.ndarray:
        wxyz = data.xquat[self.body]
        xyzw = np.array([wxyz[1], wxyz[2], wxyz[3], wxyz[0]])
        return np.concatenate([data.site_xpos[self.site], quat2axisangle(xyzw),
                               data.qpos[self.fingers]]).astype(np.float32)
