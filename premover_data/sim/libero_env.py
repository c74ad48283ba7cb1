"""LIBERO's own environment (robosuite 1.4.0), used to synthesize demos, as the reference replay path and for the
rollout."""

from __future__ import annotations

import contextlib
import io
import sys
import types
from pathlib import Path

from premover_data.executors.stopping import hold_stops_in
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
        from libero.libero.envs.env_wrapper import ControlEnv

        hold_stops_in(ControlEnv.reset)  # its `finally: continue` swallows any exception (executors/stopping.py)
        env = OffScreenRenderEnv(bddl_file_name=str(bddl_file), camera_heights=camera_size,
                                 camera_widths=camera_size, camera_segmentations=segmentation, **env_kwargs)
    return env


class RolloutEnv:
    """LIBERO's OffScreenRenderEnv behind the calls a rollout makes, as `sim/remote.py`'s RemoteEnv puts VLA-Arena's
    (sim/rollout_calls.py): every reset draws as the first one does, and `step(action, render=False)` renders no
    camera."""

    def __init__(self, bddl_file: str | Path, camera_size: int = 256, **env_kwargs):
        from premover_data.sim.rollout_calls import construction_samplers

        self.env = make_env(bddl_file, camera_size, **env_kwargs)
        self.samplers = construction_samplers(self.env)

    def seed(self, seed: int) -> None:
        self.env.seed(seed)

    def reset(self) -> dict:
        from premover_data.sim.rollout_calls import first_reset

        return first_reset(self.env, self.samplers)

    def set_init_state(self, state) -> dict:
        return self.env.set_init_state(state)

    def step(self, action, render: bool = True):
        from premover_data.sim.rollout_calls import step

        return step(self.env, action, render)

    def close(self) -> None:
        self.env.close()
