"""Write every dvc.yaml stage's (the root's and pipelines/*/) package-code dependencies as the pipeline registry
derives them (premover_data/pipeline.py: the import closure of the commands on its `cmd` line), in place of those
it lists; prints what changed. Run after adding or moving a module: tests/test_architecture.py fails until the
committed dvc.yaml files say what this writes.

    .venv/bin/python scripts/dvc_deps.py
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from premover_data.pipeline import code_dependencies, dvc_files, dvc_prefix, dvc_stages  # noqa: E402


def main() -> None:
    for dvc_file in dvc_files(ROOT):
        wanted = {name: code_dependencies(commands) for name, commands, _ in dvc_stages(dvc_file)}
        prefix = dvc_prefix(dvc_file)
        code_line = re.compile(r"^(\s+)- " + re.escape(prefix) + r"premover_data/")
        lines, out, stage, written = dvc_file.read_text().split("\n"), [], None, set()
        for line in lines:
            if (found := re.match(r"^  ([\w-]+):", line)):
                stage = found.group(1)
            if (code := code_line.match(line)):
                if stage not in written:  # the stage's code block goes where its first code line was
                    out += [f"{code.group(1)}- {prefix}{path}" for path in wanted[stage]]
                    written.add(stage)
                continue
            out.append(line)
        if out != lines:
            dvc_file.write_text("\n".join(out))
            print(f"{dvc_file.relative_to(ROOT)}: rewritten")


if __name__ == "__main__":
    main()
