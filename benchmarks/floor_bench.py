"""The numeric floor (premover_data/numerics.py): the evidence for what it pins, and what it costs.

    .venv/bin/python benchmarks/floor_bench.py --toggles   # which part of which stage each library's dispatch moves
    .venv/bin/python benchmarks/floor_bench.py             # the cost: pinned against unpinned, in one run

--toggles forces each library's run-time dispatch to another instruction set than this CPU's (as another CPU would
choose it), once with the floor switched off (PREMOVER_NUMERIC_FLOOR=native) and once with it on, over a small
pipeline made in a temporary folder (synthesized demos: 1 task, 2 demos, 30 steps; their replay; prefixes; a tiny
backbone and its cache), each stage from the same inputs as the unforced run's. Printed per forced variable: the
stage and the parts (meta/report.json's digests) whose bytes change. A change with the floor off is the evidence
that the library's dispatch decides those bytes; no change with the floor on, that the floor holds them whatever
the library would have chosen. (On one machine the forced values can only be older instruction sets than its own:
newer ones would not run.)

The default run times the embedded default's work with the floor and without it, interleaved, after one warm-up
each: replay frames/s (one of data/demos' files, every 5th frame), cache-hidden pairs/s (data/frames,
data/prefixes, data/backbone) and a rollout step (pi05, data/heads), from the stages' own meta/run.json, and
prints each ratio (bound: on a CPU whose own choice is the floor's, AVX2 and FMA without AVX-512, the same kernels
run, so 1.0 within the noise).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "premover_data.cli.app"]
NATIVE = {"PREMOVER_NUMERIC_FLOOR": "native"}

# variable -> (forced value, the stage it reaches first): each an instruction set older than an AVX2 CPU's own
TOGGLES = {
    "OPENBLAS_CORETYPE": ("Sandybridge", "demos"),
    "NPY_DISABLE_CPU_FEATURES": ("AVX2 FMA3 AVX512F", "demos"),
    "NUMBA_CPU_NAME": ("generic", "demos"),
    "GALLIUM_OVERRIDE_CPU_CAPS": ("sse4.1", "replay"),  # Mesa: no variable pins AVX2 exactly (numerics.py)
    "LP_NATIVE_VECTOR_WIDTH": ("128", "replay"),
    "MKL_CBWR": ("COMPATIBLE", "cache-hidden"),
    "ATEN_CPU_CAPABILITY": ("default", "cache-hidden"),
    "ONEDNN_MAX_CPU_ISA": ("SSE41", "cache-hidden"),
}


def run(args: list, env: dict, cwd: Path) -> None:
    done = subprocess.run([*CLI, *map(str, args)], cwd=cwd, env={**os.environ, **env}, capture_output=True,
                          text=True)
    if done.returncode not in (0, 3):
        sys.exit(f"{' '.join(map(str, args))}: exit {done.returncode}: {done.stderr.strip().splitlines()[-1:]}")


def parts(folder: Path) -> dict[str, str]:
    return json.loads((folder / "meta" / "report.json").read_text())["parts"]


def stage_run(stage: str, base: Path, out: Path, env: dict) -> dict[str, str]:
    """One stage of the small pipeline into `out`, from `base`'s unforced inputs; its parts."""
    demo = next((base / "demos").rglob("*.hdf5"), None)
    args = {"demos": ["demos", "--suites", "libero_spatial", "--tasks", "0", "--demos-per-task", "2", "--steps",
                      "30", "--out", out],
            "replay": ["replay", demo, "--frame-stride", "10", "--fidelity-frames", "0", "--out", out],
            "prefixes": ["prefixes", base / "frames", "--out", out],
            "cache-hidden": ["cache-hidden", base / "frames", base / "prefixes", "--checkpoint", base / "backbone",
                             "--out", out]}[stage]
    run(args, env, base)
    return parts(out)


def toggles(only: list[str]) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp) / "base"
        base.mkdir()
        reference = {}
        for stage, name in (("demos", "demos"), ("replay", "frames"), ("prefixes", "prefixes")):
            reference[stage] = stage_run(stage, base, base / name, {})
        run(["backbone", "--out", base / "backbone", "--demos", base / "demos"], {}, base)
        reference["cache-hidden"] = stage_run("cache-hidden", base, base / "hidden", {})
        print("| variable | forced to | stage | parts changed, floor off | parts changed, floor on |")
        print("|---|---|---|---|---|")
        for variable, (value, stage) in TOGGLES.items():
            if only and variable not in only:
                continue
            changed = []
            for floor in (NATIVE, {}):
                out = Path(tmp) / f"{variable}-{'on' if not floor else 'off'}"
                found = stage_run(stage, base, out, {variable: value, **floor})
                changed.append(sorted(p for p in reference[stage] if found.get(p) != reference[stage][p]))
                shutil.rmtree(out)
            print(f"| {variable} | {value} | {stage} | " + " | ".join(", ".join(c) or "none" for c in changed) + " |",
                  flush=True)


def timed(stage: str, env: dict, tmp: Path) -> float:
    """Units per second (replay, cache-hidden) or seconds per simulator step (rollout), from meta/run.json."""
    out = tmp / "out"
    shutil.rmtree(out, ignore_errors=True)
    data = REPO / "data"
    demo = sorted((data / "demos").rglob("*.hdf5"))[0]  # one task's file, every 5th frame: minutes, not hours
    args = {"replay": ["replay", demo, "--frame-stride", "5", "--out", out],
            "cache-hidden": ["cache-hidden", data / "frames", data / "prefixes", "--checkpoint", data / "backbone",
                             "--splits", "train:1", "--out", out],
            "rollout": ["rollout", data / "heads" / "heads.safetensors", "--checkpoint", data / "backbone",
                        "--episodes", "15", "--protocol", "naive", "--max-steps", "20", "--steps-per-token", "0",
                        "--out", out]}[stage]
    run(args, env, REPO)
    facts = json.loads((out / "meta" / "run.json").read_text())
    if stage == "rollout":
        return facts["seconds_this_run"] / facts["simulator_steps"]
    return next(v for k, v in facts.items() if k.endswith("s_per_second"))


def cost(repeats: int) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        for stage, unit in (("replay", "frames/s"), ("cache-hidden", "pairs/s"), ("rollout", "s a step")):
            timed(stage, {}, Path(tmp)), timed(stage, NATIVE, Path(tmp))  # warm-up: page cache, compiled code
            pinned, native = [], []
            for _ in range(repeats):
                pinned.append(timed(stage, {}, Path(tmp)))
                native.append(timed(stage, NATIVE, Path(tmp)))
            p, n = sum(pinned) / repeats, sum(native) / repeats
            ratio = n / p if unit == "s a step" else p / n
            print(f"{stage}: floor {p:.3g} {unit}, unpinned {n:.3g} {unit}: the floor's speed {ratio:.2f}x "
                  f"unpinned's", flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--toggles", action="store_true", help="the evidence: each library's dispatch forced")
    parser.add_argument("--only", default="", help="with --toggles: these variables only (comma-separated)")
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    toggles([v for v in args.only.split(",") if v]) if args.toggles else cost(args.repeats)


if __name__ == "__main__":
    main()
