"""LIBERO's own environment (robosuite 1.4.0), used to synthesize demos and as the reference replay path."""

from __future__ import annotations

import contextlib
import io
import logging
from pathlib import Path

from premover_data.sim.gl import configure_offscreen_gl

configure_offscreen_gl()


def quiet_robosuite() -> None:
    logging.getLogger("robosuite").setLevel(logging.ERROR)
    for handler in logging.getLogger("robosuite").handlers:
        handler.setLevel(logging.ERROR)


def make_env(bddl_file: str | Path, camera_size: int = 128, segmentation: str | None = None):
    """LIBERO's OffScreenRenderEnv for a BDDL file, with both cameras at `camera_size` px."""
    quiet_robosuite()
    with contextlib.redirect_stdout(io.StringIO()):
        from libero.libero.envs import OffScreenRenderEnv

        env = OffScreenRenderEnv(bddl_file_name=str(bddl_file), camera_heights=camera_size,
                                 camera_widths=camera_size, camera_segmentations=segmentation)
    return env
