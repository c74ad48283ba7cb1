"""The robot state the pi0.5 LIBERO policies are prompted with, computed from a MuJoCo state as robosuite does."""

from __future__ import annotations

import math

import numpy as np

from premover_data.sim.scene import mujoco

EEF_SITE = "gripper0_grip_site"  # robosuite's robot0_eef_pos
EEF_BODY = "robot0_right_hand"  # robosuite's robot0_eef_quat is this body's orientation
FINGER_JOINTS = ("gripper0_finger_joint1", "gripper0_finger_joint2")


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
        self.site = model.site(EEF_SITE).id
        self.body = model.body(EEF_BODY).id
        self.fingers = [model.jnt_qposadr[model.joint(name).id] for name in FINGER_JOINTS]

    def __call__(self, data: mujoco.MjData) -> np.ndarray:
        wxyz = data.xquat[self.body]
        xyzw = np.array([wxyz[1], wxyz[2], wxyz[3], wxyz[0]])
        return np.concatenate([data.site_xpos[self.site], quat2axisangle(xyzw),
                               data.qpos[self.fingers]]).astype(np.float32)
