"""Which of the replayed views feeds which of a checkpoint's image slots, by the slot's name.

A checkpoint's `input_features` list its image slots in the order the policy embeds them. Names differ by who
trained it: LeRobot's LIBERO env and datasets use `observation.images.image` / `image2` (or `wrist_image`),
openpi-converted checkpoints `base_0_rgb` / `left_wrist_0_rgb` / `right_wrist_0_rgb` (the last an empty slot on
single-arm robots). A slot with no view is fed as LeRobot feeds a missing camera: a -1 image with a zero mask,
after the present ones (`PI05Policy._preprocess_images`).
"""

from __future__ import annotations

from premover_data.errors import ConfigError
from premover_data.schema import VIEWS

SLOT_NAMES = {
    "agentview": ("image", "image1", "agentview", "agentview_image", "agentview_rgb", "base_0_rgb", "front",
                  "main"),
    "eye_in_hand": ("image2", "wrist_image", "wrist", "eye_in_hand", "eye_in_hand_image",
                    "robot0_eye_in_hand_image", "eye_in_hand_rgb", "left_wrist_0_rgb"),
}
EMPTY_SLOTS = ("right_wrist_0_rgb",)  # and LeRobot's `empty_camera_<i>` slots


def slot_view(feature: str) -> str | None:
    """The view a slot named `feature` takes, None for a known empty slot; ConfigError for an unknown name."""
    name = feature.removeprefix("observation.images.").removeprefix("observation.image.")
    for view, names in SLOT_NAMES.items():
        if name in names:
            return view
    if name in EMPTY_SLOTS or name.startswith("empty_camera"):
        return None
    known = ", ".join(n for names in SLOT_NAMES.values() for n in names)
    raise ConfigError(f"checkpoint image slot {feature!r} is not a known camera name (known: {known}; empty: "
                      f"{', '.join(EMPTY_SLOTS)}, empty_camera_<i>)")


def camera_slots(image_features) -> tuple[str | None, ...]:
    """Per image slot, in the checkpoint's order, the view it takes (None: fed as a missing camera)."""
    slots = tuple(slot_view(f) for f in image_features)
    taken = [v for v in slots if v is not None]
    if not taken:
        raise ConfigError(f"none of the checkpoint's image slots ({', '.join(image_features) or 'none'}) takes "
                          f"one of the views {', '.join(VIEWS)}")
    if len(taken) != len(set(taken)):
        raise ConfigError(f"two of the checkpoint's image slots ({', '.join(image_features)}) take the same view")
    return slots


def views_of(slots: tuple[str | None, ...]) -> tuple[str, ...]:
    """The views the checkpoint takes, in VIEWS order (the order of the cache's image tokens and masks)."""
    return tuple(v for v in VIEWS if v in slots)
