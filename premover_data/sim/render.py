"""Offscreen RGB and segmentation of a scene's cameras (top-down images; `transforms.orientation` turns them into what
the policy sees)."""

from __future__ import annotations

import numpy as np

from premover_data.sim.scene import mujoco
from premover_data.sim.segmentation import hide_transparent_geoms

HIDDEN_GROUP = 5

# robosuite's camera names in LIBERO scenes, by the short view names used in outputs.
CAMERA_NAMES = {"agentview": "agentview", "eye_in_hand": "robot0_eye_in_hand"}


def render_option() -> mujoco.MjvOption:
    """robosuite's visual options: collision geoms (group 0) hidden, visual geoms shown; no sites; the hidden
    group off."""
    option = mujoco.MjvOption()
    option.geomgroup[0] = 0
    option.geomgroup[1] = 1
    option.geomgroup[HIDDEN_GROUP] = 0
    option.sitegroup[:] = 0
    return option


class CameraRenderer:
    """RGB and segmentation of named cameras at one size, sharing one scene update per camera."""

    def __init__(self, model: mujoco.MjModel, height: int, width: int | None = None):
        width = width or height
        hide_transparent_geoms(model, HIDDEN_GROUP)
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, height)
        self.shape = (height, width)
        self.renderer = mujoco.Renderer(model, height, width)
        self.option = render_option()

    def rgb(self, data: mujoco.MjData, camera: str) -> np.ndarray:
        self.renderer.update_scene(data, camera=camera, scene_option=self.option)
        return self.renderer.render()

    def rgb_and_segmentation(self, data: mujoco.MjData, camera: str) -> tuple[np.ndarray, np.ndarray]:
        """Top-down (H, W, 3) uint8 RGB and (H, W, 2) [object id, object type] of one camera."""
        self.renderer.update_scene(data, camera=camera, scene_option=self.option)
        rgb = self.renderer.render()
        self.renderer.enable_segmentation_rendering()
        try:
            seg = self.renderer.render()
        finally:
            self.renderer.disable_segmentation_rendering()
        return rgb, seg

    def close(self) -> None:
        self.renderer.close()
