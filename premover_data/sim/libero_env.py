"""LIBERO's own environment (robosuite 1.4.0), used to synthesize demos and as the reference replay path."""

from __future__ import annotations

import contextlib
import io
import sys
import types
from pathlib import Path

from premover_data.sim.gl import configure_offscreen_gl

configure_offscreen_gl()


def quiet_robosuite() -> None:
    """robosuite warns at every import that it has no private macro file; an empty one keeps its defaults."""
    sys.modules.setdefault("robosuite.macros_private", types.ModuleType("robosuite.macros_private"))


quiet_robosuite()


def make_env(bddl_file: str | Path, camera_size: int = 128, segmentation: str | None = None, **env_kwargs):
    """LIBERO's OffScreenRenderEnv for a BDDL file, with both cameras at `camera_size` px; `env_kwargs` go to its
    constructor (robosuite's `horizon`, say)."""
    with contextlib.redirect_stdout(io.StringIO()):
        from libero.libero.envs import OffScreenRenderEnv

        env = OffScreenRenderEnv(bddl_file_name=str(bddl_file), camera_heights=camera_size,
                                 camera_widths=camera_size, camera_segmentations=segmentation, **env_kwargs)
    return env
