"""VLA-Arena's simulator (robosuite 1.5.1) in its own process and venv (`premover-data setup-arena`):
the remote environment against LIBERO's own on a LIBERO task both can build, a rollout through it, and its
failures as one line each."""

import numpy as np
import pytest

from premover_data.errors import ConfigError
from premover_data.sim.arena_setup import PYTHON_ENV, arena_python
from premover_data.sim.remote import RemoteEnv, SimulatorError

try:
    arena_python()
    HAVE_ARENA = True
except ConfigError:  # no venv at the path: anything else is a failure, not a skip
    HAVE_ARENA = False
needs_arena = pytest.mark.skipif(not HAVE_ARENA, reason="no VLA-Arena environment: run premover-data setup-arena")

HOLD = [0.0] * 6 + [-1.0]


def libero_task():
    from premover_data.sources import libero

    task = libero.suite_tasks("libero_spatial")[0]
    return libero.bddl_path("libero_spatial", task), libero.init_states("libero_spatial", task)[15]


@needs_arena
@pytest.mark.slow
def test_vla_arenas_simulator_shows_what_liberos_shows_on_a_libero_task():
    """Two robosuite generations, two codebases (LIBERO's and VLA-Arena's): the same state and actions give the
    same robot pose and, up to renderer details, the same pictures."""
    from premover_data.sim.libero_env import make_env

    bddl, init = libero_task()
    actions = [HOLD] * 5 + [[0.3, -0.2, 0.1, 0.0, 0.0, 0.0, -1.0]] * 10
    observed = []
    for env in (RemoteEnv(bddl, camera_size=128), make_env(bddl, camera_size=128)):
        env.seed(7)
        env.reset()
        start = env.set_init_state(init)
        for action in actions:
            obs, _, done, _ = env.step(action)
        env.close()
        observed.append((start, obs))
    (arena_start, arena), (libero_start, libero) = observed
    for key in arena:
        assert arena[key].shape == np.asarray(libero[key]).shape and arena[key].dtype == np.asarray(libero[key]).dtype
    cameras = ("agentview_image", "robot0_eye_in_hand_image")

    def diff(a, b):
        return np.abs(a.astype(int) - b.astype(int)).mean()

    # the initial state renders to the same pixels (measured: identical)
    assert all(diff(arena_start[c], libero_start[c]) < 0.05 for c in cameras)
    # after 10 moving steps the two controllers differ by about a millimetre (measured 1.0 mm; the arm moved
    # 35 mm), which the wrist camera sees most (measured 0.37 and 4.6 levels; upside down: 54 and 73)
    moved = np.linalg.norm(libero["robot0_eef_pos"] - libero_start["robot0_eef_pos"])
    assert moved > 0.02
    assert np.abs(arena["robot0_eef_pos"] - libero["robot0_eef_pos"]).max() < 2.5e-3
    assert diff(arena[cameras[0]], libero[cameras[0]]) < 1.5 and diff(arena[cameras[1]], libero[cameras[1]]) < 10
    assert all(diff(arena[c][::-1], libero[c]) > 30 for c in cameras)


@needs_arena
def test_a_dead_simulator_is_one_line_naming_the_request():
    bddl, _ = libero_task()
    env = RemoteEnv(bddl, camera_size=64)
    env.process.kill()
    with pytest.raises(SimulatorError, match=r"^the VLA-Arena simulator process exited \(code -9\) during step"):
        env.step(HOLD)
    env.close()


def test_no_vla_arena_environment_is_one_line(monkeypatch, tmp_path):
    from premover_data.errors import ConfigError

    monkeypatch.setenv(PYTHON_ENV, str(tmp_path / "nowhere" / "python"))
    with pytest.raises(ConfigError, match=r"^no VLA-Arena environment \(\$PREMOVER_VLA_ARENA_PYTHON names "
                                          r".*nowhere/python, which does not exist\): run `premover-data "
                                          r"setup-arena`"):
        arena_python()


def test_vla_arena_tasks_in_its_order_with_its_limits_and_seeds():
    pytest.importorskip("torch")
    from premover_data.errors import ConfigError
    from premover_data.rollout.tasks import RolloutTask, Simulator, suite_tasks

    tasks = suite_tasks("robustness_static_distractors")  # the repository's name, level 1 by default
    assert [t.name for t in tasks] == sorted(t.name for t in tasks) and len(tasks) == 5
    assert {t.suite for t in tasks} == {"distractor_static_distractors/level_1"}
    assert tasks[0].instruction == "Pick the apple on the table and place it on the plate"
    assert {t.max_steps for t in tasks} == {300}
    assert {t.max_steps for t in suite_tasks("long_horizon/level_1")} == {600}
    assert {t.max_steps for t in suite_tasks("long_horizon/level_0")} == {300}
    state, seed = tasks[0].start(15)
    assert seed == 22 and state.ndim == 1
    assert np.array_equal(tasks[0].start(16)[0], state) and tasks[0].start(16)[1] == 23
    with pytest.raises(ConfigError, match="VLA-Arena episodes are 0-49"):
        tasks[0].start(50)
    with pytest.raises(ConfigError, match="need VLA-Arena's simulator"):
        tasks[0].simulator(Simulator.libero)
    assert suite_tasks("libero_goal")[0].simulator(Simulator.vla_arena) == Simulator.vla_arena
    assert isinstance(suite_tasks("libero_goal")[0], RolloutTask)
    with pytest.raises(ConfigError, match="unknown suite 'libero_100'"):
        suite_tasks("libero_100")
