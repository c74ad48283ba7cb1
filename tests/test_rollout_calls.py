"""The rollout's own calls of either simulator (sim/rollout_calls.py) change no episode.

Rendering on demand: under full and premover (the held window, the gated one) in LIBERO's simulator and full in
VLA-Arena's (the schedule is the rollout's own; what each simulator renders on demand, the held window shows), at
the paper's 12 steps per token, the per-step actions and proprio states, the done flags, success, commit step,
readiness trace and the bytes of every observation the policy reads are those of the same episode with every step
rendered, as openpi's client and VLA-Arena's evaluator render; and the cameras rendered for exactly the
observations read. The two ablations add no rendering schedule of their own: `gate` forwards when premover does
(the same readiness gate, only alpha differs) and `inject` when naive does; naive's (a forward at each replan from
the first word) is premover's replans without its gate's reads, so it is left out too (about 2 minutes of CI each).

The first reset, every time: from the same seed, every reset of a task's environment puts the fixtures where a
freshly built environment's first reset puts them (LIBERO's own, built anew, is the reference), in both simulators.
"""

import hashlib

import numpy as np
import pytest

pytest.importorskip("lerobot")

from premover_data.rollout.clock import Protocol  # noqa: E402
from tests.test_rollout_arena import needs_arena  # noqa: E402

PROPRIO = ("robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos")
EPISODE = 15
CAMERA = 64  # the rollout's 256 px cost the same render calls, only slower; the mechanism is the same at any size


class Traced:
    """The simulator, with each step's action, proprio state, done flag and render flag written down."""

    def __init__(self, env):
        self.env, self.steps, self.rendered = env, [], 0

    def step(self, action, render=True):
        obs, reward, done, info = self.env.step(action, render=render)
        self.steps.append((list(action), np.concatenate([np.asarray(obs[k]) for k in PROPRIO]).tobytes(), done))
        self.rendered += render
        return obs, reward, done, info

    def __getattr__(self, name):
        return getattr(self.env, name)


def episode(env, task, loaded, protocol, every_step: bool, monkeypatch):
    """One episode at 12 steps per token and a 10-step acting budget; (record, per-step trace, sha256 of each
    observation the policy read, steps rendered)."""
    from premover_data.rollout.episode import Schedule, episode_noise, run_episode
    from premover_data.transforms.resize import Resize

    premover, postprocess = loaded
    premover.alpha = 0.2 if protocol.injects else 1.0
    read, forward = [], premover.step

    def reading(batch, tokens, noise=None, **rows):  # rows: the memories and settings of a batched forward
        read.append(hashlib.sha256(b"".join(batch[k].numpy().tobytes() for k in sorted(batch))).hexdigest())
        return forward(batch, tokens, noise=noise, **rows)

    monkeypatch.setattr(premover, "step", reading)
    init, seed = task.start(EPISODE)
    traced = Traced(env)
    schedule = Schedule(steps_per_token=12, acting_budget=10, render_every_step=every_step)
    record = run_episode(traced, init, task.instruction, premover, protocol, schedule, Resize.openpi, postprocess,
                         episode_noise(0, task.name, EPISODE), env_seed=seed)
    monkeypatch.undo()
    assert record.error is None
    return record, traced.steps, read, traced.rendered


def check_protocol(env, task, loaded, protocol, monkeypatch):
    every, lazy = (episode(env, task, loaded, protocol, flag, monkeypatch) for flag in (True, False))
    (every_record, every_steps, every_read, every_rendered) = every
    (record, steps, read, rendered) = lazy
    for name in ("success", "steps", "held_steps", "commit_step", "commit_tokens", "forwards", "readiness",
                 "readiness_steps"):
        assert getattr(record, name) == getattr(every_record, name), name
    assert steps == every_steps  # actions, proprio bytes, done: every simulator step
    assert read == every_read and len(read) == record.forwards  # the bytes of each observation the policy read
    assert every_rendered == len(steps) == record.steps + 10  # the settle steps too
    assert rendered == record.rendered_steps == record.forwards  # no picture that nobody reads
    return record


@pytest.fixture(scope="module")
def loaded(heads_file, backbone_dir):
    from premover_data.rollout.policy import load_premover

    return load_premover(heads_file, str(backbone_dir), "cpu")


@pytest.fixture(scope="module")
def libero_task_env():
    """libero_goal task 7, "turn on the stove" (4 tokens: a 36-step typing window), in LIBERO's simulator."""
    from premover_data.rollout.tasks import suite_tasks
    from premover_data.sim.libero_env import RolloutEnv

    task = suite_tasks("libero_goal")[7]
    env = RolloutEnv(task.bddl, camera_size=CAMERA, horizon=1000)
    yield task, env
    env.close()


@pytest.fixture(scope="module")
def arena_task_env():
    """VLA-Arena's long_horizon/level_0 task 1, "Open the top layer of the cabinet", in VLA-Arena's simulator (a
    task whose scene LIBERO's assets build: the set-up links no other asset tree unless given one)."""
    from premover_data.rollout.tasks import suite_tasks
    from premover_data.sim.remote import RemoteEnv

    task = suite_tasks("long_horizon/level_0")[1]
    env = RemoteEnv(task.bddl, camera_size=CAMERA, horizon=1000)
    yield task, env
    env.close()


# full in the first tier (its held window and its acting steps); premover, a forward at nearly every step at 12
# steps per token (naive's schedule, acting from the first word, and the gate's), minutes each, in the second
LONGEST = [pytest.mark.long, pytest.mark.slow(seconds=90)]
PAPER_PROTOCOLS = (Protocol.full, pytest.param(Protocol.premover, marks=LONGEST))


@pytest.mark.slow
@pytest.mark.parametrize("protocol", PAPER_PROTOCOLS)
def test_liberos_episodes_are_the_same_rendered_on_demand(libero_task_env, loaded, protocol, monkeypatch):
    task, env = libero_task_env
    record = check_protocol(env, task, loaded, protocol, monkeypatch)
    if protocol == Protocol.full:  # 36 held steps and 10 acting ones read 2 observations of 56 steps
        assert record.commit_step == 36 and record.rendered_steps == 2


@needs_arena
@pytest.mark.slow
def test_vla_arenas_episodes_are_the_same_rendered_on_demand(arena_task_env, loaded, monkeypatch):
    """Under full: VLA-Arena's simulator renders on demand as LIBERO's does; premover's schedule is the rollout's,
    the same in either simulator (LIBERO's test above)."""
    task, env = arena_task_env
    check_protocol(env, task, loaded, Protocol.full, monkeypatch)


def test_a_step_rendered_on_demand_carries_no_picture_and_the_same_state():
    """LIBERO's environment itself: a step without rendering has no camera key (a read by mistake is a KeyError,
    never a blank), its state keys equal a rendered step's, and the next rendered step is the same picture."""
    from premover_data.rollout.tasks import suite_tasks
    from premover_data.sim.libero_env import RolloutEnv

    task = suite_tasks("libero_goal")[7]
    init, seed = task.start(EPISODE)
    env = RolloutEnv(task.bddl, camera_size=CAMERA, horizon=100)
    actions = np.random.default_rng(0).uniform(-1, 1, (4, 7)).tolist()
    try:
        runs = []
        for pattern in ((True, True, True, True), (False, True, False, True)):
            env.seed(seed)
            env.reset()
            env.set_init_state(init)
            runs.append([env.step(a, render=r)[0] for a, r in zip(actions, pattern)])
    finally:
        env.close()
    every, lazy = runs
    assert "agentview_image" not in lazy[0] and "robot0_eye_in_hand_image" not in lazy[2]
    assert set(every[0]) - set(lazy[0]) == {"agentview_image", "robot0_eye_in_hand_image"}
    for i in range(4):
        for key, value in lazy[i].items():
            assert np.array_equal(value, every[i][key]), (i, key)
    assert lazy[1]["agentview_image"].shape == (CAMERA, CAMERA, 3) and lazy[3]["agentview_image"].any()


def cabinet_pose(xml: str) -> str:
    import re

    return re.search(r'<body name="wooden_cabinet_1_main" pos="([^"]+)" quat="([^"]+)"', xml).groups()


def test_every_reset_puts_the_fixtures_where_a_fresh_environments_first_reset_does():
    """libero_spatial task 4 has a cabinet (drawer samplers) and a stove whose poses every reset samples. LIBERO's
    environment appends the drawers' samplers at every model load, so its own second reset from seed 7 puts the
    cabinet elsewhere; the rollout's does not."""
    from premover_data.rollout.tasks import suite_tasks
    from premover_data.sim.libero_env import RolloutEnv, make_env

    task = suite_tasks("libero_spatial")[4]
    fresh = []
    for _ in range(2):  # the reference: a new environment each time, seeded, its first reset
        env = make_env(task.bddl, camera_size=CAMERA, horizon=100)
        env.seed(7)
        env.reset()
        fresh.append(cabinet_pose(env.env.sim.model.get_xml()))
        env.close()
    assert fresh[0] == fresh[1]
    env = make_env(task.bddl, camera_size=CAMERA, horizon=100)  # LIBERO's own, reused: the pose moves
    try:
        poses = []
        for _ in range(2):
            env.seed(7)
            env.reset()
            poses.append(cabinet_pose(env.env.sim.model.get_xml()))
    finally:
        env.close()
    assert poses[0] == fresh[0] and poses[1] != fresh[0]
    env = RolloutEnv(task.bddl, camera_size=CAMERA, horizon=100)
    try:
        for _ in range(3):
            env.seed(7)
            env.reset()
            assert cabinet_pose(env.env.env.sim.model.get_xml()) == fresh[0]
    finally:
        env.close()


@needs_arena
def test_every_reset_of_vla_arenas_simulator_shows_the_first_resets_scene():
    """The same task in VLA-Arena's simulator (its BDDL environment appends the samplers too): seeded 7, every
    reset of one environment shows what a freshly built environment's first reset shows, both cameras' pictures
    and the robot's state (with VLA-Arena's own reset in the server, this test fails: the cabinet moves)."""
    from premover_data.rollout.tasks import suite_tasks
    from premover_data.sim.remote import RemoteEnv

    def first_reset_scene(env) -> list[np.ndarray]:
        env.seed(7)
        obs = env.reset()
        return [obs[key] for key in ("agentview_image", "robot0_eye_in_hand_image", *PROPRIO)]

    task = suite_tasks("libero_spatial")[4]
    fresh = []
    for _ in range(2):  # the reference: a new environment (a new simulator process) each time, its first reset
        env = RemoteEnv(task.bddl, camera_size=CAMERA, horizon=100)
        try:
            fresh.append(first_reset_scene(env))
        finally:
            env.close()
    assert all(np.array_equal(a, b) for a, b in zip(*fresh))
    env = RemoteEnv(task.bddl, camera_size=CAMERA, horizon=100)
    try:
        seen = [first_reset_scene(env) for _ in range(3)]
    finally:
        env.close()
    for scene in seen:
        assert all(np.array_equal(a, b) for a, b in zip(scene, fresh[0]))
