"""The image orientation the policy sees, one definition for replay, cache-hidden and the rollout.

MuJoCo's `Renderer` returns top-down images. robosuite's observations are bottom-up (OpenGL rows), and the pi0.5
LIBERO policies are fed `obs[::-1, ::-1]`: robosuite's image rotated by 180 degrees, which is the top-down image
mirrored left-right. Masks get exactly the same transform as the pixels they label.
"""

from __future__ import annotations

from enum import StrEnum


class Orientation(StrEnum):
    policy = "policy"  # what pi0.5's LIBERO policies see: robosuite's obs rotated 180 degrees
    upright = "upright"  # MuJoCo's own top-down image
    robosuite = "robosuite"  # robosuite's bottom-up observation, as LIBERO's HDF5 files store it


# Top-down Renderer image -> the orientation named.
ORIENTATIONS = {
    Orientation.policy: lambda img: img[:, ::-1],
    Orientation.upright: lambda img: img,
    Orientation.robosuite: lambda img: img[::-1],
}


def policy_image_from_robosuite(obs_image):
    """A robosuite observation image (bottom-up) as the policy sees it: `obs[::-1, ::-1]`, openpi's LIBERO client."""
    return obs_image[::-1, ::-1]
