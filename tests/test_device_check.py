"""The GPU check's smoke mode on the CPU: every step of `benchmarks/device_check.py` (the project's own commands and
benchmarks on data the check makes itself) runs and prints its number, so the script is ready the day a GPU is."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("lerobot")

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.slow(seconds=160)
@pytest.mark.long
def test_the_device_check_runs_every_step_in_smoke_mode(tmp_path):
    done = subprocess.run([sys.executable, "benchmarks/device_check.py", "--smoke", "--keep", str(tmp_path / "w")],
                          cwd=REPO, capture_output=True, text=True, timeout=1200)
    assert done.returncode == 0, done.stdout[-4000:] + done.stderr[-2000:]
    summary = done.stdout.split("== summary: ")[1].splitlines()
    assert summary[0].startswith("CPU (no GPU) (smoke)")
    lines = summary[1:]
    assert not [line for line in lines if "FAILED" in line]
    expected = [r"replay, MuJoCo on \w+, 1 worker\(s\): [\d.]+ frames/s",
                r"cache-hidden, tiny pi05, float32, end to end: [\d.]+ pairs/s",
                r"raw forward: cache-hidden +[\d.]+ samples/s +cache / raw: [\d.]+x",
                r"heads training, memory-mapped, read-ahead +[\d.]+ samples/s",
                r"rollout step: plain pi05 step +[\d.]+ ms; premover step +[\d.]+ ms +[\d.]+x plain",
                *(rf"batched forward: batch +{n} +[\d.]+ ms a forward +[\d.]+ ms a row +a row [\d.]+x a forward alone"
                  for n in (1, 2)),
                r"batched forward: peak memory: [\d.]+ GiB resident",
                *(rf"GR00T forward: batch +{n} +preprocess +[\d.]+ ms +backbone with the layer hook +[\d.]+ ms +"
                  rf"action chunk +[\d.]+ ms +a row +[\d.]+ ms" for n in (1, 2)),
                r"GR00T forward: peak memory: [\d.]+ GiB resident"]
    assert len(lines) == len(expected), lines
    for pattern, line in zip(expected, lines):
        assert re.match(r"- " + pattern, line), (pattern, line)
        numbers = [float(x) for x in re.findall(r"(?<![\w.])(\d+(?:\.\d+)?)x?(?![\w.])", line.split(": ", 1)[-1])]
        assert numbers and all(x > 0 for x in numbers), f"a rate, a time or a ratio of 0: {line}"
