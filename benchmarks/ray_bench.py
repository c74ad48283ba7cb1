"""cache-hidden on Ray: the executor's pool of actors, each loading the backbone once, against a Ray task per job
that loads it for its one job (the executor before actors), on the same local Ray, shards and checkpoint, in one
run; the outputs are checked equal. Then what one load costs, and what the actors save per shard at the real
pipelines' shard sizes.

    .venv/bin/python benchmarks/ray_bench.py [--frames data/frames --prefixes data/prefixes --checkpoint data/backbone]
    .venv/bin/python benchmarks/ray_bench.py --full-size-load   # also a full-size random-init pi05 from disk

--full-size-load writes a full-size random-init pi05 checkpoint (LeRobot's save_pretrained, float32: about 16.5 GB)
to a temporary folder, loads it as a cache-hidden worker does (`open_prefix`, every parameter checked), and deletes
it; it needs about 17 GB of memory and of disk.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

# The real pipelines' shard (pipelines/*/params.yaml, docs/scale.md): 5 demos per shard (replay's default), LIBERO's
# mean demo length of about 150 steps (docs/scale.md), every 4th step, 4 prefixes per frame.
REAL_SHARD_PAIRS = 5 * 150 // 4 * 4
GPU_PAIRS_PER_SECOND = 200.0  # DESIGN.md: the ceiling of one H100 for a full-size pi05 at layer 12


def _load_per_job(stage, job):
    from premover_data.stages.base import execute

    with stage.worker() as state:
        return execute(stage, state, job)


def compare(args) -> None:
    import ray

    from premover_data.executors import RayOptions
    from premover_data.executors.ray import connect, run_ray
    from premover_data.io import sha256_file
    from premover_data.stages.base import execute
    from premover_data.stages.cache_hidden import CacheConfig, CacheStage

    config = CacheConfig(checkpoint=args.checkpoint, batch_size=args.batch_size, device="cpu")
    connect(None)
    per_job = ray.remote(num_cpus=1)(_load_per_job)
    times: dict[str, list[float]] = {"actors": [], "per job": []}
    with tempfile.TemporaryDirectory() as tmp:
        for repeat in range(args.repeats):
            outs = {}
            for mode in ("actors", "per job"):
                stage = CacheStage(config, Path(tmp) / f"{mode}-{repeat}", args.frames, args.prefixes)
                jobs = stage.plan().jobs
                stage.out.mkdir(parents=True, exist_ok=True)
                start = time.perf_counter()
                if mode == "actors":
                    results = list(run_ray(execute, stage, jobs, RayOptions(actors=args.workers), {}))
                else:
                    results = ray.get([per_job.remote(stage, job) for job in jobs])
                times[mode].append(time.perf_counter() - start)
                outs[mode] = {f: sha256_file(stage.out / f) for r in results for f in r.files}
            assert outs["actors"] == outs["per job"], "the two executors wrote different bytes"
    pairs = sum(r.rows for r in results)
    best = {mode: min(t) for mode, t in times.items()}
    print(f"cache-hidden on a local Ray, {len(jobs)} shards, {pairs} pairs, {args.workers} workers, tiny pi05, "
          f"best of {args.repeats}")
    for mode, seconds in best.items():
        print(f"  {mode:8s} {seconds:7.2f} s   {pairs / seconds:7.1f} pairs/s")
    print(f"  actors / per job: {best['per job'] / best['actors']:.2f}x the pairs/s")
    ray.shutdown()


def load_seconds(checkpoint: str, layer: int = 12) -> float:
    from premover_data.backbones.pi05 import open_prefix

    start = time.perf_counter()
    encoder = open_prefix(checkpoint, layer, "auto", "cpu", "float32", attention="eager")
    seconds = time.perf_counter() - start
    del encoder
    return seconds


def full_size_checkpoint(out: Path, device: str = "cpu", dtype: str = "float32") -> Path:
    """A full-size random-init pi05 (seed 0) saved as LeRobot saves a policy: built on `device` in `dtype`."""
    import torch
    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot.policies.pi05.configuration_pi05 import PI05Config
    from lerobot.policies.pi05.modeling_pi05 import PI05Policy

    from premover_data.backbones.tiny import ACTION_DIM, image_features

    torch.manual_seed(0)
    config = PI05Config(device=device, dtype=dtype, input_features=image_features(),
                        output_features={"action": PolicyFeature(type=FeatureType.ACTION, shape=(ACTION_DIM,))})
    with torch.device(device):
        policy = PI05Policy(config)
    policy.save_pretrained(out)
    del policy
    return out


def savings(load: float, label: str) -> None:
    shard = REAL_SHARD_PAIRS / GPU_PAIRS_PER_SECOND
    print(f"  {label}: one load {load:.1f} s; a real pipelines' shard ({REAL_SHARD_PAIRS} pairs) at "
          f"{GPU_PAIRS_PER_SECOND:.0f} pairs/s takes {shard:.1f} s, so a load per job makes it "
          f"{(shard + load) / shard:.2f}x as long; the actors pay it once per worker")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=Path, default=Path("data/frames"))
    parser.add_argument("--prefixes", type=Path, default=Path("data/prefixes"))
    parser.add_argument("--checkpoint", default="data/backbone")
    parser.add_argument("--batch-size", type=int, default=16)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--full-size-load", action="store_true")
    args = parser.parse_args()
    compare(args)
    print("load from disk, as a cache-hidden worker loads (float32 on the CPU, page cache warm):")
    savings(load_seconds(args.checkpoint), "tiny pi05")
    if args.full_size_load:
        with tempfile.TemporaryDirectory(dir=".") as tmp:
            checkpoint = full_size_checkpoint(Path(tmp) / "full")
            size = sum(f.stat().st_size for f in Path(checkpoint).iterdir())
            print(f"  full-size random-init pi05 written: {size / 1e9:.1f} GB")
            savings(load_seconds(str(checkpoint)), "full-size pi05")


if __name__ == "__main__":
    main()
