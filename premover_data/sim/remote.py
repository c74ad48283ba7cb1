"""A simulator in another process and virtual environment, behind the few calls a rollout makes of LIBERO's
OffScreenRenderEnv (seed, reset, set_init_state, step, close), as `sim/libero_env.py`'s RolloutEnv puts LIBERO's, so
`rollout/episode.py` runs the same loop on either. VLA-Arena's environment runs this way (`sim/arena_server.py`,
robosuite 1.5.1 in the environment `premover-data setup-arena` makes: sim/arena_setup.py)."""

from __future__ import annotations

import os
import subprocess
import tempfile
from pathlib import Path

from premover_data.errors import last_line
from premover_data.sim import arena_server
from premover_data.sim.arena_setup import arena_python
from premover_data.sim.gl import configure_offscreen_gl


class SimulatorError(RuntimeError):
    """The simulator process raised (the message is its one line) or died."""


class RemoteEnv:
    """VLA-Arena's OffScreenRenderEnv for a BDDL file, both cameras at `camera_size` px, in its own process;
    `env_kwargs` go to its constructor (robosuite's `horizon`, say)."""

    def __init__(self, bddl_file: str | Path, camera_size: int = 256, **env_kwargs):
        configure_offscreen_gl()
        self.log = tempfile.TemporaryFile()  # robosuite's chatter; its last line explains a crash
        self.process = subprocess.Popen([str(arena_python()), arena_server.__file__, "--parent", str(os.getpid())],
                                        stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=self.log)
        self.call("make", bddl=str(bddl_file), camera_size=camera_size, env_kwargs=env_kwargs)

    def call(self, op: str, **fields):
        try:
            arena_server.send(self.process.stdin, {"op": op, **fields})
            reply = arena_server.receive(self.process.stdout)
        except (BrokenPipeError, OSError):
            reply = None
        if reply is None:
            self.log.seek(0)
            raise SimulatorError(f"the VLA-Arena simulator process exited (code {self.process.wait()}) during "
                                 f"{op}: {last_line(self.log.read().decode(errors='replace'))}")
        if "error" in reply:
            raise SimulatorError(reply["error"])
        return reply

    def seed(self, seed: int) -> None:
        self.call("seed", seed=int(seed))

    def reset(self) -> dict:
        return self.call("reset")["obs"]

    def set_init_state(self, state) -> dict:
        import numpy as np

        return self.call("set_init_state", state=np.asarray(state, dtype=np.float64))["obs"]

    def step(self, action, render: bool = True) -> tuple[dict, float, bool, dict]:
        """With `render` False no camera renders and the observation has no picture (sim/rollout_calls.py)."""
        reply = self.call("step", action=[float(a) for a in action], render=bool(render))
        return reply["obs"], reply["reward"], reply["done"], {}

    def close(self) -> None:
        if self.process.poll() is None:
            try:
                self.call("close")
            except SimulatorError:
                pass
            try:
                self.process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.process.kill()
        for stream in (self.process.stdin, self.process.stdout, self.log):
            stream.close()

    def __del__(self):
        if getattr(self, "process", None) is not None and self.process.poll() is None:
            self.process.kill()


