"""Offscreen GL selection, before MuJoCo or robosuite is imported."""

from __future__ import annotations

import os


def configure_offscreen_gl() -> str:
    """Use EGL unless the user chose a backend (MUJOCO_GL=osmesa also works on a CPU machine, at the same speed)."""
    backend = os.environ.setdefault("MUJOCO_GL", "egl")
    os.environ.setdefault("PYOPENGL_PLATFORM", backend)
    return backend
