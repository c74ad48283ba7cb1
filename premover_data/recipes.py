"""The paper's two recipes for the heads' training data, a choice on every stage they differ in (`--recipe`).

`v1`, the default: the first version's (premover-paper.tex), what premover-data made before the choice existed,
byte for byte (a v1 output records no recipe: `parameters.param(added=True)`). `v2`: the revision's (arXiv
2605.12160, Appendix A). What v2 changes, stage by stage, as far as it is built:

- replay: every scene instance's patch coverage per view (objects and fixtures, `scene_instances` order, their
  categories in `scene_categories`), the destination instance of the BDDL goal, the demo's first positive
  gripper-close step and each frame's phase: the target (the manipulated object) through that step and the
  `V2_FRAMES_AFTER_GRASP` steps after it, the destination after (schema FRAMES_V2).

The rules live here, once; the regions a loss supervises are built from the stored columns by the readers
(artifacts/frames.py), never re-derived by a loss.
"""

from __future__ import annotations

from enum import StrEnum

import numpy as np

from premover_data.paper import V2_FRAMES_AFTER_GRASP


class Recipe(StrEnum):
    """A recipe answers what its stages ask of it; nothing outside this class tests which one it is."""

    v1 = "v1"  # the first paper's: target-union masks at coverage >= 0.25, four prefixes per frame, one layer
    v2 = "v2"  # the revision's: phase-following regions, every object's coverage, prefixes around the cutoff

    @property
    def regions(self) -> bool:
        """The frames carry every scene instance's coverage and each frame's phase (replay: schema FRAMES_V2), and
        the prefixes sample at most 16 frames a demo, 8 prefixes each around the cutoff, reading the destination."""
        return self is Recipe.v2

    @property
    def mixes_layers(self) -> bool:
        """The heads mix several layers' states: cache-hidden stores them (`--layers`), the rollout reads every
        layer, evaluate draws the cutoff curve (Figure 5); v1's heads read one layer (`--layer`)."""
        return self is Recipe.v2

    @property
    def recorded(self) -> str | None:
        """How an output names it: v1, the default, by absence (its outputs keep the bytes they had before the
        choice existed)."""
        return None if self is Recipe.v1 else self.value

    def frames_schema(self):
        from premover_data.schema import FRAMES, FRAMES_V2

        return FRAMES_V2 if self.regions else FRAMES

    def prefixes_schema(self, heard: bool):
        """`heard`: prefixes drawn from a recogniser's hypotheses (`prefixes --hypotheses`)."""
        from premover_data.schema import PREFIXES, PREFIXES_HEARD, PREFIXES_V2, PREFIXES_V2_HEARD

        return {(False, False): PREFIXES, (False, True): PREFIXES_HEARD, (True, False): PREFIXES_V2,
                (True, True): PREFIXES_V2_HEARD}[self.regions, heard]


TARGET, DESTINATION = "target", "destination"  # a frame's phase: whose region is supervised


def check_recipe(recipe: Recipe, stage: str, *inputs) -> None:
    """Recipe v2 reads what only v2's stages write (every instance's coverage, the phases, prefixes around the
    cutoff): a v1 input folder under v2 is one line naming it (`inputs`: opened readers, artifacts/base.py)."""
    from premover_data.errors import ConfigError

    for folder in inputs:
        if recipe == Recipe.v2 and folder.recipe != Recipe.v2:
            raise ConfigError(f"{folder.folder}: a {folder.stage} output of recipe v1, but {stage} --recipe v2 "
                              f"needs recipe v2's: re-run {folder.stage} with --recipe v2")


def grasp_step(actions: np.ndarray) -> int | None:
    """The first step whose recorded gripper command closes (LIBERO's and VLA-Arena's last action dim: -1 opens,
    +1 closes), None when the gripper never closes."""
    closing = np.flatnonzero(np.asarray(actions)[:, -1] > 0)
    return int(closing[0]) if closing.size else None


def frame_phase(step: int, grasp: int | None, destination: str | None) -> str:
    """The phase of the frame showing `states[step]`: the target through the grasp and the frames after it, the
    destination after; a demo whose gripper never closes, or a task with no destination, stays on the target."""
    if grasp is None or destination is None or step <= grasp + V2_FRAMES_AFTER_GRASP:
        return TARGET
    return DESTINATION
