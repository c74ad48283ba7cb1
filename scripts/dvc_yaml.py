"""Write the three dvc.yaml files (the root's, pipelines/libero/'s and pipelines/vla_arena/'s) from their
declarations (premover_data/graphs.py, over the pipeline registry of premover_data/pipeline.py); prints the files it
changed. Run after changing a declaration, a command's outputs or the modules a stage imports:
tests/test_architecture.py fails until the committed files say what this writes.

    .venv/bin/python scripts/dvc_yaml.py
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from premover_data.graphs import GRAPHS  # noqa: E402


def main() -> None:
    for graph in GRAPHS:
        path = ROOT / graph.path
        if path.read_text() != graph.text():
            path.write_text(graph.text())
            print(f"{graph.path}: rewritten")


if __name__ == "__main__":
    main()
