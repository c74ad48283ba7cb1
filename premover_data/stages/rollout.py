"""`rollout`: pi05 acting in LIBERO or VLA-Arena while the instruction arrives token by token, under the paper's
protocols (Table 1), each episode one job (resumable per episode, through the executors).

Each episode starts from the same initial state, environment seed and policy noise under every protocol
(rollout/tasks.py: LIBERO's i-th packaged state; VLA-Arena's one state, seeded 7 + i), so the action-start rule is
the only difference. `full` and `naive` run the plain policy
(alpha = 1); `premover` gates on r_t >= tau and injects the previous forward's focus map (alpha); the ablations
`gate` and `inject` do one each. Outputs:
`data/shard-NNNNN.parquet` (one episode each, `ROLLOUT_EPISODES`), `metrics.json`, `table.md` and `table.png`
(Table 1's layout: success, wall-clock time over all and successful episodes, in seconds and as % of full);
`videos/shard-NNNNN.mp4` for the filmed episodes. Several alphas or Ks make a calibration sweep (App. A):
`calibration.json` (each setting's success and wall-clock, the chosen one) and `calibration.png`, and Table 1
reports the chosen setting.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from premover_data import layout
from premover_data.errors import ArtifactError, ConfigError
from premover_data.io import config_hash, pick_device, sha256_file, write_json_atomic, write_text_atomic
from premover_data.rollout.clock import Protocol, StreamingClock
from premover_data.rollout.tasks import Simulator, suite_tasks
from premover_data.schema import ROLLOUT_EPISODES, STEPS_PER_TOKEN
from premover_data.sim.resize import Resize
from premover_data.stages.base import Job, Plan, Report, Run, ShardResult, Stage, check_choices

PROTOCOLS = tuple(Protocol)
TABLE1 = (Protocol.full, Protocol.naive, Protocol.premover)


@dataclass(frozen=True)
class RolloutConfig:
    checkpoint: str = "data/backbone"  # the pi05 the heads were trained on
    suite: str = "libero_spatial"  # a LIBERO suite, or a VLA-Arena <suite>/level_<n>
    tasks: tuple[int, ...] = (0,)  # indices in the suite (the benchmark's order)
    episodes: tuple[int, ...] = tuple(range(15, 50))  # the paper's evaluation episodes
    protocols: tuple[str, ...] = TABLE1  # and the ablations gate, inject
    alpha: tuple[float, ...] = (0.2,)  # the injection floor (paper: 0.2, calibrated on episodes 10-14); several
    # values: a calibration sweep
    top_k: tuple[int, ...] = ()  # the readiness score's K (empty: the heads' trained K); several: a sweep
    calibration: str = ""  # a sweep's calibration.json: its chosen alpha and K replace alpha and top_k
    videos: int = 0  # the first N episodes of each task are filmed under every protocol (MP4)
    steps_per_token: int = STEPS_PER_TOKEN
    replan_steps: int = 5  # openpi's
    max_steps: int = 0  # 0: the suite's limit (rollout/tasks.py)
    seed: int = 0
    device: str = "auto"
    simulator: Simulator = Simulator.auto  # the benchmark's own; vla_arena also runs LIBERO's tasks

    def __post_init__(self):
        check_choices(self)
        if self.calibration:
            chosen = calibrated(Path(self.calibration))
            object.__setattr__(self, "alpha", (chosen["alpha"],))
            object.__setattr__(self, "top_k", (chosen["top_k"],))
        for p in self.protocols:
            if p not in PROTOCOLS:
                raise ConfigError(f"protocol {p!r} is not one of {', '.join(PROTOCOLS)}")
        object.__setattr__(self, "alpha", tuple(float(a) for a in self.alpha))
        for a in self.alpha:
            if not 0.0 <= a <= 1.0:
                raise ConfigError(f"alpha {a} outside [0, 1]")
        if not self.alpha:
            raise ConfigError("--alpha needs at least one value")
        if any(k < 1 for k in self.top_k):
            raise ConfigError(f"--top-k {','.join(map(str, self.top_k))}: K must be at least 1")

    def settings(self, protocol: Protocol) -> list[tuple[float, int | None]]:
        """The (alpha, K) pairs a protocol runs: alpha matters only where it injects, K only where it gates
        (None: the heads' trained K)."""
        alphas = self.alpha if protocol.injects else (1.0,)
        ks = (self.top_k or (None,)) if protocol.gated else (None,)
        return [(a, k) for a in alphas for k in ks]


@dataclass
class RolloutWorker:
    """A worker's policy with heads (loaded on its first episode) and its environments, one per task (VLA-Arena's
    each in its own simulator process)."""

    stage: "RolloutStage"
    loaded: tuple | None = None
    envs: dict = field(default_factory=dict)
    tasks: dict = field(default_factory=dict)

    def task(self, suite: str, index: int):
        if suite not in self.tasks:
            self.tasks[suite] = suite_tasks(suite)
        return self.tasks[suite][index]

    def policy(self):
        if self.loaded is None:
            self.loaded = self.stage.load()
        return self.loaded

    def env(self, bddl: str, simulator: str):
        if bddl not in self.envs:
            if simulator == Simulator.vla_arena:
                from premover_data.sim.remote import RemoteEnv

                self.envs[bddl] = RemoteEnv(bddl, camera_size=256)
            else:
                from premover_data.sim.libero_env import make_env

                self.envs[bddl] = make_env(bddl, camera_size=256)
        return self.envs[bddl]

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        for env in self.envs.values():
            env.close()
        self.envs.clear()
        self.loaded = None


def heads_identity(heads_file: Path) -> dict:
    """What train-heads recorded about the cache the heads learnt from (config.json beside heads.safetensors)."""
    config = Path(heads_file).parent / "config.json"
    try:
        return json.loads(config.read_text())["cache"]
    except (OSError, json.JSONDecodeError, KeyError) as exc:
        raise ArtifactError(f"{config}: no train-heads config beside the heads ({exc.__class__.__name__}); the "
                            f"heads' backbone, layer and prompt format cannot be checked") from None


class RolloutStage(Stage[RolloutConfig]):
    name = "rollout"
    schema = ROLLOUT_EPISODES
    templates = {"episodes": layout.SHARD, "videos": layout.VIDEO}
    unit = "episode"

    def __init__(self, config: RolloutConfig, out: Path, heads_file: Path):
        super().__init__(config, out)
        self.heads_file = Path(heads_file)
        self.device = pick_device(config.device)
        self.num_gpus = 1.0 if self.device.startswith("cuda") else 0.0

    def plan(self) -> Plan:
        """One job per (task, episode, protocol, setting); refuses, before any episode runs, a checkpoint without
        the action expert, heads trained on another backbone, layer or prompt format than the checkpoint, an
        unknown suite or task, an episode beyond the task's initial states, VLA-Arena without its venv."""
        from premover_data.backbones.pi05 import backbone_identity, check_action_expert
        from premover_data.backbones.prompts import resolve_prompt_format

        config = self.config
        check_action_expert(config.checkpoint)
        identity = heads_identity(self.heads_file)
        backbone = backbone_identity(config.checkpoint)
        prompt_format = resolve_prompt_format("auto", config.checkpoint)
        if identity.get("backbone") != backbone:
            raise ConfigError(f"{self.heads_file}: trained on backbone {str(identity.get('backbone'))[:12]}..., "
                              f"but {config.checkpoint} is {backbone[:12]}...: train the heads on this checkpoint")
        if identity.get("prompt_format") != prompt_format:
            raise ConfigError(f"{self.heads_file}: trained with the {identity.get('prompt_format')} prompt, but "
                              f"{config.checkpoint} is prompted with {prompt_format}")
        tasks = suite_tasks(config.suite)
        jobs = []
        inputs = {str(self.heads_file): sha256_file(self.heads_file), f"{config.checkpoint}#weights": backbone}
        if config.calibration:
            inputs[config.calibration] = sha256_file(Path(config.calibration))
        for index in config.tasks:
            if not 0 <= index < len(tasks):
                raise ConfigError(f"--tasks {index}: {config.suite} has tasks 0-{len(tasks) - 1}")
            task = tasks[index]
            simulator = task.simulator(config.simulator)
            if simulator == Simulator.vla_arena:
                from premover_data.sim.remote import arena_python

                arena_python()  # set up, or one line now rather than a failure per episode
            for number, episode in enumerate(config.episodes):
                task.start(episode)  # refuses an episode beyond the task's initial states
                for protocol in map(Protocol, config.protocols):
                    for alpha, top_k in config.settings(protocol):
                        jobs.append(self.job(len(jobs), inputs, {
                            "task_index": index, "task": task.name, "simulator": str(simulator), "episode": episode,
                            "protocol": str(protocol), "alpha": alpha, "top_k": top_k, "film": number < config.videos,
                            "layer": identity["layer"], "prompt_format": str(prompt_format)}))
        return Plan(jobs, facts={"backbone": backbone, "layer": identity["layer"],
                                 "prompt_format": str(prompt_format), "benchmark": tasks[0].benchmark})

    def load(self):
        from premover_data.artifacts.heads import load_heads
        from premover_data.backbones.pi05 import default_precision, open_prefix
        from premover_data.rollout.policy import PremoverPolicy

        config = self.config
        identity = heads_identity(self.heads_file)
        prefix = open_prefix(config.checkpoint, identity["layer"], identity["prompt_format"], self.device,
                             default_precision(self.device))
        heads = load_heads(self.heads_file).to(self.device)
        return PremoverPolicy(prefix.policy, heads, prefix), postprocessor(config.checkpoint)

    def worker(self) -> RolloutWorker:
        return RolloutWorker(self)

    def run_one(self, job: Job, worker: RolloutWorker) -> ShardResult:
        import torch

        from premover_data.rollout.episode import EpisodeRecord, one_line, run_episode

        config, work = self.config, job.work
        premover, postprocess = worker.policy()
        protocol = Protocol(work["protocol"])
        premover.alpha, premover.top_k = work["alpha"], work["top_k"] or premover.heads.config.top_k
        task = worker.task(config.suite, work["task_index"])
        instruction = task.instruction
        init, env_seed = task.start(work["episode"])
        # the same noise for every protocol of an episode
        generator = torch.Generator().manual_seed(int(config_hash([config.seed, work["task"],
                                                                   work["episode"]])[:8], 16))
        film = [] if work["film"] else None
        try:
            env = worker.env(str(task.bddl), work["simulator"])
        except Exception as exc:  # noqa: BLE001 - a scene that cannot be built fails its episodes, one line each
            env, record = None, EpisodeRecord(error=one_line(exc))
        if env is not None:
            record = run_episode(env, init, instruction, premover, protocol, config.steps_per_token,
                                 config.max_steps or task.max_steps, Resize(work["prompt_format"]), postprocess,
                                 generator, config.replan_steps, film=film, env_seed=env_seed)
        row = {"suite": task.suite, "task_index": work["task_index"], "task": work["task"],
               "episode": work["episode"], "protocol": str(protocol), "alpha": premover.alpha,
               "top_k": premover.top_k, "instruction": instruction,
               "prompt_tokens": record.prompt_tokens, "success": record.success, "steps": record.steps,
               "held_steps": record.held_steps,
               "commit_step": record.commit_step, "commit_tokens": record.commit_tokens,
               "wall_clock_s": StreamingClock.seconds(record.steps), "forwards": record.forwards,
               "readiness": record.readiness, "readiness_steps": record.readiness_steps, "error": record.error}
        problems = ()
        if record.error:
            from premover_data.errors import DemoProblem

            problems = (DemoProblem(Path(work["task"]), f"episode {work['episode']} ({protocol})", record.error),)
        # a measured time is not a function of the inputs: it goes to the report, not into the episodes' bytes
        files = [self.write_rows(job, [row])]
        if film:
            from premover_data.rollout.video import write_mp4

            files.append(self.out / layout.VIDEO.format(shard=job.shard))
            write_mp4(film, files[-1])
        return self.result(job, 1, files, problems, success=record.success,
                           seconds_per_forward=record.forward_seconds / max(record.forwards, 1))

    def progress(self, results: list[ShardResult]) -> str:
        done = [r.stats["success"] for r in results if "success" in r.stats]
        return f"{sum(done) / len(done):.0%} success" if done else ""

    def finish(self, results: list[ShardResult], run: Run) -> Report:
        import pyarrow.parquet as pq

        rows = [r for res in results for r in pq.read_table(self.out / next(iter(res.files))).to_pylist()]
        sweep = calibration(rows)
        if sweep:
            write_json_atomic(self.out / "calibration.json", sweep)
            calibration_png(sweep, self.out / "calibration.png")
        metrics = table1(chosen_rows(rows, sweep))
        metrics["calibration"] = {p: c["chosen"] for p, c in sweep.items()}
        write_json_atomic(self.out / "metrics.json", metrics)
        write_text_atomic(self.out / "table.md", markdown(metrics))
        table_png(metrics, self.out / "table.png")
        measured = [r.stats["seconds_per_forward"] for r in results if "seconds_per_forward" in r.stats]
        by = metrics["protocols"]
        headline = ", ".join(f"{p}: {m['success']:.0%} success, {m['wall_clock_all_s']:.1f} s"
                             for p, m in by.items())
        headline += "".join(f"; {p} calibrated: alpha {c['alpha']:g}, K {c['top_k']}" for p, c in
                            metrics["calibration"].items())
        return self.conclude(results, run, headline=f"{len(rows)} episodes; {headline}; {self.out / 'table.md'}",
                             info=run.plan.facts,
                             report={"seconds_per_forward_measured": (sum(measured) / len(measured)) if measured
                                     else None})


def postprocessor(checkpoint: str):
    """The checkpoint's saved LeRobot postprocessor (unnormalises actions with its own statistics and mapping);
    identity when it has none (a tiny or openpi-converted checkpoint without statistics)."""
    local = Path(checkpoint)
    if local.is_dir() and not (local / "policy_postprocessor.json").is_file():
        return lambda actions: actions
    from lerobot.processor import PolicyProcessorPipeline
    from lerobot.processor.converters import policy_action_to_transition, transition_to_policy_action

    pipeline = PolicyProcessorPipeline.from_pretrained(
        str(checkpoint), config_filename="policy_postprocessor.json", to_transition=policy_action_to_transition,
        to_output=transition_to_policy_action)
    return lambda actions: pipeline(actions.cpu())


def table1(rows: list[dict]) -> dict:
    """Per protocol: success rate, mean wall-clock time over all and over successful episodes, and each as a
    percentage of the full-prompt protocol's (the paper's Table 1)."""
    import numpy as np

    out = {}
    for protocol in [p for p in PROTOCOLS if any(r["protocol"] == p for r in rows)]:
        mine = [r for r in rows if r["protocol"] == protocol]
        succ = [r["wall_clock_s"] for r in mine if r["success"]]
        out[protocol] = {"episodes": len(mine), "success": float(np.mean([r["success"] for r in mine])),
                         "wall_clock_all_s": float(np.mean([r["wall_clock_s"] for r in mine])),
                         "wall_clock_succ_s": float(np.mean(succ)) if succ else None,
                         "errors": sum(r["error"] is not None for r in mine)}
    full = out.get(Protocol.full)
    for m in out.values():
        m["wall_clock_all_pct_of_full"] = 100 * m["wall_clock_all_s"] / full["wall_clock_all_s"] if full else None
        m["wall_clock_succ_pct_of_full"] = (100 * m["wall_clock_succ_s"] / full["wall_clock_succ_s"]
                                            if full and full["wall_clock_succ_s"] and m["wall_clock_succ_s"]
                                            else None)
    return {"protocols": out, "suites": sorted({r["suite"] for r in rows})}


def calibration(rows: list[dict]) -> dict:
    """Per protocol run at more than one (alpha, K): each setting's success and wall-clock over its episodes, and
    the chosen one, the paper's rule (App. A): the highest mean success; ties go to the shorter mean wall-clock,
    then to the lower alpha and K."""
    import numpy as np

    out = {}
    for protocol in PROTOCOLS:
        mine = [r for r in rows if r["protocol"] == protocol]
        keys = sorted({(round(r["alpha"], 6), r["top_k"]) for r in mine})
        if len(keys) < 2:
            continue
        settings = []
        for alpha, top_k in keys:
            group = [r for r in mine if (round(r["alpha"], 6), r["top_k"]) == (alpha, top_k)]
            settings.append({"alpha": alpha, "top_k": top_k, "episodes": len(group),
                             "success": float(np.mean([r["success"] for r in group])),
                             "wall_clock_all_s": float(np.mean([r["wall_clock_s"] for r in group]))})
        best = max(settings, key=lambda m: (m["success"], -m["wall_clock_all_s"], -m["alpha"], -m["top_k"]))
        out[protocol] = {"settings": settings, "chosen": {"alpha": best["alpha"], "top_k": best["top_k"]}}
    return out


def calibrated(path: Path) -> dict:
    """The chosen alpha and K of a calibration sweep (its premover protocol's, else its only protocol's)."""
    try:
        sweep = json.loads(path.read_text())
        protocol = "premover" if "premover" in sweep else next(iter(sweep))
        chosen = sweep[protocol]["chosen"]
        return {"alpha": float(chosen["alpha"]), "top_k": int(chosen["top_k"])}
    except (OSError, json.JSONDecodeError, StopIteration, KeyError, TypeError, ValueError) as exc:
        raise ConfigError(f"--calibration {path}: not a rollout calibration.json with a chosen setting "
                          f"({exc.__class__.__name__})") from None


def chosen_rows(rows: list[dict], sweep: dict) -> list[dict]:
    """The rows Table 1 reports: a swept protocol's at its chosen setting only."""
    def keep(r):
        chosen = sweep.get(r["protocol"], {}).get("chosen")
        return chosen is None or (round(r["alpha"], 6), r["top_k"]) == (chosen["alpha"], chosen["top_k"])

    return [r for r in rows if keep(r)]


def calibration_png(sweep: dict, path: Path) -> None:
    """Success (solid) and wall-clock time (dashed, right axis) against alpha (against K when only K was swept),
    one line per protocol and other setting, the chosen setting circled: the paper's floor-scale figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from premover_data.io import atomic_path

    fig, ax = plt.subplots(figsize=(6.4, 4))
    clock = ax.twinx()
    for protocol, c in sweep.items():
        x_key, line_key = (("alpha", "top_k") if len({m["alpha"] for m in c["settings"]}) > 1
                           else ("top_k", "alpha"))
        for value in sorted({m[line_key] for m in c["settings"]}):
            line = sorted((m for m in c["settings"] if m[line_key] == value), key=lambda m: m[x_key])
            x = [m[x_key] for m in line]
            label = f"{protocol}, {'K' if line_key == 'top_k' else 'alpha'}={value:g}"
            drawn = ax.plot(x, [100 * m["success"] for m in line], "o-", label=label)
            clock.plot(x, [m["wall_clock_all_s"] for m in line], "--", color=drawn[0].get_color(), alpha=0.6)
        chosen = c["chosen"]
        best = next(m for m in c["settings"] if (m["alpha"], m["top_k"]) == (chosen["alpha"], chosen["top_k"]))
        ax.plot([best[x_key]], [100 * best["success"]], "o", markersize=14, fillstyle="none", color="black")
        ax.set_xlabel("floor scale alpha (1: no injection)" if x_key == "alpha" else "K of the readiness score")
    ax.set_ylabel("success (%), solid")
    clock.set_ylabel("wall-clock (s), dashed")
    ax.set_ylim(-2, 102)
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title("calibration: the chosen setting circled")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=120, bbox_inches="tight", metadata={"Software": None})
    plt.close(fig)


def table_rows(metrics: dict) -> list[list[str]]:
    def fmt(value, unit=""):
        return "n/a" if value is None else f"{value:.1f}{unit}"

    return [[p, str(m["episodes"]), f"{100 * m['success']:.1f}%", fmt(m["wall_clock_all_s"], " s"),
             fmt(m["wall_clock_all_pct_of_full"], "%"), fmt(m["wall_clock_succ_s"], " s"),
             fmt(m["wall_clock_succ_pct_of_full"], "%")] for p, m in metrics["protocols"].items()]


HEADER = ["Protocol", "Episodes", "Success", "Wall-Clock (All)", "% of full", "Wall-Clock (Succ.)", "% of full"]


def markdown(metrics: dict) -> str:
    lines = ["| " + " | ".join(HEADER) + " |", "|" + "---|" * len(HEADER)]
    lines += ["| " + " | ".join(row) + " |" for row in table_rows(metrics)]
    return "\n".join(lines) + "\n"


def table_png(metrics: dict, path: Path) -> None:
    """The same table as a picture (deterministic bytes: no timestamp in the PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from premover_data.io import atomic_path

    rows = table_rows(metrics)
    fig, ax = plt.subplots(figsize=(10, 0.5 + 0.35 * (len(rows) + 1)))
    ax.axis("off")
    ax.table(cellText=rows, colLabels=HEADER, loc="center", cellLoc="center")
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=120, bbox_inches="tight", metadata={"Software": None})
    plt.close(fig)
