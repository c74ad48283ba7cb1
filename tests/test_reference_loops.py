"""The rollout's loop against the benchmarks' own evaluation loops, code no one here wrote, on tiny checkpoints.

VLA-Arena's openpi evaluator (vla_arena/models/openpi/evaluator.py: openpi's examples/libero/main.py loop with
openpi_client's image tools and websocket client) runs as it is in VLA-Arena's venv
(scripts/reference/vla_arena_openpi_episode.py), against our policy server on 127.0.0.1
(premover_data/rollout/openpi_server.py), on libero_spatial task 0 in VLA-Arena's simulator. Our loop runs the same
episode through `--simulator vla_arena` with the prompt visible from the first step (steps per token 0) under
`full`. Both must send the simulator the same actions, step for step, and see the same robot. The checkpoint is
the embedded tiny one's layout (openpi-converted: openpi's prompt, its norm_stats.json un-normalisation, openpi's
replan interval 5).

LeRobot 0.6.1's own LIBERO evaluation (`lerobot-eval --env.type=libero`: its LIBERO environment, its saved pre- and
postprocessors, `select_action`'s queue of `n_action_steps`) runs in this process against our loop on LIBERO's
simulator, on a tiny checkpoint saved as lerobot-train saves one (LeRobot's prompt, LeRobot's postprocessor,
n_action_steps 50).
"""

import json
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("lerobot")

from premover_data.rollout.clock import Protocol, StreamingClock  # noqa: E402
from premover_data.sim.arena_setup import arena_python  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DRIVER = ROOT / "scripts" / "reference" / "vla_arena_openpi_episode.py"
SEED, EPISODE = 0, 15

sys.path.insert(0, str(DRIVER.parent))
from vla_arena_openpi_episode import Recorded  # noqa: E402 - the driver's own recorder, on our side too


def task0():
    from premover_data.rollout.tasks import suite_tasks

    return suite_tasks("libero_spatial")[0]


def our_episode(heads_file, checkpoint, budget: int):
    """Our loop, as the rollout stage runs it, on VLA-Arena's simulator."""
    from premover_data.rollout.episode import Schedule, episode_noise, run_episode
    from premover_data.rollout.policy import load_premover
    from premover_data.sim.remote import RemoteEnv
    from premover_data.transforms.resize import Resize

    task = task0()
    init, env_seed = task.start(EPISODE)
    premover, postprocess = load_premover(heads_file, str(checkpoint), "cpu")
    premover.alpha = 1.0  # full: the plain policy
    schedule = Schedule(steps_per_token=0, acting_budget=budget)
    env = Recorded(RemoteEnv(task.bddl, camera_size=256, horizon=schedule.simulator_steps(StreamingClock(40, 0))))
    try:
        record = run_episode(env, init, task.instruction, premover, Protocol.full, schedule, Resize.openpi,
                             postprocess, episode_noise(SEED, task.name, EPISODE), env_seed=env_seed)
    finally:
        env.close()
    return record, env


def reference_episode(heads_file, checkpoint, tmp_path, max_requests: int, timeout: float, task=None,
                      actions: Path | None = None) -> dict:
    """VLA-Arena's evaluator against our server, each in its own process; both stopped whatever happens. The
    server serves the policy, or the recorded `actions`."""
    task = task or task0()
    init, _ = task.start(EPISODE)
    np.save(tmp_path / "init.npy", np.asarray(init))
    policy = (["--actions", str(actions)] if actions is not None else
              [str(heads_file), "--checkpoint", str(checkpoint), "--seed", str(SEED), "--task", task.name,
               "--episode", str(EPISODE)])
    server = subprocess.Popen(
        [sys.executable, "-m", "premover_data.rollout.openpi_server", *policy, "--max-requests", str(max_requests),
         "--timeout", str(timeout)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        line: list = []
        reader = threading.Thread(target=lambda: line.append(server.stdout.readline()), daemon=True)
        reader.start()
        reader.join(timeout=120)
        assert line and line[0].startswith("listening 127.0.0.1:"), (line, server.poll())
        port = int(line[0].strip().rsplit(":", 1)[1])
        out = tmp_path / "reference.json"
        driver = subprocess.run(
            [str(arena_python()), str(DRIVER), "--port", str(port), "--bddl", str(task.bddl), "--init",
             str(tmp_path / "init.npy"), "--prompt", task.instruction, "--out", str(out), "--suite", task.suite],
            capture_output=True, text=True, timeout=timeout, cwd=ROOT)
        assert driver.returncode == 0, driver.stderr[-3000:]
        return {**json.loads(out.read_text()), "log": driver.stderr}
    finally:
        server.kill()
        server.wait(timeout=30)


def arena_or_skip():
    from premover_data.errors import ConfigError

    try:
        python = arena_python()
    except ConfigError:
        pytest.skip("no VLA-Arena environment: run premover-data setup-arena")
    check = subprocess.run([str(python), "-c", "import openpi_client, tyro"], capture_output=True)
    if check.returncode:
        pytest.skip("the VLA-Arena environment lacks openpi_client: run premover-data setup-arena")


def compare(ours, env, reference, acting: int):
    """The same actions and robot, step for step: the 10 settle steps, then `acting` policy steps."""
    steps = reference["wait_steps"] + acting
    assert reference["wait_steps"] == 10 and len(env.actions) == steps
    assert reference["actions"][:steps] == env.actions  # exactly: the same floats
    assert reference["eef_pos"][:steps] == env.eef_pos
    assert reference["done"][:steps] == env.done
    assert ours.error is None and ours.held_steps == 0 and ours.commit_step == 0
    assert ours.forwards == -(-acting // reference["replan_steps"])


def test_the_loop_sends_what_vla_arenas_openpi_evaluator_sends(heads_file, backbone_dir, tmp_path):
    """Short horizon: four chunks. The server answers four requests; the evaluator's fifth fails, which ends its
    episode (it catches the error), after exactly the 10 wait steps and 20 acting steps our loop ran."""
    arena_or_skip()
    ours, env = our_episode(heads_file, backbone_dir, budget=20)
    reference = reference_episode(heads_file, backbone_dir, tmp_path, max_requests=4, timeout=600)
    assert len(reference["actions"]) == 10 + 20 and "request limit (4) is reached" in reference["log"]
    compare(ours, env, reference, acting=20)
    assert not ours.success and ours.steps == 20


@pytest.mark.slow(seconds=220)
@pytest.mark.long  # its first-tier twin: test_the_loop_sends_what_vla_arenas_openpi_evaluator_sends
def test_a_whole_episode_matches_vla_arenas_openpi_evaluator(heads_file, backbone_dir, tmp_path):
    """The evaluator's whole episode, its own limit (300 steps after the 10 waits on a LIBERO suite): the random
    tiny policy never succeeds, so both run to the end, 60 chunks, every action and position equal."""
    arena_or_skip()
    ours, env = our_episode(heads_file, backbone_dir, budget=300)
    reference = reference_episode(heads_file, backbone_dir, tmp_path, max_requests=1 << 30, timeout=900)
    assert len(reference["actions"]) == 10 + 300 and not reference["success"]
    compare(ours, env, reference, acting=300)
    assert not ours.success and ours.steps == ours.horizon == 300 and ours.forwards == 60


def test_an_episode_that_succeeds_succeeds_in_vla_arenas_openpi_evaluator_at_the_same_step(heads_file, backbone_dir,
                                                                                            tmp_path):
    """The scripted policy's episode (rollout/scripted.py: whole prompt, libero_object task 0, initial state 15) in
    VLA-Arena's simulator through our loop succeeds; its actions, served as a recording through our openpi server,
    drive VLA-Arena's evaluator (its loop, its simulator, its success check) to the same robot at every step and
    to its success at the same step, where its loop stops."""
    from premover_data.rollout.episode import Schedule, episode_noise, run_episode
    from premover_data.rollout.policy import load_premover
    from premover_data.rollout.scripted import Grounding, ScriptedPolicy
    from premover_data.rollout.tasks import suite_tasks
    from premover_data.sim.remote import RemoteEnv
    from premover_data.transforms.resize import Resize

    arena_or_skip()
    task = suite_tasks("libero_object")[0]
    init, env_seed = task.start(EPISODE)
    premover, postprocess = load_premover(heads_file, str(backbone_dir), "cpu")
    schedule = Schedule(steps_per_token=0, acting_budget=280)  # openpi's libero_object limit, the evaluator's
    env = Recorded(RemoteEnv(task.bddl, camera_size=256, horizon=schedule.simulator_steps(StreamingClock(40, 0))))
    try:
        ours = run_episode(env, init, task.instruction, premover, Protocol.full, schedule, Resize.openpi, postprocess,
                           episode_noise(SEED, task.name, EPISODE), env_seed=env_seed,
                           actor=ScriptedPolicy(Grounding.of(task, (SEED, task.name, EPISODE))))
    finally:
        env.close()
    assert ours.success and ours.steps < ours.horizon and env.done.index(True) == len(env.done) - 1
    np.save(tmp_path / "actions.npy", np.asarray(env.actions[10:]))  # after the 10 settle steps
    reference = reference_episode(None, None, tmp_path, max_requests=1 << 30, timeout=600, task=task,
                                  actions=tmp_path / "actions.npy")
    assert reference["success"] and reference["wait_steps"] == 10
    assert reference["actions"] == env.actions and reference["eef_pos"] == env.eef_pos
    assert reference["done"] == env.done  # true first at our last step, where both loops stop


# --- LeRobot 0.6.1's own LIBERO evaluation ------------------------------------------------------------------------

LEROBOT_CAMERAS = ("observation.images.image", "observation.images.image2")  # lerobot-eval's LIBERO names
NOISE_SEED, LEROBOT_SEED = 1234, 7


@pytest.fixture(scope="module")
def lerobot_checkpoint(tmp_path_factory):
    """A tiny pi05 as lerobot-train saves one: LeRobot's own pre/post-processors (QUANTILES state and actions)."""
    from premover_data.backbones.tiny import make_tiny_checkpoint

    return make_tiny_checkpoint(tmp_path_factory.mktemp("lerobot_ckpt"), cameras=LEROBOT_CAMERAS,
                                state_normalization="QUANTILES")


def lerobot_eval(checkpoint, out: Path, episode_length: int, monkeypatch, policy: list[str] | None = None) -> dict:
    """`lerobot-eval --env.type=libero` in this process (the tiny sizes must be active while LeRobot builds the
    policy), its own main() on its own command line, with `checkpoint` or the `policy` arguments. Around it:
    PaliGemma's gated tokenizer answered with ours, LIBERO's init states in the file format LeRobot reads, torch's
    generator seeded right before its rollout (its policy construction draws from it first), and every action its
    loop sends to LIBERO written down."""
    from lerobot.envs import libero as lerobot_libero
    from lerobot.processor import tokenizer_processor
    from lerobot.scripts import lerobot_eval as lerobot_eval_script

    from premover_data.backbones.tiny import TinySizes, shrunk
    from premover_data.backbones.tokenizer import PipelineTokenizer, SplintrGemma

    class Offline:
        @staticmethod
        def from_pretrained(_name, *args, **kwargs):
            return PipelineTokenizer(SplintrGemma())

    sent: dict = {"actions": [], "eef_pos": [], "done": []}
    original_step, original_rollout = lerobot_libero.LiberoEnv.step, lerobot_eval_script.rollout

    def step(self, action):
        observation, reward, terminated, truncated, info = original_step(self, action)
        sent["actions"].append([float(a) for a in action])
        sent["eef_pos"].append([float(x) for x in observation["robot_state"]["eef"]["pos"]])
        sent["done"].append(bool(terminated))
        return observation, reward, terminated, truncated, info

    def rollout(*args, **kwargs):
        import torch

        torch.manual_seed(NOISE_SEED)
        return original_rollout(*args, **kwargs)

    # LeRobot reads LIBERO's original init-state files (torch pickles); the LIBERO package installed here ships the
    # same states as .npz: written back in the original format, under a root LeRobot is pointed to
    import torch

    task = task0()
    init_root = out / "init_files"
    (init_root / task.suite).mkdir(parents=True)
    torch.save(np.asarray(task.states), init_root / task.suite / f"{task.name}.pruned_init")
    original_path = lerobot_libero.get_libero_path
    monkeypatch.setattr(lerobot_libero, "get_libero_path",
                        lambda key: str(init_root) if key == "init_states" else original_path(key))
    monkeypatch.setattr(tokenizer_processor, "AutoTokenizer", Offline)
    monkeypatch.setattr(lerobot_libero.LiberoEnv, "step", step)
    monkeypatch.setattr(lerobot_eval_script, "rollout", rollout)
    monkeypatch.setattr(sys, "argv", [
        "lerobot-eval", *(policy or [f"--policy.path={checkpoint}"]), "--policy.device=cpu", "--env.type=libero",
        "--env.task=libero_spatial", "--env.task_ids=[0]", f"--env.episode_length={episode_length}",
        "--env.observation_height=224", "--env.observation_width=224", "--eval.n_episodes=1",
        "--eval.batch_size=1", "--eval.use_async_envs=false", f"--seed={LEROBOT_SEED}", f"--output_dir={out}"])
    with shrunk(TinySizes()):
        lerobot_eval_script.main()
    sent["info"] = json.loads((out / "eval_info.json").read_text())
    return sent


def our_lerobot_episode(checkpoint, heads_file, budget: int, actor=None):
    """Our loop on LIBERO's own simulator in this process, as the rollout runs a LeRobot checkpoint: its prompt,
    its postprocessor, its n_action_steps per chunk, LeRobot's resize (a no-op at 224 px, which both render); or
    the scripted `actor` acting (rollout/scripted.py)."""
    import torch

    from premover_data.artifacts.heads import load_heads
    from premover_data.backbones.actions import action_postprocessor, replan_interval
    from premover_data.backbones.pi05 import open_prefix
    from premover_data.rollout.episode import Schedule, run_episode
    from premover_data.rollout.policy import PremoverPolicy
    from premover_data.sim.libero_env import RolloutEnv
    from premover_data.transforms.resize import Resize

    task = task0()
    init, _ = task.start(0)  # lerobot-eval's first episode: episode_index 0
    prefix = open_prefix(str(checkpoint), 12, "lerobot", "cpu", "float32")
    premover = PremoverPolicy(prefix.policy, load_heads(heads_file), prefix, alpha=1.0)
    replan = 1 if actor is not None else replan_interval(checkpoint, "lerobot")[0]
    schedule = Schedule(steps_per_token=0, acting_budget=budget, replan_steps=replan)
    env = Recorded(RolloutEnv(task.bddl, camera_size=224, horizon=schedule.simulator_steps(StreamingClock(40, 0))))
    try:
        record = run_episode(env, init, task.instruction, premover, Protocol.full, schedule, Resize.lerobot,
                             action_postprocessor(checkpoint), torch.Generator().manual_seed(NOISE_SEED),
                             env_seed=LEROBOT_SEED, actor=actor)
    finally:
        env.close()
    return record, env, replan


def matches_lerobot_eval(lerobot_checkpoint, heads_file, tmp_path, monkeypatch, budget: int):
    """Our loop and lerobot-eval, `budget` steps each after the settle steps: every action and position equal."""
    ours, env, replan = our_lerobot_episode(lerobot_checkpoint, heads_file, budget=budget)
    reference = lerobot_eval(lerobot_checkpoint, tmp_path, episode_length=budget, monkeypatch=monkeypatch)
    assert replan == 50 and ours.forwards == -(-budget // 50)
    policy_actions = env.actions[10:]  # LeRobot's env settles inside its reset, not through its step()
    assert len(reference["actions"]) == len(policy_actions) == budget
    np.testing.assert_allclose(reference["actions"], policy_actions, rtol=0, atol=0)
    np.testing.assert_allclose(reference["eef_pos"], env.eef_pos[10:], rtol=0, atol=0)
    assert reference["done"] == env.done[10:]
    assert reference["info"]["overall"]["pc_success"] == 100.0 * ours.success == 0.0


def test_a_short_episode_matches_lerobot_eval(lerobot_checkpoint, heads_file, tmp_path, monkeypatch):
    """The whole episode's first-tier twin: 60 steps, two chunks of 50 (the second cut at 10)."""
    matches_lerobot_eval(lerobot_checkpoint, heads_file, tmp_path, monkeypatch, budget=60)


@pytest.mark.slow(seconds=140)
@pytest.mark.long
def test_a_whole_episode_matches_lerobot_eval(lerobot_checkpoint, heads_file, tmp_path, monkeypatch):
    """lerobot-eval executes the checkpoint's n_action_steps (50) per chunk, through its saved pre- and
    postprocessors and its LIBERO environment (seeded as its --seed, initial state 0, 10 settle steps); our loop,
    given the same seed and noise stream, sends the same actions and sees the same robot, for lerobot-eval's own
    limit for libero_spatial (280 steps after its settle steps; openpi's is 220): six chunks of 50 (the last cut at
    30), every action and position equal, the same outcome."""
    from lerobot.envs.libero import TASK_SUITE_MAX_STEPS

    budget = TASK_SUITE_MAX_STEPS["libero_spatial"]
    assert budget == 280
    matches_lerobot_eval(lerobot_checkpoint, heads_file, tmp_path, monkeypatch, budget)


@pytest.mark.slow(seconds=85)
def test_an_episode_that_succeeds_succeeds_in_lerobot_eval_at_the_same_step(lerobot_checkpoint, heads_file, tmp_path,
                                                                            monkeypatch):
    """The scripted policy's episode through our loop on LIBERO's simulator (lerobot-eval's first episode: initial
    state 0, seeded as its --seed), its commands served to lerobot-eval by a registered LeRobot policy type,
    `premover_recorded` (premover_data/rollout/lerobot_recorded: found by lerobot-eval's own plugin discovery and
    naming convention). LeRobot's LIBERO environment, loop and success check see the same robot at every step and
    succeed at our last step, where its loop stops: pc_success 100, the episode shorter than its limit."""
    from lerobot.envs.libero import TASK_SUITE_MAX_STEPS

    from premover_data.rollout.scripted import Grounding, ScriptedPolicy

    task, budget = task0(), TASK_SUITE_MAX_STEPS["libero_spatial"]
    actor = ScriptedPolicy(Grounding.of(task, (0, task.name, 0)))
    ours, env, _ = our_lerobot_episode(lerobot_checkpoint, heads_file, budget, actor=actor)
    assert ours.error is None and ours.success and ours.steps < budget
    actions = tmp_path / "actions.npy"
    np.save(actions, np.asarray(env.actions[10:]))  # the policy's commands: the settle steps are LeRobot's own
    reference = lerobot_eval(None, tmp_path, episode_length=budget, monkeypatch=monkeypatch, policy=[
        "--policy.discover_packages_path=premover_data.rollout.lerobot_recorded", "--policy.type=premover_recorded",
        f"--policy.actions={actions}"])
    assert len(reference["actions"]) == ours.steps  # its loop stops at its first success, as ours does
    np.testing.assert_allclose(reference["actions"], env.actions[10:], rtol=0, atol=0)
    np.testing.assert_allclose(reference["eef_pos"], env.eef_pos[10:], rtol=0, atol=0)
    assert reference["done"] == env.done[10:] and reference["done"].index(True) == ours.steps - 1
    assert reference["info"]["overall"]["pc_success"] == 100.0
