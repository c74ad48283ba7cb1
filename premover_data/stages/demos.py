"""`demos`: synthesize demonstrations in real LIBERO scenes, written in the released LIBERO HDF5 layout.

A scripted policy drives LIBERO's Panda (OSC_POSE delta actions, as LIBERO's demos) from one of the task's
packaged initial states to the task's manipulated object: approach above it, descend, close the gripper, lift.
The recording mirrors LIBERO's `scripts/create_dataset.py`: `states[k]` is the state before `actions[k]`,
`obs/*[k]` is observed after it, and the first 5 steps are dropped.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from premover_data import parameters
from premover_data.benchmarks import POSITION_GAIN
from premover_data.executors.stopping import check
from premover_data.io import atomic_path, portable, portable_text, sha256_file
from premover_data.manifest import Manifest, ManifestFile
from premover_data.parameters import param
from premover_data.stages.base import Job, Plan, Report, Run, ShardResult, Stage

DROPPED_STEPS = 5  # LIBERO's create_dataset.py skips these: the force sensor is not stable at the start
DEFAULT_SUITES = ("libero_spatial", "libero_object", "libero_goal", "libero_10")


@dataclass(frozen=True)
class DemosConfig:
    suites: tuple[str, ...] = param(DEFAULT_SUITES, "LIBERO suites, comma-separated.")
    tasks: tuple[int, ...] = param((0,), "Task indices within each suite (benchmark order), e.g. 0,2-4.")
    demos_per_task: int = param(5, "Demos per task; demo i starts from init state i.", min=1)
    steps: int = param(60, "Recorded steps per demo (after LIBERO's 5 dropped).", min=10)
    seed: int = parameters.seed()
    camera_size: int = param(128, "Stored image size (LIBERO's released files: 128 x 128).", min=16)
    split: dict[str, tuple[int, int]] = param(
        default_factory=lambda: {"train": (0, 2), "calibration": (3, 3), "evaluation": (4, 4)}, cli=False)


TASK_FILE = "{suite}/{task}_demo.hdf5"
MANIFEST = "manifest.yaml"


def task_file(out: Path, suite: str, task: str) -> Path:
    return out / TASK_FILE.format(suite=suite, task=task)


@dataclass(frozen=True)
class Waypoints:
    """Offsets from the object's origin, jittered per demo so demos differ."""

    above: np.ndarray
    grasp: np.ndarray

    @classmethod
    def sample(cls, rng: np.random.Generator) -> "Waypoints":
        jitter = np.array([*rng.uniform(-0.01, 0.01, size=2), 0.0])
        return cls(above=jitter + [0.0, 0.0, rng.uniform(0.10, 0.14)],
                   grasp=jitter + [0.0, 0.0, rng.uniform(0.01, 0.03)])


def scripted_action(step: int, total: int, eef: np.ndarray, obj_pos: np.ndarray, points: Waypoints,
                    lift_from: np.ndarray | None) -> np.ndarray:
    """Settle (LIBERO's dropped steps, no motion), then approach above the object (40% of the steps), descend
    (25%), close the gripper (10%), lift 15 cm (25%). Positions are read live: objects settle after reset."""
    action = np.zeros(7)
    action[6] = -1.0
    if step < DROPPED_STEPS:
        return action
    phase = (step - DROPPED_STEPS) / max(total - DROPPED_STEPS, 1)
    if phase < 0.40:
        goal = obj_pos + points.above
    elif phase < 0.65:
        goal = obj_pos + points.grasp
    elif phase < 0.75:
        goal, action[6] = obj_pos + points.grasp, 1.0
    else:
        goal, action[6] = lift_from + [0.0, 0.0, 0.15], 1.0
    action[:3] = np.clip(POSITION_GAIN * (goal - eef), -1.0, 1.0)
    return action


def synthesize_task(suite: str, task_index: int, cfg: DemosConfig, out: Path) -> dict:
    """Roll out `demos_per_task` scripted demos of one task and write its `<task>_demo.hdf5` atomically; returns
    what the manifest records of it."""
    import h5py

    from premover_data.sim.libero_env import make_env
    from premover_data.sim.rollout_calls import cameras_off, step
    from premover_data.sources import libero as libero_source
    from premover_data.sources.bddl import read_bddl
    import robosuite.utils.transform_utils as T

    task = libero_source.suite_tasks(suite)[task_index]
    target = task_file(out, suite, task)
    bddl_file = libero_source.bddl_path(suite, task)
    spec = read_bddl(bddl_file)
    inits = libero_source.init_states(suite, task)
    env = make_env(bddl_file, camera_size=cfg.camera_size)
    try:
        # Fixture placement is sampled at reset() from numpy's global generator, and fixtures are not part of the
        # recorded states: seed it so the scene (and so the file) is a function of the seed.
        np.random.seed([cfg.seed, task_index])
        env.seed(cfg.seed)
        inner = env.env
        with cameras_off(inner):  # pictures only where they are recorded (sim/rollout_calls.py: the same bytes)
            env.reset()
        body_id = inner.obj_body_id[spec.manipulated]
        problem_info = {"problem_name": env.problem_name, "domain_name": env.domain_name,
                        "language_instruction": env.language_instruction}
        env_args = {"type": 1, "env_name": env.problem_name, "problem_name": env.problem_name,
                    "bddl_file": portable(bddl_file),
                    "env_kwargs": {"robots": ["Panda"], "controller": "OSC_POSE", "control_freq": 20,
                                   "camera_names": ["agentview", "robot0_eye_in_hand"],
                                   "camera_heights": cfg.camera_size, "camera_widths": cfg.camera_size}}
        total_len = 0
        with atomic_path(target) as tmp, h5py.File(tmp, "w", track_order=True) as f:
            grp = f.create_group("data")
            grp.attrs["env_name"] = env.problem_name
            grp.attrs["problem_info"] = json.dumps(problem_info)
            grp.attrs["macros_image_convention"] = "opengl"
            grp.attrs["bddl_file_name"] = portable(bddl_file)
            grp.attrs["bddl_file_content"] = bddl_file.read_text(encoding="utf-8")
            grp.attrs["env_args"] = json.dumps(env_args)
            for d in range(cfg.demos_per_task):
                rng = np.random.default_rng([cfg.seed, task_index, d])
                with cameras_off(inner):
                    obs = env.set_init_state(inits[d % len(inits)])
                env.env.timestep = 0
                points = Waypoints.sample(rng)
                rec = {k: [] for k in ("states", "actions", "agentview_rgb", "eye_in_hand_rgb", "gripper_states",
                                       "joint_states", "ee_states", "robot_states")}
                total = cfg.steps + DROPPED_STEPS
                lift_from = None
                for k in range(total):
                    check()  # a Ctrl-C that a GL context's __del__ swallowed (executors/stopping.py)
                    if lift_from is None and (k - DROPPED_STEPS) / cfg.steps >= 0.75:
                        lift_from = np.array(obs["robot0_eef_pos"])
                    obj_pos = np.array(inner.sim.data.body_xpos[body_id])
                    action = scripted_action(k, total, obs["robot0_eef_pos"], obj_pos, points, lift_from)
                    action[:3] += rng.normal(0.0, 0.02, size=3) * (action[:3] != 0)
                    state = inner.sim.get_state().flatten()
                    obs, _, _, _ = step(env, action, render=k >= DROPPED_STEPS)
                    if k < DROPPED_STEPS:
                        continue
                    rec["states"].append(state)
                    rec["actions"].append(action)
                    rec["agentview_rgb"].append(obs["agentview_image"])
                    rec["eye_in_hand_rgb"].append(obs["robot0_eye_in_hand_image"])
                    rec["gripper_states"].append(obs["robot0_gripper_qpos"])
                    rec["joint_states"].append(obs["robot0_joint_pos"])
                    rec["ee_states"].append(np.hstack([obs["robot0_eef_pos"], T.quat2axisangle(obs["robot0_eef_quat"])]))
                    rec["robot_states"].append(inner.get_robot_state_vector(obs))
                n = len(rec["states"])
                ep = grp.create_group(f"demo_{d}")
                o = ep.create_group("obs")
                ee = np.stack(rec["ee_states"])
                for key in ("gripper_states", "joint_states"):
                    o.create_dataset(key, data=np.stack(rec[key]))
                o.create_dataset("ee_states", data=ee)
                o.create_dataset("ee_pos", data=ee[:, :3])
                o.create_dataset("ee_ori", data=ee[:, 3:])
                o.create_dataset("agentview_rgb", data=np.stack(rec["agentview_rgb"]))
                o.create_dataset("eye_in_hand_rgb", data=np.stack(rec["eye_in_hand_rgb"]))
                states = np.stack(rec["states"])
                ep.create_dataset("actions", data=np.stack(rec["actions"]))
                ep.create_dataset("states", data=states)
                ep.create_dataset("robot_states", data=np.stack(rec["robot_states"]))
                flags = np.zeros(n, dtype=np.uint8)
                flags[-1] = 1
                ep.create_dataset("rewards", data=flags)
                ep.create_dataset("dones", data=flags)
                ep.attrs["num_samples"] = n
                # the recorder's paths, as in LIBERO's released files, but the same in any folder: replay remaps
                # them by their part after /assets/ (sim/scene.py)
                ep.attrs["model_file"] = portable_text(inner.sim.model.get_xml())
                ep.attrs["init_state"] = states[0]
                total_len += n
            grp.attrs["num_demos"] = cfg.demos_per_task
            grp.attrs["total"] = total_len
    finally:
        env.close()
    return {"suite": suite, "task": task, "path": str(target.relative_to(out)), "bytes": target.stat().st_size,
            "sha256": sha256_file(target), "demos": cfg.demos_per_task, "frames": total_len,
            "manipulated": spec.manipulated}


class DemosStage(Stage[DemosConfig]):
    """LIBERO's packaged task files in, one demo HDF5 per task out, and the manifest of them."""

    name = "demos"
    templates = {"demo_file": TASK_FILE, "manifest": MANIFEST}
    unit = "task"

    def plan(self) -> Plan:
        from premover_data.sources import libero as libero_source

        jobs = []
        for suite in self.config.suites:
            tasks = libero_source.suite_tasks(suite)
            for t in self.config.tasks:
                bddl = libero_source.bddl_path(suite, tasks[t])
                jobs.append(self.job(len(jobs), {portable(bddl): sha256_file(bddl)},
                                     {"suite": suite, "task_index": t}))
        return Plan(jobs)

    def run_one(self, job: Job, state) -> ShardResult:
        made = synthesize_task(job.work["suite"], job.work["task_index"], self.config, self.out)
        return self.result(job, made["frames"], [self.out / made["path"]], made=made)

    def finish(self, results: list[ShardResult], run: Run) -> Report:
        """The manifest of the files made (so later stages read them like any other input)."""
        made = sorted((r.stats["made"] for r in results), key=lambda m: m["path"])
        manifest = Manifest(name="embedded-default", benchmark="libero", root=".", split=self.config.split,
                            files=tuple(ManifestFile(m["path"], m["suite"], m["task"], m["bytes"], m["sha256"])
                                        for m in made),
                            source=self.out / MANIFEST)
        manifest.save()
        skipped = sum(r.skipped for r in results)
        return self.conclude(
            results, run, headline=f"{len(results) - skipped} task files made, {skipped} already done, "
                                   f"{sum(r.rows for r in results)} frames; manifest: {manifest.source}",
            info={"manifest": MANIFEST}, report={"files": made})
