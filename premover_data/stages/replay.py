"""`replay`: re-render recorded demo states with segmentation and pool target masks onto the patch grid.

Per sampled frame k the recorded state `states[k]` is set (physics is never stepped), both cameras are rendered at
`render_size` (LIBERO's 256 px) in RGB and segmentation, put in the orientation the policy sees, the RGB resized to
`image_size` (224) and PNG-encoded, and each target's instance mask pooled to the 16x16 patch grid. At 256 px one
patch is exactly a 16x16 pixel block, so coverage is an exact pixel count, independent of the RGB's resampling.

Work is sharded by demo: a shard is up to `demos_per_shard` consecutive demos of one file, so a task's scene is
compiled once per shard (and once per worker while consecutive shards share it).
"""

from __future__ import annotations

import atexit
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from premover_data import __version__
from premover_data.io import config_hash
from premover_data.manifest import LIBERO_SPLIT, VLA_ARENA_SPLIT, split_of
from premover_data.schema import FRAMES, GRID, VIEWS
from premover_data.stages.base import shard_done, write_parquet_shard

RESIZE = "bilinear, half-pixel centres, no antialiasing (cv2.INTER_LINEAR, as torch's F.interpolate bilinear)"


@dataclass(frozen=True)
class ReplayConfig:
    render_size: int = 256  # LIBERO's render resolution for the pi0.5 policies; must be a multiple of 16
    image_size: int = 224  # stored RGB size, the backbone's input
    frame_stride: int = 4  # every 4th recorded step: 5 frames per second of a 20 Hz demo
    mask_threshold: float = 0.25  # a patch is a target patch when at least a quarter of it shows a target
    orientation: str = "policy"  # policy | upright | robosuite (see sim.render.ORIENTATIONS)
    demos_per_shard: int = 5
    fidelity_frames: int = 3  # re-rendered frames per demo compared with the stored images (0: off)
    fidelity_limit: float = 2.5  # agentview mean absolute difference (0-255) above which a demo is flagged


@dataclass(frozen=True)
class ShardJob:
    shard: int
    path: Path
    sha256: str
    keys: tuple[str, ...]
    frames: int  # planned frame count, for progress
    split_rule: dict[str, tuple[int, int]] | None  # None: the benchmark's own rule
    config: ReplayConfig
    out: Path

    @property
    def fingerprint(self) -> str:
        return config_hash({"config": asdict(self.config), "input": self.sha256, "keys": self.keys,
                            "split": self.split_rule, "schema": FRAMES.version, "version": __version__})


@dataclass
class WorkerScene:
    """The scene and renderers a worker keeps between demos and shards of the same task."""

    scene: object = None
    renderer: object = None
    fidelity: dict = field(default_factory=dict)

    def close(self) -> None:
        for r in [self.renderer, *self.fidelity.values()]:
            if r is not None:
                r.close()
        self.scene, self.renderer, self.fidelity = None, None, {}


_WORKER = WorkerScene()
atexit.register(_WORKER.close)  # GL contexts freed at interpreter exit raise EGL errors


def plan(files: list[tuple[Path, str]], config: ReplayConfig, out: Path,
         split_rule: dict[str, tuple[int, int]] | None = None) -> tuple[list[ShardJob], list[dict]]:
    """Shards over (path, sha256) inputs in order; files that cannot be opened become problems, not shards."""
    import h5py

    from premover_data.sources.demo import sorted_demo_keys

    jobs, problems = [], []
    for path, digest in files:
        try:
            with h5py.File(path, "r") as f:
                keys = sorted_demo_keys(f["data"])
                lengths = {k: f["data"][k]["states"].shape[0] if "states" in f["data"][k] else 0 for k in keys}
        except (OSError, KeyError) as exc:
            problems.append({"file": str(path), "demo": None, "problem": f"cannot plan: {str(exc).splitlines()[0]}"})
            continue
        for start in range(0, len(keys), config.demos_per_shard):
            chunk = tuple(keys[start:start + config.demos_per_shard])
            frames = sum(-(-lengths[k] // config.frame_stride) for k in chunk)
            jobs.append(ShardJob(len(jobs), Path(path), digest, chunk, frames, split_rule, config, out))
    return jobs, problems


def default_split_rule(benchmark: str) -> dict[str, tuple[int, int]]:
    return VLA_ARENA_SPLIT if benchmark == "vla_arena" else LIBERO_SPLIT


def encode_png(rgb: np.ndarray) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".png", np.ascontiguousarray(rgb[..., ::-1]))
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def resize(rgb: np.ndarray, size: int) -> np.ndarray:
    import cv2

    if rgb.shape[0] == size and rgb.shape[1] == size:
        return rgb
    return cv2.resize(rgb, (size, size), interpolation=cv2.INTER_LINEAR)


def scene_for(demo, config: ReplayConfig, report: dict):
    """The worker's scene re-posed for this demo, compiling a new one when the task changes; LIBERO's own BDDL
    build when the XML cannot be resolved."""
    from premover_data.sim.render import CameraRenderer
    from premover_data.sim.scene import Scene, SceneError, apply_body_poses, scene_from_bddl, structure_key

    if demo.model_xml is None:
        raise SceneError("the demo stores no model_file (VLA-Arena no-noops): replay a LIBERO-layout file of the "
                         "same task instead")
    key = structure_key(demo.model_xml)
    if _WORKER.scene is not None and _WORKER.scene.key == key and _WORKER.renderer.shape[0] == config.render_size:
        _WORKER.scene.for_demo(demo.model_xml)
        return _WORKER.scene
    _WORKER.close()
    try:
        scene = Scene.from_xml(demo.model_xml)
    except SceneError as exc:
        if demo.benchmark != "libero":
            raise
        from premover_data.sources.libero import bddl_path

        report["scene"] = f"built from LIBERO's BDDL ({exc})"
        scene = Scene.from_xml(scene_from_bddl(bddl_path(demo.suite, demo.task)))
        if scene.key == key:
            apply_body_poses(scene.model, demo.model_xml)
        else:
            report["scene"] += "; fixture poses from a fresh LIBERO reset"
    _WORKER.scene = scene
    _WORKER.renderer = CameraRenderer(scene.model, config.render_size)
    return scene


def fidelity(demo, scene, config: ReplayConfig) -> dict[str, float]:
    """Mean absolute difference (0-255) between stored observations and re-renders: `states[k+1]` renders `obs[k]`.

    Measured on synthesized demos: agentview 0.4 to 0.9 for a correctly rebuilt scene, about 5 with one fixture
    moved by 5 cm, 17 with it moved by 30 cm. robosuite renders right after `mj_step`, whose body poses are a
    physics substep older than the stored state, so moving links differ by a pixel or two; the wrist camera moves
    with the arm (up to about 4 on a correct scene), so only the fixed agentview camera is judged."""
    from premover_data.sim.render import CAMERA_NAMES, ORIENTATIONS, CameraRenderer

    if not demo.images or config.fidelity_frames <= 0 or demo.num_steps < 2:
        return {}
    ks = sorted(set(np.linspace(0, demo.num_steps - 2, num=min(config.fidelity_frames, demo.num_steps - 1))
                    .round().astype(int).tolist()))
    out = {}
    for view, stored in demo.images.items():
        shape = stored.shape[1:3]
        renderer = _WORKER.fidelity.get(shape)
        if renderer is None:
            renderer = _WORKER.fidelity[shape] = CameraRenderer(scene.model, *shape)
        diffs = []
        for k in ks:
            scene.set_state(demo.states[k + 1])
            image = ORIENTATIONS["robosuite"](renderer.rgb(scene.data, CAMERA_NAMES[view]))
            diffs.append(np.abs(image.astype(np.int16) - stored[k]).mean())
        out[view] = round(float(np.mean(diffs)), 4)
    return out


def replay_demo(demo, scene, config: ReplayConfig, split_rule) -> tuple[list[dict], dict]:
    """The frame rows of one demo, and its report entry."""
    from premover_data.sim.render import CAMERA_NAMES, ORIENTATIONS
    from premover_data.sim.robot import PolicyState
    from premover_data.sim.segmentation import geom_instance_lookup, instance_map, patch_coverage
    from premover_data.sources.bddl import parse_bddl

    scene.check_states(demo.states)
    spec = parse_bddl(demo.bddl)
    targets = list(spec.targets)
    lookup = geom_instance_lookup(scene.model, targets)
    found = set(lookup[lookup >= 0].tolist())
    missing = [t for i, t in enumerate(targets) if i not in found]
    state_of = PolicyState(scene.model)
    orient = ORIENTATIONS[config.orientation]
    split = split_of(demo.demo_index, split_rule or default_split_rule(demo.benchmark))
    rows, empty = [], {view: 0 for view in VIEWS}
    for k in range(0, demo.num_steps, config.frame_stride):
        scene.set_state(demo.states[k])
        row = {"frame_key": f"{demo.episode}/{k:05d}", "episode": demo.episode, "benchmark": demo.benchmark,
               "suite": demo.suite, "task": demo.task, "demo_index": demo.demo_index, "split": split,
               "frame_index": k, "num_steps": demo.num_steps, "instruction": demo.instruction,
               "bddl_language": demo.bddl_language, "stored_instruction": demo.stored_instruction,
               "targets": targets, "manipulated": spec.manipulated, "state": state_of(scene.data).tolist()}
        for view in VIEWS:
            rgb, seg = _WORKER.renderer.rgb_and_segmentation(scene.data, CAMERA_NAMES[view])
            instances = orient(instance_map(seg, lookup))
            per_target = [patch_coverage(instances == i, GRID) for i in range(len(targets))]
            union = patch_coverage(instances >= 0, GRID)
            mask = union >= config.mask_threshold
            row[f"{view}_image"] = encode_png(resize(np.ascontiguousarray(orient(rgb)), config.image_size))
            row[f"{view}_coverage"] = union.astype(np.float16)
            row[f"{view}_mask"] = mask
            row[f"{view}_target_coverage"] = [c.astype(np.float16) for c in per_target]
            row[f"{view}_target_visible"] = [bool(c.any()) for c in per_target]
            row[f"{view}_empty"] = not mask.any()
            empty[view] += int(not mask.any())
        rows.append(row)
    report = {"episode": demo.episode, "frames": len(rows), "empty_masks": empty, "split": split}
    if missing:
        report["targets_not_in_scene"] = missing
    if spec.unresolved_targets:
        report["unresolved_targets"] = list(spec.unresolved_targets)
    mad = fidelity(demo, scene, config)
    if mad:
        report["fidelity_mad"] = mad
        report["fidelity_ok"] = mad.get("agentview", 0.0) <= config.fidelity_limit
    return rows, report


def run_shard(job: ShardJob) -> dict:
    """Replay one shard's demos into `shard-NNNNN.parquet`; bad demos are reported and skipped."""
    from premover_data.sim.scene import SceneError
    from premover_data.sources.demo import DemoProblem, iter_demos

    done = shard_done(job.out, job.shard, job.fingerprint)
    if done is not None:
        return {**done, "skipped": True}
    rows, demos, problems = [], [], []
    for item in iter_demos(job.path, images=job.config.fidelity_frames > 0, keys=job.keys):
        if isinstance(item, DemoProblem):
            problems.append({"file": str(item.path), "demo": item.demo, "problem": item.problem})
            continue
        report: dict = {}
        try:
            scene = scene_for(item, job.config, report)
            demo_rows, demo_report = replay_demo(item, scene, job.config, job.split_rule)
        except SceneError as exc:
            problems.append({"file": str(item.path), "demo": item.demo_key, "problem": str(exc)})
            continue
        rows += demo_rows
        demos.append({**report, **demo_report})
    record = write_parquet_shard(job.out, job.shard, FRAMES, rows, job.fingerprint, asdict(job.config),
                                 {str(job.path): job.sha256}, file=str(job.path), keys=list(job.keys),
                                 rows=len(rows), demos=demos, problems=problems)
    return {**record, "skipped": False}


def close_worker() -> None:
    _WORKER.close()
