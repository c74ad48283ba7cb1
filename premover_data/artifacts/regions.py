"""Recipe v2's supervision, built here once from the frames' and the prefixes' columns (arXiv 2605.12160, A.2),
so that a loss never re-derives it: the focus loss's mask and the region-contrastive loss's regions and weights.

A region is over `views`' patches, concatenated in VIEWS order (the cache's image tokens). A frame's phase says
whose region it supervises (recipes.py: the manipulated object, then the destination); a prefix says what it has
identified (`target_identified`, `destination_identified`) and the status of every other scene instance
(`object_status`, language/referents.py).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from premover_data.artifacts.frames import instance_region
from premover_data.paper import V2_NEGATIVE_WEIGHTS
from premover_data.recipes import TARGET
from premover_data.schema import PATCHES, VIEWS


def _region(frame: dict, instance: str | None, views) -> np.ndarray:
    return np.concatenate([instance_region(frame, view, instance) for view in views])


def supervision_mask(frame: dict, prefix: dict, views: tuple[str, ...] = VIEWS) -> np.ndarray:
    """The focus loss's target: the phase's region where the prefix has identified it, else all-zero (such frames
    stay in training)."""
    target = frame["phase"] == TARGET
    if not (prefix["target_identified"] if target else prefix["destination_identified"]):
        return np.zeros(PATCHES * len(views), dtype=bool)
    return _region(frame, frame["manipulated"] if target else frame["destination"], views)


@dataclass
class Regions:
    """The region-contrastive loss's regions of one (frame, prefix): a positive region, and negative regions with
    their weights and instances."""

    positive: np.ndarray
    negatives: list[np.ndarray] = field(default_factory=list)
    weights: list[float] = field(default_factory=list)
    instances: list[str] = field(default_factory=list)

    @property
    def empty(self) -> bool:
        """Zero loss: no positive region, or no negative one left."""
        return not self.positive.any() or not self.negatives


def contrastive_regions(frame: dict, prefix: dict, views: tuple[str, ...] = VIEWS) -> Regions:
    """The positive region is the union of the target's and the destination's regions that the prefix has
    identified; every other visible object is a negative region (its patches of nonzero coverage), dropped when
    more than half of them overlap the positive one, weighted by its status (excluded 4, unnamed 2, named 1)."""
    positive = np.zeros(PATCHES * len(views), dtype=bool)
    if prefix["target_identified"]:
        positive |= _region(frame, frame["manipulated"], views)
    if prefix["destination_identified"]:
        positive |= _region(frame, frame["destination"], views)
    out = Regions(positive)
    for i, (instance, status) in enumerate(zip(frame["scene_instances"], prefix["object_status"])):
        if status not in V2_NEGATIVE_WEIGHTS:
            continue  # the target, the destination, a surface
        region = np.concatenate([np.asarray(frame[f"{view}_instance_coverage"][i], np.float32) > 0 for view in views])
        if region.any() and 2 * (region & positive).sum() <= region.sum():
            out.negatives.append(region)
            out.weights.append(V2_NEGATIVE_WEIGHTS[status])
            out.instances.append(instance)
    return out
