"""`replay`: re-render recorded demo states with segmentation and pool target masks onto the patch grid.

Per sampled frame k the recorded state `states[k]` is set (physics is never stepped), both cameras are rendered at
`render_size` (LIBERO's 256 px) in RGB and segmentation, put in the orientation the policy sees, the RGB resized to
`image_size` (224) and PNG-encoded, and each target's instance mask pooled to the 16x16 patch grid. At 256 px one
patch is exactly a 16x16 pixel block, so coverage is an exact pixel count, independent of the RGB's resampling.

Work is sharded by demo: a shard is up to `demos_per_shard` consecutive demos of one file, so a task's scene is
compiled once per shard (and once per worker while consecutive shards share it).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from premover_data import layout
from premover_data.artifacts.frames import image_cell
from premover_data.errors import ConfigError, DemoProblem, SceneError
from premover_data.manifest import LIBERO_SPLIT, VLA_ARENA_SPLIT, split_of
from premover_data.schema import FRAMES, GRID, VIEWS
from premover_data.sim.orientation import ORIENTATIONS, Orientation
from premover_data.stages.base import Job, Plan, Report, Run, ShardResult, Stage, check_choices

RESIZE = "bilinear, half-pixel centres, no antialiasing (cv2.INTER_LINEAR, as torch's F.interpolate bilinear)"


@dataclass(frozen=True)
class ReplayConfig:
    render_size: int = 256  # LIBERO's render resolution for the pi0.5 policies; must be a multiple of 16
    image_size: int = 224  # stored RGB size, the backbone's input
    frame_stride: int = 4  # every 4th recorded step: 5 frames per second of a 20 Hz demo
    mask_threshold: float = 0.25  # a patch is a target patch when at least a quarter of it shows a target
    orientation: Orientation = Orientation.policy  # see sim.orientation
    demos_per_shard: int = 5
    fidelity_frames: int = 3  # re-rendered frames per demo compared with the stored images (0: off)
    fidelity_limit: float = 2.5  # agentview mean absolute difference (0-255) above which a demo is flagged
    asset_roots: tuple[str, ...] = ()  # searched before $PREMOVER_ASSET_ROOTS and the packaged roots
    scene_from: str | None = None  # demos without a model_file: a LIBERO-layout file of the task, or "bddl"

    def __post_init__(self):
        check_choices(self)
        if self.render_size % GRID:
            raise ConfigError(f"render-size {self.render_size} is not a multiple of {GRID}")


@dataclass
class WorkerScene:
    """The scene and renderers a worker keeps between demos and shards of the same task."""

    scene: object = None
    renderer: object = None
    fidelity: dict = field(default_factory=dict)
    borrowed: dict = field(default_factory=dict)  # (file, task) -> model_file of a --scene-from file
    source: str = "recorded"  # how `scene` was built (see scene_for)

    def close(self) -> None:
        for r in [self.renderer, *self.fidelity.values()]:
            if r is not None:
                r.close()
        self.scene, self.renderer, self.fidelity = None, None, {}

    def __enter__(self) -> "WorkerScene":
        return self

    def __exit__(self, *exc) -> None:
        self.close()  # GL contexts left to the interpreter's exit raise EGL errors there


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


GUESSED_POSES = ("borrowed", "bddl")  # scene sources whose fixture poses are not the demo's own


def bddl_scene(demo) -> str:
    """The task's scene as LIBERO builds it from the BDDL (fixture poses of a fresh reset)."""
    import tempfile

    from premover_data.sim.scene import scene_from_bddl

    if demo.benchmark == "libero":
        from premover_data.sources.libero import bddl_path

        return scene_from_bddl(bddl_path(demo.suite, demo.task))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"{demo.task}.bddl"
        path.write_text(demo.bddl or "", encoding="utf-8")
        try:
            return scene_from_bddl(path)
        except Exception as exc:  # LIBERO fails in many ways on objects it lacks: each is this one problem
            raise SceneError(f"LIBERO cannot build this task from its BDDL ({exc.__class__.__name__}: "
                             f"{str(exc).splitlines()[0] if str(exc) else ''}); name a LIBERO-layout file of the "
                             f"task with --scene-from") from None


def borrowed_scene(worker: WorkerScene, source: Path, demo) -> str:
    """The model_file of the first good demo of `source`, a LIBERO-layout file of the same task."""
    from premover_data.sources.demo import iter_demos

    key = (str(source), demo.task)
    if key not in worker.borrowed:
        found = next((d for d in iter_demos(source, images=False) if not isinstance(d, DemoProblem)
                      and d.model_xml is not None), None)
        if found is None:
            raise SceneError(f"--scene-from {source}: no demo with a model_file")
        if found.task != demo.task:
            raise SceneError(f"--scene-from {source} is task {found.task}, not {demo.task}")
        worker.borrowed[key] = found.model_xml
    return worker.borrowed[key]


def scene_xml(worker: WorkerScene, demo, config: ReplayConfig) -> tuple[str, str]:
    """(the XML to build the demo's scene from, where its fixture poses come from)."""
    if demo.model_xml is not None:
        return demo.model_xml, "recorded"
    if config.scene_from is None:
        raise SceneError("the demo stores no model_file (VLA-Arena no-noops): name its scene with --scene-from, a "
                         "LIBERO-layout file of the same task (or bddl: LIBERO's build, guessed fixture poses)")
    if config.scene_from == "bddl":
        return bddl_scene(demo), "bddl"
    return borrowed_scene(worker, Path(config.scene_from), demo), "borrowed"


def scene_for(worker: WorkerScene, demo, config: ReplayConfig, report: dict):
    """The worker's scene re-posed for this demo, compiling a new one when the task changes; LIBERO's own BDDL
    build when the XML cannot be resolved. `report["scene"]` says where the fixture poses come from."""
    from premover_data.sim.render import CameraRenderer
    from premover_data.sim.scene import Scene, apply_body_poses, asset_roots, structure_key

    xml, report["scene"] = scene_xml(worker, demo, config)
    key = structure_key(xml)
    if worker.scene is not None and worker.scene.key == key and worker.renderer.shape[0] == config.render_size:
        worker.scene.for_demo(xml)
        if report["scene"] == "recorded":
            report["scene"] = worker.source  # a LIBERO BDDL build with this demo's poses stays one
        return worker.scene
    worker.close()
    try:
        scene = Scene.from_xml(xml, asset_roots(config.asset_roots))
    except SceneError as exc:
        if demo.benchmark != "libero" or report["scene"] != "recorded":
            raise
        report["scene_note"] = f"built from LIBERO's BDDL ({exc})"
        scene = Scene.from_xml(bddl_scene(demo), asset_roots(config.asset_roots))
        if scene.key == key:
            apply_body_poses(scene.model, xml)
            report["scene"] = "recorded-poses"
        else:
            report["scene"] = "bddl"
            report["scene_note"] += "; fixture poses from a fresh LIBERO reset"
    worker.scene, worker.source = scene, report["scene"]
    worker.renderer = CameraRenderer(scene.model, config.render_size)
    return scene


def fidelity(worker: WorkerScene, demo, scene, config: ReplayConfig) -> dict[str, float]:
    """Mean absolute difference (0-255) between stored observations and re-renders: `states[k + obs_offset]`
    renders `obs[k]` (offset 1, or 0 in no-noops files).

    Measured on synthesized demos: agentview 0.4 to 0.9 for a correctly rebuilt scene, about 5 with one fixture
    moved by 5 cm, 17 with it moved by 30 cm. robosuite renders right after `mj_step`, whose body poses are a
    physics substep older than the stored state, so moving links differ by a pixel or two; the wrist camera moves
    with the arm (up to about 4 on a correct scene), so only the fixed agentview camera is judged."""
    from premover_data.sim.render import CAMERA_NAMES, CameraRenderer

    last = demo.num_steps - 1 - demo.obs_offset  # the last obs whose state is stored
    if not demo.images or config.fidelity_frames <= 0 or last < 0:
        return {}
    ks = sorted(set(np.linspace(0, last, num=min(config.fidelity_frames, last + 1)).round().astype(int).tolist()))
    out = {}
    for view, stored in demo.images.items():
        shape = stored.shape[1:3]
        renderer = worker.fidelity.get(shape)
        if renderer is None:
            renderer = worker.fidelity[shape] = CameraRenderer(scene.model, *shape)
        diffs = []
        for k in ks:
            scene.set_state(demo.states[k + demo.obs_offset])
            image = ORIENTATIONS[Orientation.robosuite](renderer.rgb(scene.data, CAMERA_NAMES[view]))
            diffs.append(np.abs(image.astype(np.int16) - stored[k]).mean())
        out[view] = round(float(np.mean(diffs)), 4)
    return out


def replay_demo(worker: WorkerScene, demo, scene, config: ReplayConfig, split_rule,
                scene_source: str = "recorded") -> tuple[list[dict], dict]:
    """The frame rows of one demo, and its report entry."""
    from premover_data.sim.render import CAMERA_NAMES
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
               "targets": targets, "manipulated": spec.manipulated, "scene": scene_source,
               "state": state_of(scene.data).tolist()}
        for view in VIEWS:
            rgb, seg = worker.renderer.rgb_and_segmentation(scene.data, CAMERA_NAMES[view])
            instances = orient(instance_map(seg, lookup))
            per_target = [patch_coverage(instances == i, GRID) for i in range(len(targets))]
            union = patch_coverage(instances >= 0, GRID)
            mask = union >= config.mask_threshold
            row[f"{view}_image"] = image_cell(encode_png(resize(np.ascontiguousarray(orient(rgb)), config.image_size)))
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
    mad = fidelity(worker, demo, scene, config)
    if mad:
        report["fidelity_mad"] = mad
        report["fidelity_ok"] = mad.get("agentview", 0.0) <= config.fidelity_limit
    return rows, report


class ReplayStage(Stage[ReplayConfig]):
    """Demo files in, frame shards out; a shard is up to `demos_per_shard` consecutive demos of one file."""

    name = "replay"
    schema = FRAMES
    templates = {"shard": layout.SHARD}
    unit = "frame"

    def __init__(self, config: ReplayConfig, out: Path, inputs: list[tuple[Path, str]],
                 split_rule: dict[str, tuple[int, int]] | None = None):
        super().__init__(config, out)
        self.inputs = [(Path(p), digest) for p, digest in inputs]
        self.split_rule = split_rule  # None: each benchmark's own

    def plan(self) -> Plan:
        """Shards over the inputs in order; files that cannot be opened become problems, not shards."""
        import h5py

        from premover_data.sources.demo import sorted_demo_keys

        from premover_data.io import sha256_file

        source = self.config.scene_from
        if source not in (None, "bddl") and not Path(source).is_file():
            raise ConfigError(f"--scene-from {source}: no such file (a LIBERO-layout demo file of the task, or bddl)")
        scene_input = {source: sha256_file(source)} if source not in (None, "bddl") else {}
        jobs, problems = [], []
        for path, digest in self.inputs:
            try:
                with h5py.File(path, "r") as f:
                    keys = sorted_demo_keys(f["data"])
                    lengths = {k: f["data"][k]["states"].shape[0] if "states" in f["data"][k] else 0 for k in keys}
            except (OSError, KeyError, ValueError) as exc:
                problems.append(DemoProblem(path, None, f"cannot plan: {str(exc).splitlines()[0]}"))
                continue
            step = self.config.demos_per_shard
            for start in range(0, len(keys), step):
                chunk = keys[start:start + step]
                frames = sum(-(-lengths[k] // self.config.frame_stride) for k in chunk)
                jobs.append(self.job(len(jobs), {str(path): digest, **scene_input},
                                     {"file": str(path), "keys": chunk, "split": self.split_rule}, size=frames))
        return Plan(jobs, tuple(problems))

    def worker(self) -> WorkerScene:
        return WorkerScene()

    def run_one(self, job: Job, worker: WorkerScene) -> ShardResult:
        """Replay one shard's demos; bad demos are reported and skipped."""
        from premover_data.sources.demo import iter_demos

        rows, demos, problems = [], [], []
        for item in iter_demos(job.work["file"], images=self.config.fidelity_frames > 0, keys=job.work["keys"]):
            if isinstance(item, DemoProblem):
                problems.append(item)
                continue
            report: dict = {}
            try:
                scene = scene_for(worker, item, self.config, report)
                demo_rows, demo_report = replay_demo(worker, item, scene, self.config, job.work["split"],
                                                     report["scene"])
            except SceneError as exc:
                problems.append(DemoProblem(item.path, item.demo_key, str(exc)))
                continue
            rows += demo_rows
            if report["scene"] in GUESSED_POSES:
                report["warning"] = (f"{item.path}: {item.demo_key}: {len(demo_rows)} frames in a {report['scene']} "
                                     f"scene ({self.config.scene_from}): its fixture poses are not this demo's "
                                     f"(frames flagged in the `scene` column)")
            demos.append({**report, **demo_report})
        return self.result(job, len(rows), [self.write_rows(job, rows)], problems, demos=demos)

    def finish(self, results: list[ShardResult], run: Run) -> Report:
        demos = [d for r in results for d in r.stats["demos"]]
        rows, skipped = sum(r.rows for r in results), sum(r.skipped for r in results)
        guessed = [d for d in demos if d["scene"] in GUESSED_POSES]
        return self.conclude(
            results, run, headline=f"{rows} frames from {len(demos)} demos in {len(results)} shards ({skipped} "
                                   f"already done), {run.rate:.2f} frames/s; report: {self.out / layout.REPORT}",
            info={"split_rule": self.split_rule, "resize": RESIZE}, warnings=[d["warning"] for d in guessed],
            report={"demos": len(demos), "flagged_fidelity": [d["episode"] for d in demos
                                                              if d.get("fidelity_ok") is False],
                    "frames_with_guessed_fixture_poses": sum(d["frames"] for d in guessed), "per_demo": demos})
