"""How faithfully a rebuilt scene re-renders a demo: its stored observation images against renders of its states."""

from __future__ import annotations

import numpy as np

from premover_data.sim.render import CAMERA_NAMES, CameraRenderer
from premover_data.transforms.steps import RobosuiteFrame


def fidelity(renderers: dict, demo, scene, frames: int) -> dict[str, float]:
    """Mean absolute difference (0-255) per view between `frames` stored observations, spread over the demo, and
    re-renders: `states[k + obs_offset]` renders `obs[k]` (offset 1, or 0 in no-noops files). `renderers` keeps one
    renderer per image shape between calls (the caller closes them).

    Measured on synthesized demos: agentview 0.29 to 1.51 for a correctly rebuilt scene, about 5 with one fixture
    moved by 5 cm, 17 with it moved by 30 cm. robosuite renders right after `mj_step`, whose body poses are a
    physics substep older than the stored state, so moving links differ by a pixel or two; the wrist camera moves
    with the arm (up to about 4.4 on a correct scene), so only the fixed agentview camera is judged."""
    last = demo.num_steps - 1 - demo.obs_offset  # the last obs whose state is stored
    if not demo.images or frames <= 0 or last < 0:
        return {}
    ks = sorted(set(np.linspace(0, last, num=min(frames, last + 1)).round().astype(int).tolist()))
    out = {}
    for view, stored in demo.images.items():
        shape = stored.shape[1:3]
        renderer = renderers.get(shape)
        if renderer is None:
            renderer = renderers[shape] = CameraRenderer(scene.model, *shape)
        diffs = []
        for k in ks:
            scene.set_state(demo.states[k + demo.obs_offset])
            image = RobosuiteFrame()(renderer.rgb(scene.data, CAMERA_NAMES[view]))
            diffs.append(np.abs(image.astype(np.int16) - stored[k]).mean())
        out[view] = round(float(np.mean(diffs)), 4)
    return out
