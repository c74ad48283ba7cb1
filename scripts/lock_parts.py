"""Write dvc.parts.json beside dvc.lock: the digest of each part of every output of the embedded default (its
meta/report.json's `parts`: artifacts/parts.py) and the CPU that made them. Run it after the main job, and commit it
with dvc.lock: tests/test_default_lock.py then names, on a machine whose bytes differ, the first stage and the
parts that differ, and both CPUs, instead of only failing.

    .venv/bin/python scripts/lock_parts.py
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import yaml  # noqa: E402

from premover_data.artifacts.parts import folder_parts, machine  # noqa: E402


def main() -> None:
    stages = yaml.safe_load((ROOT / "dvc.yaml").read_text())["stages"]
    parts = {}
    for name, stage in stages.items():
        for out in stage.get("outs", []):
            path = ROOT / (next(iter(out)) if isinstance(out, dict) else out)
            if path.is_dir():
                parts.setdefault(name, {})[path.relative_to(ROOT).as_posix()] = folder_parts(path)
    (ROOT / "dvc.parts.json").write_text(json.dumps({"made_on": machine(), "stages": parts}, indent=1,
                                                    sort_keys=True) + "\n")
    print(f"dvc.parts.json: {sum(len(p) for s in parts.values() for p in s.values())} parts of {len(parts)} stages")


if __name__ == "__main__":
    main()
