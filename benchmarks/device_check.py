"""The GPU check: the numbers this project has never measured, in one run of under 8 minutes on one H100.

    .venv/bin/python benchmarks/device_check.py           # on a GPU machine, after `bash scripts/setup.sh`
    .venv/bin/python benchmarks/device_check.py --smoke   # the same steps, tiny and short, on the CPU (the tests)

Each step is the project's own command or benchmark, run as a user runs it, on data the check makes itself
(synthesized demos in a real LIBERO scene) in a temporary folder:

1. replay frames/s (MuJoCo on EGL: the GPU's when there is one), one worker and, on a GPU machine, four;
2. cache-hidden pairs/s, end to end (PNG decoding, SigLIP, the forward, safetensors), of a full-size random-init
   pi05 in bf16 loaded from disk as a real checkpoint is, beside the FLOP ceiling of the card, and the load's
   seconds (the `--smoke` run: the tiny pi05, float32);
3. the raw forward of the same backbone (`cache_bench.py --full-size`: achieved TFLOP/s);
4. heads training samples/s from the memory-mapped cache of step 2 (`heads_bench.py`);
5. a premover rollout step against a plain pi05 step (`rollout_bench.py --full-size`);
6. the premover forward at each batch size from 1 to 64, as an `--envs-per-worker` group forwards (`rollout_bench.py
   --full-size --batch-sizes`), and the peak GPU memory;
7. GR00T-N1.7's forward at each batch size from 1 to 64 (`groot_bench.py --full-size`: a random-init model at the
   real sizes, bf16, through LeRobot's own processors): the preprocessing, the backbone with the layer hook, a whole
   action chunk (the `--smoke` run: the tiny GR00T-N1.7 that `backbone --backbone groot` writes).

A step that fails is reported and the others still run; the exit code is the number of failed steps. The last
lines are the summary, one per number, with the card's name: what the GPU table of docs/scale.md takes.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
FLOP_PER_PAIR = 2.1e12  # DESIGN.md: a (frame, prefix) pair at layer 12 with ~48 text tokens
PEAK_BF16_FLOPS = {"H100": 989e12, "H200": 989e12, "A100": 312e12, "L40S": 362e12}  # dense, from the data sheets


def card() -> tuple[str, float | None]:
    try:
        import torch

        if torch.cuda.is_available():
            name = torch.cuda.get_device_name(0)
            return name, next((peak for key, peak in PEAK_BF16_FLOPS.items() if key in name), None)
    except ImportError:
        pass
    return "CPU (no GPU)", None


class Check:
    def __init__(self, work: Path, smoke: bool):
        self.work, self.smoke = work, smoke
        self.summary: list[str] = []
        self.failed: list[str] = []
        self.cli = [sys.executable, "-m", "premover_data.cli.app"]

    def run(self, label: str, args: list[str], timeout: float) -> str | None:
        """Run one command, print its output; None when it failed (reported, the check goes on)."""
        print(f"\n== {label}: {' '.join(str(a) for a in args)}", flush=True)
        start = time.perf_counter()
        try:
            done = subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=timeout,
                                  env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")})
        except subprocess.TimeoutExpired:
            self.failed.append(f"{label}: over its {timeout:.0f} s")
            print(f"   FAILED: over its {timeout:.0f} s", flush=True)
            return None
        print(done.stdout.rstrip(), flush=True)
        if done.returncode != 0:
            last = (done.stderr.strip().splitlines() or ["(no output)"])[-1]
            self.failed.append(f"{label}: exit {done.returncode}: {last}")
            print(f"   FAILED (exit {done.returncode}): {done.stderr[-3000:]}", flush=True)
            return None
        print(f"   ({time.perf_counter() - start:.1f} s)", flush=True)
        return done.stdout

    def stage_rate(self, out: Path) -> tuple[float, float]:
        """(units/s, seconds) of a finished stage run, from its meta/run.json."""
        run = json.loads((out / "meta" / "run.json").read_text())
        rate = next(v for k, v in run.items() if k.endswith("_per_second"))
        return rate, run["seconds_this_run"]

    def note(self, line: str) -> None:
        self.summary.append(line)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--smoke", action="store_true", help="tiny backbone, a few frames: the CPU run of the tests")
    parser.add_argument("--keep", type=Path, default=None, help="work in this folder and keep it")
    args = parser.parse_args()

    name, peak = card()
    gpu = peak is not None or name.startswith(("NVIDIA", "Tesla"))
    smoke = args.smoke or not gpu
    work = args.keep or Path(tempfile.mkdtemp(prefix="device-check-"))
    work.mkdir(parents=True, exist_ok=True)
    check = Check(work, smoke)
    print(f"device check on {name}{' (smoke)' if smoke else ''}, work folder {work}", flush=True)
    started = time.perf_counter()
    try:
        from tests.factories import make_demo_dir

        demo_file = make_demo_dir(work / "demos", demos_per_task=2, steps=20 if smoke else 120)
        stride = "8" if smoke else "1"
        frames, prefixes, hidden = work / "frames", work / "prefixes", work / "hidden"
        replay = [*check.cli, "replay", str(demo_file), "--frame-stride", stride, "--fidelity-frames", "0",
                  "--demos-per-shard", "1"]
        for workers in (1,) if smoke else (1, 4):
            out = frames if workers == 1 else work / f"frames-{workers}"
            if check.run(f"replay, {workers} worker(s)", [*replay, "--out", str(out), "--workers", str(workers)],
                         timeout=300) is not None:
                rate, _ = check.stage_rate(out)
                check.note(f"replay, MuJoCo on {os.environ.get('MUJOCO_GL', 'egl')}, {workers} worker(s): "
                           f"{rate:.1f} frames/s")
        check.run("prefixes", [*check.cli, "prefixes", str(frames), "--out", str(prefixes)], timeout=120)

        checkpoint = work / "backbone"
        if smoke:
            made = check.run("tiny pi05 checkpoint", [sys.executable, "-c", "from pathlib import Path; "
                             "from premover_data import api; "
                             f"api.make_backbone(Path({str(checkpoint)!r}), demos=Path({str(demo_file.parent)!r}))"],
                             timeout=300)
        else:
            made = check.run("full-size random-init pi05 checkpoint (bf16, on disk)",
                             [sys.executable, "-c", "import sys; sys.path.insert(0, 'benchmarks'); "
                              "from pathlib import Path; from ray_bench import full_size_checkpoint; "
                              f"full_size_checkpoint(Path({str(checkpoint)!r}), device='cuda', dtype='bfloat16')"],
                             timeout=300)
        batch = "8" if smoke else "64"
        if made is not None and check.run(
                "cache-hidden", [*check.cli, "cache-hidden", str(frames), str(prefixes), "--out", str(hidden),
                                 "--checkpoint", str(checkpoint), "--batch-size", batch], timeout=300) is not None:
            rate, seconds = check.stage_rate(hidden)
            what = "tiny pi05, float32" if smoke else "full-size random-init pi05, bf16"
            ceiling = (f"; the card's bf16 peak holds {peak / FLOP_PER_PAIR:.0f} pairs/s, this is "
                       f"{rate * FLOP_PER_PAIR / peak:.1%} of it") if peak and not smoke else ""
            check.note(f"cache-hidden, {what}, end to end: {rate:.1f} pairs/s ({seconds:.1f} s with the "
                       f"checkpoint's load){ceiling}")

        bench = [sys.executable]
        if smoke:
            out = check.run("raw forward (cache_bench.py)", [*bench, "benchmarks/cache_bench.py", "--frames",
                            str(frames), "--prefixes", str(prefixes), "--checkpoint", str(checkpoint),
                            "--batch-size", batch], timeout=300)
        else:
            out = check.run("raw forward (cache_bench.py --full-size)", [*bench, "benchmarks/cache_bench.py",
                            "--full-size", "--batch-size", "32", "--steps", "10"], timeout=300)
        if out:
            check.note("raw forward: " + out.strip().splitlines()[-2 if smoke else -1].strip())

        if (hidden / "meta" / "info.json").is_file():
            out = check.run("heads training from the memory-mapped cache (heads_bench.py)",
                            [*bench, "benchmarks/heads_bench.py", "--hidden", str(hidden), "--frames", str(frames),
                             "--batch-size", "16" if smoke else "64"], timeout=300)
            if out:
                check.note("heads training, " + out.strip().splitlines()[-1].strip())

        if smoke:
            heads = work / "heads"
            trained = check.run("train-heads (for the step benchmark)",
                                [*check.cli, "train-heads", str(hidden), str(frames), "--out", str(heads),
                                 "--epochs", "1", "--eval-split", "train", "--device", "cpu"], timeout=300)
            step = ["--checkpoint", str(checkpoint), "--heads", str(heads / "heads.safetensors"), "--repeats", "2"]
        else:
            trained, step = "", ["--full-size", "--repeats", "10"]
        if trained is not None:
            out = check.run("premover step against plain pi05 (rollout_bench.py)",
                            [*bench, "benchmarks/rollout_bench.py", *step], timeout=300)
            if out:
                plain, premover = (line.strip() for line in out.strip().splitlines()[-2:])
                check.note(f"rollout step: {plain}; {premover}")
            sizes = ["--batch-sizes", "1,2" if smoke else "1,2,4,8,16,32,64", "--repeats", "2" if smoke else "5"]
            out = check.run("premover forward per batch size (rollout_bench.py --batch-sizes)",
                            [*bench, "benchmarks/rollout_bench.py", *step[:-2], *sizes],  # its model, own repeats
                            timeout=300)
            if out:
                for line in out.strip().splitlines()[1:]:
                    check.note(f"batched forward: {line.strip()}")

        groot = work / "groot"
        if smoke:
            made = check.run("tiny GR00T-N1.7 checkpoint", [*check.cli, "backbone", "--backbone", "groot", "--out",
                                                            str(groot)], timeout=300)
            source = ["--checkpoint", str(groot)]
        else:
            made, source = "", ["--full-size"]
        if made is not None:
            sizes = ["--batch-sizes", "1,2" if smoke else "1,2,4,8,16,32,64", "--repeats", "2" if smoke else "5"]
            out = check.run("GR00T-N1.7 forward per batch size (groot_bench.py)",
                            [*bench, "benchmarks/groot_bench.py", *source, *sizes], timeout=300)
            if out:
                for line in out.strip().splitlines()[1:]:
                    check.note(f"GR00T forward: {line.strip()}")
    finally:
        if args.keep is None:
            shutil.rmtree(work, ignore_errors=True)
    print(f"\n== summary: {name}{' (smoke)' if smoke else ''}, {time.perf_counter() - started:.0f} s in all")
    for line in check.summary:
        print(f"- {line}")
    for line in check.failed:
        print(f"- FAILED {line}")
    return len(check.failed)


if __name__ == "__main__":
    sys.exit(main())
