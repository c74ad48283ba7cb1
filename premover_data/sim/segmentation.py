"""Instance masks from MuJoCo's segmentation pass, and their pooling onto the backbone's patch grid.

The pass gives (object id, object type) per pixel. Only geom pixels count (sites show up too). A geom maps to its
body's root body (`<bddl name>_main` for LIBERO objects and fixtures), hence to a BDDL instance name, through one
lookup table built per model, so a mask is one numpy indexing operation (robosuite maps pixel by pixel in Python).
"""

from __future__ import annotations

import numpy as np

from premover_data.sim.scene import mujoco

BACKGROUND = -1
GEOM = int(mujoco.mjtObj.mjOBJ_GEOM)  # a plain int: comparing an array with the enum falls back to Python objects


def root_body_instance(model: mujoco.MjModel, body: int) -> str | None:
    """The instance a body belongs to: its top-level body's name without `_main`; None for the world."""
    while model.body_parentid[body] != 0:
        body = model.body_parentid[body]
    if body == 0:
        return None
    name = model.body(body).name
    return name.removesuffix("_main").removesuffix("_base")


def geom_instance_lookup(model: mujoco.MjModel, instances: list[str]) -> np.ndarray:
    """(ngeom,) index into `instances` of each geom's instance, BACKGROUND for the rest."""
    index = {name: i for i, name in enumerate(instances)}
    lookup = np.full(model.ngeom, BACKGROUND, dtype=np.int32)
    for geom in range(model.ngeom):
        inst = root_body_instance(model, int(model.geom_bodyid[geom]))
        if inst in index:
            lookup[geom] = index[inst]
    return lookup


def instance_map(segmentation: np.ndarray, lookup: np.ndarray) -> np.ndarray:
    """(H, W) instance index per pixel from a (H, W, 2) [object id, object type] segmentation image."""
    objid, objtype = segmentation[..., 0], segmentation[..., 1]
    is_geom = (objtype == GEOM) & (objid >= 0)
    return np.where(is_geom, lookup[np.clip(objid, 0, len(lookup) - 1)], BACKGROUND)


def patch_coverage(mask: np.ndarray, grid: int = 16) -> np.ndarray:
    """(grid*grid,) fraction of each patch covered by a (H, W) boolean mask, row-major. H and W must be multiples
    of `grid`: at 256 px each 16x16 block is exactly one 14x14 patch of the policy's 224 px image."""
    h, w = mask.shape
    if h % grid or w % grid:
        raise ValueError(f"mask {h}x{w} does not tile a {grid}x{grid} grid")
    blocks = mask.reshape(grid, h // grid, grid, w // grid)
    return blocks.mean(axis=(1, 3), dtype=np.float64).reshape(-1)


def hide_transparent_geoms(model: mujoco.MjModel, group: int = 5) -> int:
    """Move fully transparent geoms (alpha 0, own or material) into a group the renderer does not draw: invisible in
    RGB anyway, they would otherwise cover pixels in the segmentation pass. Returns how many were moved."""
    alpha = model.geom_rgba[:, 3].copy()
    has_mat = model.geom_matid >= 0
    alpha[has_mat] = np.minimum(alpha[has_mat], model.mat_rgba[model.geom_matid[has_mat], 3])
    hidden = alpha == 0
    model.geom_group[hidden] = group
    return int(hidden.sum())
