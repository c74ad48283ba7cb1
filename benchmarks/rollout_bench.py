"""One premover policy step (LeRobot's pi05 action forward with the layer-k hook, the heads and the injection)
against a plain pi05 step (LeRobot's `predict_action_chunk`), on the same checkpoint, observation and noise, in one
run.

    .venv/bin/python benchmarks/rollout_bench.py [--checkpoint data/backbone --heads data/heads/heads.safetensors]
    .venv/bin/python benchmarks/rollout_bench.py --full-size   # full-size random-init pi05 (bf16 on a GPU)
    .venv/bin/python benchmarks/rollout_bench.py --episodes 4  # the stage: 1 worker, 2, 2 simulators on 1 policy
    .venv/bin/python benchmarks/rollout_bench.py --rendering   # cameras on demand against every step rendered
    .venv/bin/python benchmarks/rollout_bench.py --batch-sizes 1,2,4,8,16,32,64 [--full-size]  # a forward per size

Target: a premover step at most 1.10x a plain step (the hook and two small MLPs are all it adds). With
--episodes, the same episodes (LIBERO libero_spatial task 0, premover, 24 steps) run through the stage with one
worker and with two, and the episodes/s of each are printed with their ratio (bound: the cores, and one
worker's own threads).

With --rendering, the same episodes (libero_spatial task 4, episode 15: a 19-token prompt, so 216 held steps for
full, then the suite's 220) run under each protocol at the paper's 12 steps per token, once with the cameras rendered
only for the observations the loop reads and once with every step rendered (`--render-every-step`, as openpi's
client and VLA-Arena's evaluator render), interleaved per protocol. Printed: episodes/s of each and their ratio
(target: at least 3x for full and naive), the ratio of the time in the simulator alone (`sim`: what rendering on
demand changes; the policy's forwards cost both the same), whether the two episodes are the same (actions, states,
commit, readiness), and the
per-step split solved from the two runs: physics and control (a step without rendering), rendering (the extra of a
rendered step), the policy forward, and the rest (the reset, which rebuilds the scene, and the policy's image
preparation).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def interleaved(first, second, repeats: int, sync) -> tuple[float, float]:
    """Mean seconds of each, run alternately after one warm-up each, so drift in the machine (memory pressure,
    clocks, other load) falls on both alike."""
    first(), second()
    sync()
    totals = [0.0, 0.0]
    for _ in range(repeats):
        for i, fn in enumerate((first, second)):
            start = time.perf_counter()
            fn()
            sync()
            totals[i] += time.perf_counter() - start
    return totals[0] / repeats, totals[1] / repeats


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", default="data/backbone")
    parser.add_argument("--heads", type=Path, default=Path("data/heads/heads.safetensors"))
    parser.add_argument("--full-size", action="store_true", help="full-size random-init pi05 and heads (bf16 on a "
                                                                 "GPU, fp32 on a CPU: about 15 GB)")
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--episodes", type=int, default=0, help="also time the stage: N episodes, 1 worker, 2, "
                                                                   "and 2 simulator processes on 1 policy")
    parser.add_argument("--rendering", action="store_true", help="episodes/s with the cameras rendered on demand "
                                                                 "against every step rendered, per protocol")
    parser.add_argument("--suite", default="libero_spatial", help="with --rendering: the LIBERO suite")
    parser.add_argument("--task", type=int, default=4, help="with --rendering: the task index")
    parser.add_argument("--protocols", default="full,naive,premover,gate,inject", help="with --rendering")
    parser.add_argument("--batch-sizes", default="", help="instead of the step's ratio: the premover forward's time "
                                                          "per batch size, e.g. 1,2,4,8,16,32,64 (the rows an "
                                                          "--envs-per-worker group forwards), and the peak memory")
    args = parser.parse_args()
    if args.episodes:
        episodes_per_second(args)
        return
    if args.rendering:
        rendering(args)
        return

    import numpy as np
    import torch

    from premover_data.backbones.pi05 import Pi05Prefix, load_policy
    from premover_data.backbones.tokenizer import SplintrGemma
    from premover_data.heads.model import HeadsConfig, PremoverHeads
    from premover_data.rollout.policy import PremoverPolicy

    device = "cuda" if torch.cuda.is_available() else "cpu"
    if args.full_size:
        from lerobot.configs.types import FeatureType, PolicyFeature
        from lerobot.policies.pi05.configuration_pi05 import PI05Config
        from lerobot.policies.pi05.modeling_pi05 import PI05Policy

        from premover_data.backbones.tiny import image_features

        config = PI05Config(device=device, dtype="bfloat16" if device == "cuda" else "float32",
                            input_features=image_features(),
                            output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(7,))})
        policy = PI05Policy(config).eval()
        heads = PremoverHeads(HeadsConfig(width=2048)).to(device).eval()
    else:
        from premover_data.artifacts.heads import load_heads

        policy = load_policy(args.checkpoint, device=device)
        heads = load_heads(args.heads).to(device)
    prefix = Pi05Prefix(policy, SplintrGemma(), layer=12)
    premover = PremoverPolicy(policy, heads, prefix, alpha=0.2)
    rng = np.random.default_rng(0)
    batch = {name: torch.as_tensor(rng.random((1, 3, 224, 224), dtype=np.float32), device=device)
             for name, view in zip(policy.config.image_features, prefix.slots) if view}
    batch["observation.state"] = torch.zeros((1, 8), device=device)
    tokens = prefix.tokenize(["pick up the black bowl between the plate and the ramekin"], [None])
    noise = torch.randn((1, policy.config.chunk_size, policy.config.max_action_dim), device=device)
    full = {**batch, "observation.language.tokens": tokens.ids, "observation.language.attention_mask": tokens.mask}
    sync = torch.cuda.synchronize if device == "cuda" else (lambda: None)
    premover.step(batch, tokens, noise=noise)  # a focus map, so the injection runs in the timed steps

    def plain_step():
        with torch.inference_mode():
            policy.predict_action_chunk(full, noise=noise)

    if args.batch_sizes:
        batch_sizes(premover, batch, args, sync, device)
        return
    plain, with_heads = interleaved(plain_step, lambda: premover.step(batch, tokens, noise=noise), args.repeats,
                                    sync)
    print(f"{'full-size' if args.full_size else args.checkpoint} pi05 on {device}, {args.repeats} steps each")
    print(f"plain pi05 step      {plain * 1000:8.1f} ms")
    print(f"premover step        {with_heads * 1000:8.1f} ms   {with_heads / plain:.3f}x plain (target <= 1.10x)")


def batch_sizes(premover, batch: dict, args, sync, device: str) -> None:
    """The premover forward (rollout/policy.py's `batched_forward`, as a lockstep group runs it: every row its own
    noise stream and prompt) at each batch size, `--repeats` forwards each after one warm-up; the ms a forward
    and a row, and a row's cost against one forward alone (where the sizes start at 1). Then the process's peak
    memory."""
    import numpy as np
    import torch

    from premover_data.rollout.policy import Memory, Request, batched_forward

    sizes = [int(n) for n in args.batch_sizes.split(",")]
    text = "pick up the black bowl between the plate and the ramekin"
    print(f"{'full-size' if args.full_size else args.checkpoint} pi05 premover forward on {device}, "
          f"{torch.get_num_threads()} threads, {args.repeats} forwards a size")
    alone = None
    for size in sizes:
        requests = [Request(batch, text, np.zeros(8, dtype=np.float32), torch.Generator().manual_seed(i))
                    for i in range(size)]
        memories = [Memory() for _ in range(size)]  # each row's focus map: the warm-up's, injected after it
        batched_forward(premover, requests, memories, padded=size > 1)
        sync()
        start = time.perf_counter()
        for _ in range(args.repeats):
            batched_forward(premover, requests, memories, padded=size > 1)
        sync()
        seconds = (time.perf_counter() - start) / args.repeats
        alone = seconds if size == 1 else alone
        ratio = f"a row {seconds / size / alone:.2f}x a forward alone" if alone else ""
        print(f"batch {size:3d}   {seconds * 1000:9.1f} ms a forward   {seconds / size * 1000:8.1f} ms a row   {ratio}")
    print(peak_memory(device))


def peak_memory(device: str) -> str:
    """The process's peak resident memory, and the GPU's peak allocation on a GPU (groot_bench.py prints it too)."""
    import resource

    import torch

    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
    gpu = f", GPU peak {torch.cuda.max_memory_allocated() / 2**30:.1f} GiB" if device == "cuda" else ""
    return f"peak memory: {peak:.1f} GiB resident{gpu}"


def episodes_per_second(args) -> None:
    """The same episodes through the stage in four layouts: one worker; two workers, each with its own policy
    copy; one worker with two simulator processes feeding its one policy, their forwards batched (--envs-per-worker
    2 --sim-processes local), in lockstep and as ready (--max-wait-ms 20)."""
    import tempfile
    from dataclasses import replace

    from premover_data import api
    from premover_data.sim.placement import SimProcesses
    from premover_data.stages.rollout import RolloutConfig

    config = RolloutConfig(checkpoint=args.checkpoint, tasks=(0,), episodes=tuple(range(15, 15 + args.episodes)),
                           protocols=("premover",), steps_per_token=1, max_steps=24, device="cpu")
    layouts = {"--workers 1": (config, 1), "--workers 2": (config, 2),
               "--envs-per-worker 2 --sim-processes local": (
                   replace(config, envs_per_worker=2, sim_processes=SimProcesses.local), 1),
               "--envs-per-worker 2 --sim-processes local --max-wait-ms 20": (
                   replace(config, envs_per_worker=2, sim_processes=SimProcesses.local, max_wait_ms=20.0), 1)}
    rates = {}
    for name, (layout, workers) in layouts.items():
        with tempfile.TemporaryDirectory() as out:
            start = time.perf_counter()
            api.rollout(args.heads, Path(out), layout, workers=workers)
            rates[name] = args.episodes / (time.perf_counter() - start)
    print(f"rollout stage, {args.episodes} premover episodes of 24 steps, {os.cpu_count()} cores")
    first = rates["--workers 1"]
    for name, rate in rates.items():
        print(f"{name:36s} {rate:6.3f} episodes/s   {rate / first:.2f}x one worker")


class Traced:
    """The simulator, with every step's action and proprio state written down."""

    def __init__(self, env):
        self.env, self.trace = env, []

    def step(self, action, render=True):
        out = self.env.step(action, render=render)
        self.trace.append((list(action), out[0]["robot0_eef_pos"].tobytes(), out[0]["robot0_gripper_qpos"].tobytes()))
        return out

    def __getattr__(self, name):
        return getattr(self.env, name)


def rendering(args) -> None:
    from premover_data.rollout.clock import Protocol, StreamingClock
    from premover_data.rollout.delivery import token_prefixes
    from premover_data.rollout.episode import Schedule, episode_noise, run_episode
    from premover_data.rollout.policy import load_premover
    from premover_data.rollout.tasks import suite_tasks
    from premover_data.sim.libero_env import RolloutEnv
    from premover_data.transforms.resize import Resize

    task = suite_tasks(args.suite)[args.task]
    init, seed = task.start(15)
    premover, postprocess = load_premover(args.heads, args.checkpoint, "cpu")
    tokens = len(token_prefixes(task.instruction, premover.prefix.tokenizer)) - 1
    schedules = {every: Schedule(steps_per_token=12, acting_budget=task.max_steps, render_every_step=every)
                 for every in (False, True)}
    clock = StreamingClock(tokens, 12)
    env = RolloutEnv(task.bddl, camera_size=256, horizon=schedules[True].simulator_steps(clock) + 1)
    print(f"{task.suite} task {task.index} episode 15 ({tokens} tokens, 12 steps per token, budget "
          f"{task.max_steps}), {args.checkpoint}, both cameras at 256 px, CPU ({os.cpu_count()} cores)")
    print(f"{'protocol':9} {'steps':>5} {'rendered':>8} {'on demand':>10} {'every step':>10} {'ratio':>6} "
          f"{'sim':>6} {'same':>5} | per step, ms: {'physics':>7} {'render':>7} {'forward':>7} {'rest':>6}")
    try:
        for protocol in map(Protocol, args.protocols.split(",")):
            premover.alpha = 0.2 if protocol.injects else 1.0
            runs = {}
            for every in (False, True):
                traced = Traced(env)
                start = time.perf_counter()
                record = run_episode(traced, init, task.instruction, premover, protocol, schedules[every],
                                     Resize.openpi, postprocess, episode_noise(0, task.name, 15), env_seed=seed)
                runs[every] = (record, time.perf_counter() - start, traced.trace)
            (lazy, lazy_s, lazy_trace), (every, every_s, every_trace) = runs[False], runs[True]
            same = (lazy_trace == every_trace and lazy.commit_step == every.commit_step
                    and lazy.readiness == every.readiness and lazy.success == every.success and not lazy.error)
            steps = len(every_trace)
            render = (every.simulator_seconds - lazy.simulator_seconds) / max(steps - lazy.rendered_steps, 1)
            physics = every.simulator_seconds / steps - render
            forward = lazy.forward_seconds / max(lazy.forwards, 1)
            rest = (lazy_s - lazy.simulator_seconds - lazy.forward_seconds) / steps
            print(f"{protocol:9} {steps:5d} {lazy.rendered_steps:8d} {1 / lazy_s:8.4f}/s {1 / every_s:8.4f}/s "
                  f"{every_s / lazy_s:5.2f}x {every.simulator_seconds / lazy.simulator_seconds:5.2f}x "
                  f"{'yes' if same else 'NO':>5} | {'':14}{physics * 1e3:7.1f} "
                  f"{render * 1e3:7.1f} {forward * 1e3:7.1f} {rest * 1e3:6.1f}")
            print(f"{'':9} on demand {lazy_s:6.1f} s = simulator {lazy.simulator_seconds:6.1f} s "
                  f"({lazy.rendered_steps} rendered) + {lazy.forwards} forwards {lazy.forward_seconds:5.1f} s + rest "
                  f"{lazy_s - lazy.simulator_seconds - lazy.forward_seconds:4.1f} s; every step {every_s:6.1f} s")
    finally:
        env.close()


if __name__ == "__main__":
    main()
