"""The robot state the pi0.5 LIBERO policies are prompted with, from a MuJoCo state: robosuite's proprioception
observables read as robosuite reads them, then the rollout's own `RobotState` step (transforms/steps.py)."""

from __future__ import annotations

import numpy as np

from premover_data.errors import SceneError
from premover_data.sim.scene import mujoco
from premover_data.transforms.steps import RobotState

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


class PolicyState:
    """Indices resolved once per model; `__call__` reads the 8-d state from data."""

    def __init__(self, model: mujoco.MjModel):
        self.site = model.site(first_named(model, mujoco.mjtObj.mjOBJ_SITE, EEF_SITES)).id
        self.body = model.body(first_named(model, mujoco.mjtObj.mjOBJ_BODY, [EEF_BODY])).id
        first = first_named(model, mujoco.mjtObj.mjOBJ_JOINT, [pair[0] for pair in FINGER_JOINTS])
        fingers = next(pair for pair in FINGER_JOINTS if pair[0] == first)
        self.fingers = [model.jnt_qposadr[model.joint(name).id] for name in fingers]

    def proprioception(self, data: mujoco.MjData) -> dict[str, np.ndarray]:
        """robosuite's robot0_eef_pos, robot0_eef_quat (xyzw) and robot0_gripper_qpos of the state in `data`."""
        wxyz = data.xquat[self.body]
        return {"robot0_eef_pos": data.site_xpos[self.site],
                "robot0_eef_quat": np.array([wxyz[1], wxyz[2], wxyz[3], wxyz[0]]),
                "robot0_gripper_qpos": data.qpos[self.fingers]}

    def __call__(self, data: mujoco.MjData) -> np.ndarray:
        return RobotState()(self.proprioception(data))
