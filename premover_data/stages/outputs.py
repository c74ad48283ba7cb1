"""Who owns an output folder, and what every command checks before it writes into one: nothing a stage did not make
is deleted or replaced (DVC refuses to overwrite an output it does not own; rsync and `git clean` ask first).

A folder's owner is the stage its meta/info.json names (a finished run), else the stage whose unfinished run claimed
it in meta/run.json when it started (`claim`: before its first file), else the backbone command, whose checkpoints
carry their marker file. A stage writes only into a folder that does not exist, holds no file, or is its own; one
that is another stage's output (or lies inside one, or is an input of this run) is refused in one line before any
work, whatever the options. `--force` lets a stage write into a folder holding files no stage made (the user's, or
an unfinished run of an older version that left no claim), and even then only files of its own kind's names go.
"""

from __future__ import annotations

import json
from pathlib import Path

from premover_data import paths
from premover_data.errors import ConfigError

BACKBONE = "backbone"  # the `backbone` command, which writes a checkpoint folder rather than a stage's meta/


def owner(folder: Path) -> str | None:
    """The stage that made `folder` (finished or not), or None when no stage's record is there."""
    folder = Path(folder)
    for record in (paths.INFO, paths.RUN):
        try:
            stage = json.loads((folder / record).read_text(encoding="utf-8")).get("stage")
        except (OSError, ValueError, AttributeError):
            continue
        if isinstance(stage, str):
            return stage
    return BACKBONE if (folder / paths.BACKBONE_MARKER).is_file() else None


def first_file(folder: Path) -> Path | None:
    """A file under `folder` (empty folders do not count), or None."""
    return next((p for p in sorted(Path(folder).rglob("*")) if not p.is_dir()), None)


def describe(folder: Path, stage: str) -> str:
    """How a refusal names another stage's folder, and the record that says so."""
    if stage == BACKBONE:
        return f"a {stage} output ({paths.BACKBONE_MARKER} says so)"
    if (Path(folder) / paths.INFO).is_file():
        return f"a {stage} output ({paths.INFO} says so)"
    return f"an unfinished {stage} run's folder ({paths.RUN} says so)"


def check_out(out: Path, stage: str, inputs: list[Path] = (), force: bool = False) -> None:
    """Refuse, in one line and before anything is written, an `--out` that `stage` may not write into: a file; an
    input folder of this run, or a folder inside or around one; a folder inside another stage's output; another
    stage's output; a folder holding files no stage made, unless `force`."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out} is a file, not a folder")
    resolved = out.resolve()
    for folder in (Path(f).resolve() for f in inputs):
        if resolved == folder or folder in resolved.parents or resolved in folder.parents:
            raise ConfigError(f"--out {out} would write into the input folder {folder}: choose another --out")
    for parent in resolved.parents:
        made_by = owner(parent)
        if made_by is not None:
            raise ConfigError(f"--out {out} lies inside {parent}, {describe(parent, made_by)}: choose a folder "
                              f"outside it")
    if not out.is_dir():
        return
    made_by = owner(out)
    if made_by == stage:
        return
    if made_by is not None:
        raise ConfigError(f"--out {out} is {describe(out, made_by)}; {stage} writes only into a new or empty "
                          f"folder or its own, and --force never hands over another stage's output: choose another "
                          f"--out")
    found = first_file(out)
    if found is not None and not force:
        raise ConfigError(f"--out {out} holds files no premover-data stage made (e.g. {found.relative_to(out)}): "
                          f"choose a new or empty folder, or pass --force to write {stage}'s files beside them "
                          f"(files of other names are never deleted or replaced)")


def claim(out: Path, stage: str) -> None:
    """Mark `out` as `stage`'s before its first file: an unfinished run's folder is then known as the stage's
    (meta/run.json, which `conclude` rewrites with the run's facts; DVC's hashes leave it out)."""
    from premover_data.io import write_json_atomic

    write_json_atomic(Path(out) / paths.RUN, {"stage": stage, "finished": False})


def check_file_out(out: Path, what: str, ours) -> None:
    """A command that writes one file (verify's manifest, show's picture) replaces only a file of that kind:
    `ours(path)` tells one."""
    out = Path(out)
    if out.is_dir():
        raise ConfigError(f"--out {out} is a folder, not a {what}")
    if out.exists() and not ours(out):
        raise ConfigError(f"--out {out} exists and is not a {what}, so it is not replaced: choose another --out")


def is_png(path: Path) -> bool:
    with open(path, "rb") as f:
        return f.read(8) == b"\x89PNG\r\n\x1a\n"
