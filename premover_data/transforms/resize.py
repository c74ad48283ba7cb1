"""The 256 -> 224 resize of the image the policy sees, as each prompt format's training pipeline resizes it; one
definition for replay and the rollout.

openpi: its LIBERO client sends `image_tools.resize_with_pad(img, 224, 224)`, PIL's bilinear filter, which
antialiases when it shrinks (its support widens with the scale). lerobot: LeRobot's pi05 resizes inside the model
with `resize_with_pad_torch`, torch's bilinear `F.interpolate` (half-pixel centres, no antialiasing), on floats;
cv2's INTER_LINEAR is the same interpolation in fixed point, so the stored uint8 image is within one level of it.
Square images only (the cameras render square): neither pads.
"""

from __future__ import annotations

from enum import StrEnum

import numpy as np


class Resize(StrEnum):
    openpi = "openpi"  # PIL bilinear with antialiasing (openpi_client.image_tools.resize_with_pad)
    lerobot = "lerobot"  # bilinear without antialiasing (LeRobot's resize_with_pad_torch)


DESCRIPTIONS = {
    Resize.openpi: "PIL Image.resize BILINEAR (antialiased), as openpi_client.image_tools.resize_with_pad",
    Resize.lerobot: "cv2.INTER_LINEAR (bilinear, half-pixel centres, no antialiasing), as LeRobot's "
                    "resize_with_pad_torch, within one uint8 level",
}


def resize(rgb: np.ndarray, size: int, method: Resize) -> np.ndarray:
    """(H, W, 3) uint8 -> (size, size, 3) uint8."""
    if rgb.shape[0] == size and rgb.shape[1] == size:
        return rgb
    if rgb.shape[0] != rgb.shape[1]:
        raise ValueError(f"resize expects a square image, not {rgb.shape[1]}x{rgb.shape[0]}")
    if method == Resize.openpi:
        from PIL import Image

        return np.asarray(Image.fromarray(rgb).resize((size, size), resample=Image.BILINEAR))
    import cv2

    return cv2.resize(rgb, (size, size), interpolation=cv2.INTER_LINEAR)
