"""Add to every dvc.yaml stage (the root's and pipelines/*/) the package code its commands import and it does not
yet depend on, beside its other code dependencies; prints what it added. Run after adding a module to the package:
tests/test_architecture.py fails until every stage depends on all the code it runs.

    .venv/bin/python scripts/dvc_deps.py
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.test_architecture import code_dependencies, dvc_stages  # noqa: E402  (one definition of the closure)


def main() -> None:
    missing: dict[Path, dict[str, list[str]]] = {}
    for dvc_file, name, commands, deps in dvc_stages():
        missing.setdefault(dvc_file, {})[name] = sorted(set(code_dependencies(commands)) - set(deps))
    for dvc_file, stages in missing.items():
        prefix = "" if dvc_file.parent == ROOT else "../../"
        lines, last, stage = dvc_file.read_text().split("\n"), {}, None
        for i, line in enumerate(lines):  # each stage's last code dependency: where its missing ones go
            if (found := re.match(r"^  ([\w-]+):", line)):
                stage = found.group(1)
            elif re.match(r"^\s+- " + re.escape(prefix) + r"premover_data/", line):
                last[stage] = i
        for stage, i in sorted(last.items(), key=lambda item: -item[1]):
            if stages.get(stage):
                indent = lines[i][:len(lines[i]) - len(lines[i].lstrip())]
                lines[i + 1:i + 1] = [f"{indent}- {prefix}{path}" for path in stages[stage]]
                print(f"{dvc_file.relative_to(ROOT)}: {stage}: {', '.join(stages[stage])}")
        dvc_file.write_text("\n".join(lines))

if __name__ == "__main__":
    main()
