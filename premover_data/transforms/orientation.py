"""The image orientation the policy sees, one definition for replay, cache-hidden and the rollout.

MuJoCo's `Renderer` returns top-down images. robosuite's observations are bottom-up (OpenGL rows), and the pi0.5
LIBERO policies are fed `obs[::-1, ::-1]`: robosuite's image rotated by 180 degrees, which is the top-down image
mirrored left-right. Masks get exactly the same transform as the pixels they label (steps.py: `Orient`).
"""

from __future__ import annotations

from enum import StrEnum


class Orientation(StrEnum):
    policy = "policy"  # what pi0.5's LIBERO policies see: robosuite's obs rotated 180 degrees
    upright = "upright"  # MuJoCo's own top-down image
    robosuite = "robosuite"  # robosuite's bottom-up observation, as LIBERO's HDF5 files store it
