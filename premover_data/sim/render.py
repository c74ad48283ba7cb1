"""Offscreen RGB and segmentation of a scene's cameras, and the image orientation the policy sees.

MuJoCo's `Renderer` returns top-down images. robosuite's observations are bottom-up (OpenGL rows), and the pi0.5
LIBERO policies are fed `obs[::-1, ::-1]`: robosuite's image rotated by 180 degrees, which is the top-down image
mirrored left-right. Masks get exactly the same transform as the pixels they label.
"""

from __future__ import annotations

import numpy as np

from premover_data.sim.scene import mujoco
from premover_data.sim.segmentation import hide_transparent_geoms

HIDDEN_GROUP = 5

# Top-down Renderer image -> the orientation named.
ORIENTATIONS = {
    "policy": lambda img: img[:, ::-1],  # what pi0.5's LIBERO policies see: robosuite's obs rotated 180 degrees
    "upright": lambda img: img,  # MuJoCo's own top-down image
    "robosuite": lambda img: img[::-1],  # robosuite's bottom-up observation, as LIBERO's HDF5 files store it
}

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
