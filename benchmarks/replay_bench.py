"""Replay throughput, as ratios measured in one run on the same scenes and frames.

    .venv/bin/python benchmarks/replay_bench.py [--demo-file F] [--frames N]

1. replay's per-frame work against the renderer alone (set state, both cameras' RGB and segmentation): the bound.
2. replay against LIBERO's own env path: OffScreenRenderEnv(camera_segmentations="instance"), set_init_state per
   frame, which renders both cameras and maps segmentation pixel by pixel in Python.
3. `replay --workers 2` against `--workers 1` on the same demo file (end to end, scene compile included).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def timed(fn, repeat: int = 1) -> float:
    start = time.perf_counter()
    for _ in range(repeat):
        fn()
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--demo-file", type=Path, default=None)
    parser.add_argument("--frames", type=int, default=24, help="frames per measurement")
    args = parser.parse_args()

    from premover_data import api
    from premover_data.sim.libero_env import make_env
    from premover_data.sim.render import CAMERA_NAMES
    from premover_data.sources import libero as libero_source
    from premover_data.sources.read import read_demos
    from premover_data.stages import replay as stage
    from premover_data.stages.replay import ReplayConfig

    tmp = Path(tempfile.mkdtemp(prefix="replay-bench-"))
    demo_file = args.demo_file
    if demo_file is None:
        from tests.factories import make_demo_dir

        demo_file = make_demo_dir(tmp / "demos", demos_per_task=2, steps=60)
    demos = read_demos(demo_file, images=False)[0]
    demo = demos[0]
    config = ReplayConfig(frame_stride=max(1, demo.num_steps // args.frames), fidelity_frames=0)
    frames = list(range(0, demo.num_steps, config.frame_stride))
    print(f"demo {demo.episode}: {len(frames)} frames, render {config.render_size} px, both cameras")

    worker = stage.WorkerScene()
    scene = stage.scene_for(worker, demo, config, {})
    renderer = worker.renderer

    def renderer_alone():
        for k in frames:
            scene.set_state(demo.states[k])
            for camera in CAMERA_NAMES.values():
                renderer.rgb_and_segmentation(scene.data, camera)

    renderer_alone()  # warm-up
    bound = timed(renderer_alone)
    ours = timed(lambda: stage.replay_demo(worker, demo, scene, config, None))
    worker.close()

    env = make_env(libero_source.bddl_path(demo.suite, demo.task), camera_size=config.render_size,
                   segmentation="instance")
    env.reset()

    def libero_env_path():
        for k in frames:
            env.set_init_state(demo.states[k])

    libero_env_path()
    libero = timed(libero_env_path)
    env.close()

    n = len(frames)
    print(f"renderer alone      {n / bound:6.2f} frames/s")
    print(f"replay (per frame)  {n / ours:6.2f} frames/s   overhead over the renderer: {ours / bound - 1:+.1%} "
          f"(target <= +10%)")
    print(f"LIBERO env path     {n / libero:6.2f} frames/s   replay / LIBERO: {libero / ours:.2f}x (target >= 1.5x)")

    one = tmp / "w1"
    two = tmp / "w2"
    stride = max(1, config.frame_stride // 2)  # more frames, so the scene compile (once per worker) weighs less
    all_frames = sum(len(range(0, d.num_steps, stride)) for d in demos)
    cfg = ReplayConfig(frame_stride=stride, fidelity_frames=0, demos_per_shard=1)
    t1 = timed(lambda: api.replay(one, cfg, files=[demo_file], workers=1))
    t2 = timed(lambda: api.replay(two, cfg, files=[demo_file], workers=2))
    print(f"replay --workers 1  {all_frames / t1:6.2f} frames/s (end to end, {len(demos)} demos, compile included)")
    print(f"replay --workers 2  {all_frames / t2:6.2f} frames/s   2 workers / 1: {t1 / t2:.2f}x (target >= 1.8x on "
          f"{os.cpu_count()} cores)")


if __name__ == "__main__":
    main()
