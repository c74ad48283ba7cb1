"""One streaming episode, as openpi's LIBERO client runs pi0.5 (examples/libero/main.py) and VLA-Arena's openpi
evaluator repeats it (models/openpi/evaluator.py): the benchmark's OffScreenRenderEnv at 256 px, seeded
(rollout/tasks.py), the task's packaged initial state, 10 settle steps of LIBERO's dummy action,
the policy images `obs[::-1, ::-1]` resized to 224 as the prompt format's training pipeline resizes, the 8-d state
(eef position, eef axis-angle, gripper qpos), action chunks replanned every 5 steps, success from the environment.
What streaming adds: the prompt visible at a step is its first `clock.visible(step)` tokens, and the protocol's gate
decides whether the step sends a policy action or holds (LIBERO's dummy action: no motion, gripper open).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import torch

from premover_data.backbones.prompts import clean
from premover_data.rollout.clock import Gate, Protocol, StreamingClock
from premover_data.rollout.tasks import ENV_SEED
from premover_data.sim.orientation import policy_image_from_robosuite
from premover_data.sim.resize import Resize, resize
from premover_data.sim.robot import quat2axisangle

SETTLE_STEPS = 10  # openpi's and VLA-Arena's num_steps_wait: the simulator drops the objects in the first steps
HOLD_ACTION = [0.0] * 6 + [-1.0]  # LIBERO's (and VLA-Arena's) dummy action
REPLAN_STEPS = 5  # openpi's replan_steps


@dataclass
class EpisodeRecord:
    prompt_tokens: int = 0
    success: bool = False
    steps: int = 0
    held_steps: int = 0
    commit_step: int = -1
    commit_tokens: int = -1
    forwards: int = 0
    forward_seconds: float = 0.0
    readiness: list = field(default_factory=list)
    readiness_steps: list = field(default_factory=list)
    error: str | None = None


def prompt_prefixes(instruction: str, tokenizer) -> list[str]:
    """The visible text after 0, 1, ..., n tokens: the instruction cut at each token's end."""
    text = clean(instruction)
    spans = tokenizer.encode(text, add_bos=False).spans
    return ["", *(text[:end].strip() for _, end in spans)]


def policy_image(obs: dict, view: str, method: Resize, size: int = 224) -> np.ndarray:
    """A view's picture as the policy sees it: upright as openpi turns it, resized as the prompt format's training
    pipeline resized its frames (uint8, H x W x 3)."""
    raw = obs["agentview_image"] if view == "agentview" else obs["robot0_eye_in_hand_image"]
    return np.asarray(resize(np.ascontiguousarray(policy_image_from_robosuite(raw)), size, method))


def observation(obs: dict, slots, method: Resize, size: int = 224) -> tuple[dict, np.ndarray]:
    """LeRobot's policy batch (images keyed by the checkpoint's camera names, float in [0, 1], channels first;
    `observation.state`) and the raw 8-d state."""
    state = np.concatenate([obs["robot0_eef_pos"], quat2axisangle(np.asarray(obs["robot0_eef_quat"])),
                            obs["robot0_gripper_qpos"]]).astype(np.float32)
    batch = {"observation.state": torch.as_tensor(state)[None]}
    for name, view in slots:
        if view is not None:
            img = policy_image(obs, view, method, size)
            batch[name] = torch.from_numpy(img.copy()).permute(2, 0, 1)[None].float() / 255.0
    return batch, state


def film_frame(obs: dict, premover, method: Resize, visible: str, status: str) -> np.ndarray:
    """The video frame of a step: the checkpoint's views with the last forward's focus map, and the caption."""
    from premover_data.rollout.video import compose
    from premover_data.schema import PATCHES

    views = premover.prefix.views
    focus = (premover.previous[0].float().cpu().numpy().reshape(len(views), PATCHES)
             if premover.previous is not None else [None] * len(views))
    return compose([policy_image(obs, v, method) for v in views], list(focus), f'typed: "{visible}"', status)


def run_episode(env, init_state, instruction: str, premover, protocol: Protocol, clock_steps: int, max_steps: int,
                method: Resize, postprocess, generator: torch.Generator, replan_steps: int = REPLAN_STEPS,
                settle_steps: int = SETTLE_STEPS, film: list | None = None, env_seed: int = ENV_SEED
                ) -> EpisodeRecord:
    """Run one episode; an exception inside the simulator or the policy ends it as a failure with its error.
    `film`: a list to append each step's video frame to (rollout/video.py)."""
    prefix = premover.prefix
    prefixes = prompt_prefixes(instruction, prefix.tokenizer)
    clock = StreamingClock(len(prefixes) - 1, clock_steps)
    gate = Gate(protocol, clock)
    record = EpisodeRecord(prompt_tokens=clock.tokens)
    slots = list(zip(prefix.config.image_features, prefix.slots))
    premover.reset()
    plan: list = []
    device = prefix.device
    shape = (1, premover.policy.config.chunk_size, premover.policy.config.max_action_dim)
    try:
        env.seed(env_seed)  # numpy's global seed, in the simulator's process: per episode, so none depends on the last
        env.reset()
        obs = env.set_init_state(init_state)
        for _ in range(settle_steps):
            obs, _, _, _ = env.step(HOLD_ACTION)
        for step in range(max_steps):
            visible = prefixes[clock.visible(step)]
            if (protocol.gated and gate.committed_at is None) or (gate.acts(step) and not plan):
                batch, state = observation(obs, slots, method)
                tokens = prefix.tokenize([visible], [state])
                noise = torch.randn(shape, generator=generator).to(device)
                start = time.perf_counter()
                out = premover.step({k: v.to(device) for k, v in batch.items()}, tokens, noise=noise)
                record.forward_seconds += time.perf_counter() - start
                record.forwards += 1
                record.readiness.append(float(out.readiness[0]))
                record.readiness_steps.append(step)
                if gate.acts(step, bool(out.ready[0])) and not plan:
                    actions = postprocess(out.actions)[0, :replan_steps].cpu().numpy()
                    plan = list(actions)
            acting = gate.committed_at is not None and bool(plan)
            if acting and record.commit_step < 0:
                record.commit_step, record.commit_tokens = step, clock.visible(step)
            if film is not None:
                film.append(film_frame(obs, premover, method, visible,
                                       status(protocol, step, record, premover, acting)))
            if acting:
                obs, _, done, _ = env.step(plan.pop(0).tolist())
            else:
                record.held_steps += 1
                obs, _, done, _ = env.step(HOLD_ACTION)
            record.steps = step + 1
            if done:
                record.success = True
                break
    except Exception as exc:  # noqa: BLE001 - recorded; the other episodes go on
        record.error = one_line(exc)
    return record


def one_line(exc: BaseException) -> str:
    """An exception as an episode's recorded error: its type and the first line of its message."""
    text = str(exc)
    return f"{exc.__class__.__name__}: {text.splitlines()[0] if text else ''}"


def status(protocol: Protocol, step: int, record: EpisodeRecord, premover, acting: bool) -> str:
    """The caption's second line: what the robot does at this step and why."""
    head = f"{protocol} | step {step}"
    if acting:
        return f"{head} | acting (since step {record.commit_step}, {record.commit_tokens} tokens typed)"
    if protocol.gated and record.readiness:
        return f"{head} | holding: r = {record.readiness[-1]:.3f} < tau = {float(premover.heads.tau.detach()):.3f}"
    return f"{head} | holding: the prompt is not complete"
