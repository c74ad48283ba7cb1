"""`replay`: re-render recorded demo states with segmentation and pool target masks onto the patch grid.

Per sampled frame k the recorded state `states[k]` is set (physics is never stepped), both cameras are rendered at
`render_size` (LIBERO's 256 px) in RGB and segmentation, put in the orientation the policy sees, the RGB resized to
`image_size` (224) and PNG-encoded, and each target's instance mask pooled to the 16x16 patch grid. At 256 px one
patch is exactly a 16x16 pixel block, so coverage is an exact pixel count, independent of the RGB's resampling.

Work is sharded by demo: a shard is up to `demos_per_shard` consecutive demos of one file, so a task's scene is
compiled once per shard (and once per worker while consecutive shards share it).
"""

from __future__ import annotations

import contextlib
from collections import Counter
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from premover_data import parameters, paths
from premover_data.artifacts.frames import encode_png, image_cell
from premover_data.benchmarks import benchmark
from premover_data.errors import ConfigError, DemoProblem, SceneError
from premover_data.executors.stopping import check
from premover_data.io import portable, sha256_file
from premover_data.language.prefixes import PREFIXES_PER_FRAME
from premover_data.paper import V2_FRAMES_PER_DEMO, V2_PREFIXES_PER_FRAME
from premover_data.manifest import (LIBERO_SPLIT, SPLITS, UNASSIGNED, VLA_ARENA_SPLIT, benchmark_split, parse_splits,
                                    rule_text, select, split_of)
from premover_data.parameters import param
from premover_data.recipes import Recipe, frame_phase, grasp_step
from premover_data.schema import BYTES_PER_ELEMENT, GRID, PATCHES, VIEWS
from premover_data.stages.base import Job, Plan, Report, Run, ShardResult, Stage
from premover_data.transforms.orientation import Orientation
from premover_data.transforms.resize import DESCRIPTIONS, Resize
from premover_data.transforms.steps import ROBOT_STATE, policy_images, policy_masks



@dataclass(frozen=True)
class ReplayConfig:
    render_size: int = param(256, "Render resolution (LIBERO's 256 for the pi0.5 policies; a multiple of 16).")
    image_size: int = param(224, "Stored RGB size, the backbone's input.")
    frame_stride: int = param(4, "Replay every N-th recorded step (4: 5 frames per second of a 20 Hz demo).", min=1)
    mask_threshold: float = param(0.25, "Patch coverage at which a patch is a target patch.")
    orientation: Orientation = param(Orientation.policy, "policy (robosuite's obs rotated 180 degrees, as pi0.5's "
                                                         "LIBERO policies see it), upright or robosuite.")
    resize: Resize = param(Resize.openpi, "256 -> 224 as the checkpoint's prompt format was trained: openpi (PIL "
                                          "bilinear, antialiased, as openpi's LIBERO client) or lerobot (bilinear "
                                          "without antialiasing, as LeRobot's pi05). Recorded in meta/info.json; "
                                          "cache-hidden warns on a mismatch.")
    demos_per_shard: int = param(5, "Demos per Parquet shard.", min=1)
    fidelity_frames: int = param(3, "Frames per demo re-rendered against the stored images (0: off).", min=0)
    fidelity_limit: float = param(2.5, "Agentview mean absolute difference (0-255) above which a demo is flagged.")
    asset_roots: tuple[str, ...] = param((), "A folder of assets (the part of a recorded path after /assets/) "
                                             "searched before $PREMOVER_ASSET_ROOTS and the packaged roots, e.g. "
                                             "VLA-Arena's asset tree; repeatable.", flag="--asset-root", repeat=True)
    scene_from: str | None = param(None, "For demos that store no model_file (VLA-Arena no-noops): a LIBERO-layout "
                                         "file of the same task whose scene to borrow, or bddl (LIBERO's build from "
                                         "the BDDL); such frames are flagged.")
    keep_guessed_poses: bool = param(True, "Keep (flagged in the `scene` column) or drop the frames of scenes "
                                           "whose fixture poses are not the demo's (--scene-from, a LIBERO reset).")
    splits: tuple[str, ...] = parameters.splits()
    recipe: Recipe = parameters.recipe()

    def __post_init__(self):
        parameters.check(self)
        parse_splits(self.splits)
        if self.render_size % GRID:
            raise ConfigError(f"render-size {self.render_size} is not a multiple of {GRID}")


@dataclass
class WorkerScene(contextlib.AbstractContextManager):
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

    def __exit__(self, *exc) -> None:
        self.close()  # GL contexts left to the interpreter's exit raise EGL errors there


def demo_split(demo, split_rule) -> str:
    """The demo's split under the manifest's rule, else its benchmark's own."""
    return split_of(demo.demo_index, split_rule or benchmark_split(demo.benchmark))


def projection(demos: int, kept: str, frames: int, sampled: int | None = None) -> str:
    """What the replay will make, and what the cache of it would take at pi05's full size (width 2048, bfloat16,
    two views' 512 image tokens plus ~12 prefix tokens per pair). `sampled`: the frames v2's prefixes keep (<= 16 a
    demo, <= 8 prefixes each), whose cache is that per stored layer."""
    pairs = frames * PREFIXES_PER_FRAME if sampled is None else sampled * V2_PREFIXES_PER_FRAME
    full_size, v2 = pairs * (2 * PATCHES + 12) * 2048 * BYTES_PER_ELEMENT["bfloat16"], sampled is not None
    return (f"{demos} demos{kept}: {frames} frames, " + (f"of which recipe v2's prefixes keep {sampled}: at most "
            if v2 else "") + f"{pairs} (frame, prefix) pairs; a full-size pi05 bf16 cache of them: "
            f"{full_size / 2**30:.1f} GiB" + (" per stored layer" if v2 else ""))


GUESSED_POSES = ("borrowed", "bddl")  # scene sources whose fixture poses are not the demo's own


def bddl_scene(demo) -> str:
    """The task's scene as LIBERO builds it from the BDDL (fixture poses of a fresh reset)."""
    import tempfile

    from premover_data.sim.scene import scene_from_bddl

    with tempfile.TemporaryDirectory() as tmp:
        path = benchmark(demo.benchmark).bddl_file(demo.suite, demo.task)  # LIBERO's packaged task file
        if path is None:
            path = Path(tmp) / f"{demo.task}.bddl"
            path.write_text(demo.bddl or "", encoding="utf-8")
        if not path.is_file():
            raise SceneError(f"LIBERO has no task {demo.suite}/{demo.task} to build the scene from")
        try:
            return scene_from_bddl(path)
        except Exception as exc:  # LIBERO fails in many ways on tasks and objects it lacks: each is this problem
            raise SceneError(f"LIBERO cannot build this task from its BDDL ({exc.__class__.__name__}: "
                             f"{str(exc).splitlines()[0] if str(exc) else ''}); name a LIBERO-layout file of the "
                             f"task with --scene-from") from None


def borrowed_scene(worker: WorkerScene, source: Path, demo) -> str:
    """The model_file of the first good demo of `source`, a LIBERO-layout file of the same task."""
    from premover_data.sources.read import iter_demos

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
        if not benchmark(demo.benchmark).packaged_bddl or report["scene"] != "recorded":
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


def transforms(config: ReplayConfig):
    """A MuJoCo render's pixels and its per-pixel maps as the policy sees them (transforms/steps.py)."""
    return (policy_images(config.image_size, config.resize, config.orientation, rendered=True),
            policy_masks(config.orientation))


def replay_demo(worker: WorkerScene, demo, scene, config: ReplayConfig, split_rule,
                scene_source: str = "recorded") -> tuple[list[dict], dict]:
    """The frame rows of one demo, and its report entry."""
    from premover_data.sim.fidelity import fidelity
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
    to_policy, mask_frame = transforms(config)
    split = demo_split(demo, split_rule)
    rows, empty = [], {view: 0 for view in VIEWS}
    v2 = config.recipe.regions  # recipes.py: every instance's coverage, the phase of each frame
    if v2:
        every = geom_instance_lookup(scene.model, list(spec.instances))
        grasp, destination = grasp_step(demo.actions), spec.destination
    for k in range(0, demo.num_steps, config.frame_stride):
        check()  # a Ctrl-C that a GL context's __del__ swallowed (executors/stopping.py)
        scene.set_state(demo.states[k])
        row = {"frame_key": f"{demo.episode}/{k:05d}", "episode": demo.episode, "benchmark": demo.benchmark,
               "suite": demo.suite, "task": demo.task, "demo_index": demo.demo_index, "split": split,
               "frame_index": k, "num_steps": demo.num_steps, "instruction": demo.instruction,
               "bddl_language": demo.bddl_language, "stored_instruction": demo.stored_instruction,
               "targets": targets, "manipulated": spec.manipulated, "scene_instances": list(spec.instances),
               "scene_categories": list(spec.instances.values()), "scene": scene_source,
               "state": state_of(scene.data).tolist()}
        if v2:
            row.update(destination=destination, grasp_step=grasp, phase=frame_phase(k, grasp, destination))
        for view in VIEWS:
            rgb, seg = worker.renderer.rgb_and_segmentation(scene.data, CAMERA_NAMES[view])
            instances = mask_frame(instance_map(seg, lookup))
            per_target = [patch_coverage(instances == i, GRID) for i in range(len(targets))]
            union = patch_coverage(instances >= 0, GRID)
            mask = union >= config.mask_threshold
            row[f"{view}_image"] = image_cell(encode_png(to_policy(rgb)))
            row[f"{view}_coverage"] = union.astype(np.float16)
            row[f"{view}_mask"] = mask
            row[f"{view}_target_coverage"] = [c.astype(np.float16) for c in per_target]
            row[f"{view}_target_visible"] = [bool(c.any()) for c in per_target]
            row[f"{view}_empty"] = not mask.any()
            if v2:
                ids = mask_frame(instance_map(seg, every))
                row[f"{view}_instance_coverage"] = [patch_coverage(ids == i, GRID).astype(np.float16)
                                                    for i in range(len(spec.instances))]
            empty[view] += int(not mask.any())
        rows.append(row)
    report = {"episode": demo.episode, "frames": len(rows), "empty_masks": empty, "split": split}
    never = {view: [t for i, t in enumerate(targets) if not any(r[f"{view}_target_visible"][i] for r in rows)]
             for view in VIEWS}
    never = {view: names for view, names in never.items() if names}
    if never:
        report["targets_never_visible"] = never
    if missing:
        report["targets_not_in_scene"] = missing
    if v2:
        report.update(grasp_step=grasp, destination=destination)
    if spec.unresolved_targets:
        report["unresolved_targets"] = list(spec.unresolved_targets)
    mad = fidelity(worker.fidelity, demo, scene, config.fidelity_frames)
    if mad:
        report["fidelity_mad"] = mad
        report["fidelity_ok"] = mad.get("agentview", 0.0) <= config.fidelity_limit
    return rows, report


class ReplayStage(Stage[ReplayConfig]):
    """Demo files in, frame shards out; a shard is up to `demos_per_shard` consecutive demos of one file."""

    name = "replay"

    @property
    def schema(self):
        return self.config.recipe.frames_schema()
    templates = {"shard": paths.SHARD}
    unit = "frame"

    def __init__(self, config: ReplayConfig, out: Path, manifest: Path | None = None, files: list[Path] = ()):
        """A manifest's files (refusing those changed since pinned), else those given; the asset roots resolved."""
        from premover_data.manifest import manifest_inputs
        from premover_data.sim.scene import user_asset_roots

        super().__init__(replace(config, asset_roots=user_asset_roots(config.asset_roots)), out)
        inputs, self.split_rule, refused = manifest_inputs(manifest, list(files))  # split_rule None: the benchmark's
        self.inputs = [(Path(p), digest) for p, digest in inputs]
        self.refused, self.manifest = tuple(refused), manifest  # manifest: where split_rule comes from

    def plan(self) -> Plan:
        """Every input read and checked first (no images): file- and demo-level problems are reported here, once,
        and only good demos are planned, in shards over the inputs in order. A file repeating another's episodes
        (the same task twice) is refused."""
        from premover_data.sources.read import iter_demos

        source = self.config.scene_from
        if source not in (None, "bddl") and not Path(source).is_file():
            raise ConfigError(f"--scene-from {source}: no such file (a LIBERO-layout demo file of the task, or bddl)")
        scene_input = {portable(source): sha256_file(source)} if source not in (None, "bddl") else {}
        jobs, problems, seen, found, per_split, sampled = [], list(self.refused), {}, 0, Counter(), 0
        splits = parse_splits(self.config.splits)
        for path, digest in self.inputs:
            demos = []
            for item in iter_demos(path, images=False):
                (problems if isinstance(item, DemoProblem) else demos).append(item)
            repeated = [d.episode for d in demos if d.episode in seen]
            if repeated:
                problems.append(DemoProblem(path, None, f"repeats {len(repeated)} episodes of {seen[repeated[0]]} "
                                                        f"(e.g. {repeated[0]}): give each task's file once"))
                continue
            seen.update((d.episode, path) for d in demos)
            found += len(demos)
            demos = select(demos, splits, lambda d: (d.episode.rsplit("/", 1)[0], demo_split(d, self.split_rule),
                                                     d.demo_index))
            per_split.update(Counter(demo_split(d, self.split_rule) for d in demos))
            step = self.config.demos_per_shard
            for start in range(0, len(demos), step):
                chunk = demos[start:start + step]
                per_demo = [-(-d.num_steps // self.config.frame_stride) for d in chunk]
                sampled += sum(min(n, V2_FRAMES_PER_DEMO) for n in per_demo)  # what v2's prefixes keep
                jobs.append(self.job(len(jobs), {portable(path): digest, **scene_input},
                                     {"file": portable(path), "keys": [d.demo_key for d in chunk],
                                      "split": self.split_rule}, size=sum(per_demo)))
        demos, frames = sum(len(j.work["keys"]) for j in jobs), sum(j.size for j in jobs)
        kept = f" of {found} (--splits {','.join(self.config.splits)})" if splits else ""
        return Plan(jobs, tuple(problems), notes=(projection(demos, kept, frames,
                                                             sampled if self.config.recipe.regions else None),
                                                  self.split_note(per_split, splits, found)))

    def split_note(self, per_split: dict[str, int], splits: dict, found: int) -> str:
        """What each split gets; with a manifest, a split that is kept (every split of its rule when --splits names
        none) but gets no demo stops the run here, naming the manifest key to change."""
        counts = ", ".join(f"{per_split.get(name, 0)} {name}" for name in (*SPLITS, UNASSIGNED)
                           if name in per_split or name in (self.split_rule or SPLITS))
        if self.split_rule is None:
            return (f"no manifest, so each benchmark's own split rule (LIBERO: {rule_text(LIBERO_SPLIT)}; VLA-Arena: "
                    f"{rule_text(VLA_ARENA_SPLIT)}): {counts}; --manifest chooses the rule")
        for name in splits or self.split_rule:
            if found and not per_split.get(name):
                bounds = self.split_rule.get(name)
                raise ConfigError(f"{self.manifest}: split.{name} ({'demos %d-%d' % bounds if bounds else 'absent'})"
                                  f" gives no demo of these files ({counts}): change split.{name} there, or drop "
                                  f"{name} from --splits")
        return f"split rule of {self.manifest} ({rule_text(self.split_rule)}): {counts}"

    def worker(self) -> WorkerScene:
        return WorkerScene()

    def run_one(self, job: Job, worker: WorkerScene) -> ShardResult:
        """Replay one shard's demos; bad demos are reported and skipped."""
        from premover_data.sources.read import iter_demos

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
            notes = [f"{item.path}: {item.demo_key}: {', '.join(names)} never in the {view} view "
                     f"({len(demo_rows)} frames): empty masks, flagged `{view}_empty`"
                     for view, names in demo_report.get("targets_never_visible", {}).items()]
            if report["scene"] in GUESSED_POSES:
                kept = self.config.keep_guessed_poses
                origin = self.config.scene_from or "a fresh LIBERO reset"
                notes.append(f"{item.path}: {item.demo_key}: {len(demo_rows)} frames in a {report['scene']} scene "
                             f"({origin}): its fixture poses are not this demo's; "
                             + ("kept, flagged in the `scene` column" if kept else "dropped (--no-keep-guessed-poses)"))
                if not kept:
                    demo_report["frames"], demo_rows = 0, []
            rows += demo_rows
            demos.append({**report, **demo_report, "warnings": notes})
        return self.result(job, len(rows), [self.write_rows(job, rows)], problems, demos=demos)

    def finish(self, results: list[ShardResult], run: Run) -> Report:
        demos = [d for r in results for d in r.stats["demos"]]
        images, masks = transforms(self.config)
        rows, skipped = sum(r.rows for r in results), sum(r.skipped for r in results)
        guessed = [d for d in demos if d["scene"] in GUESSED_POSES]
        never = [d for d in demos if d.get("targets_never_visible")]
        flagged = [d["episode"] for d in demos if d.get("fidelity_ok") is False]
        return self.conclude(
            results, run, headline=f"{rows} frames from {len(demos)} demos in {len(results)} shards ({skipped} "
                                   f"already done), {run.rate:.2f} frames/s; report: {self.out / paths.REPORT}",
            info={"split_rule": self.split_rule,
                  "resize": {"method": str(self.config.resize), "how": DESCRIPTIONS[self.config.resize]},
                  "transforms": {"image": images.describe(), "mask": masks.describe(),
                                 "state": ROBOT_STATE.describe()}}, warnings=[w for d in demos for w in d["warnings"]],
            report={"demos": len(demos), "flagged_fidelity": flagged,
                    "frames_with_guessed_fixture_poses": sum(d["frames"] for d in guessed),
                    "demos_with_a_target_never_visible": len(never), "per_demo": demos})
