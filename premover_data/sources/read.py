"""The entry point that reads any demo file: it detects the file's layout and hands it to that benchmark's reader
(sources/libero.py, sources/vla_arena.py), each returning `sources/demo.py`'s `Demo`."""

from __future__ import annotations

from pathlib import Path
from typing import Iterable, Iterator

import h5py

from premover_data.benchmarks import policy_instruction
from premover_data.errors import DemoProblem, InputError
from premover_data.sources import libero, vla_arena
from premover_data.sources.demo import Demo, Layout, sorted_demo_keys


def detect_layout(path: Path, f: h5py.File) -> Layout:
    if "data" not in f:
        raise InputError(path, "no 'data' group: not a LIBERO or VLA-Arena demo file")
    data = f["data"]
    keys = sorted_demo_keys(data)
    if "problem_info" in data.attrs:
        has_obs = any("obs" in data[k] for k in keys)
        return Layout.LIBERO if has_obs else Layout.LIBERO_RAW
    if keys and "language_instruction" in data[keys[0]]:
        return Layout.VLA_ARENA_NOOPS
    raise InputError(path, "missing attribute data.attrs['problem_info'] (and no per-demo language_instruction)")


def iter_demos(path: str | Path, *, images: bool = True, tasks_root: Path | None = None,
               keys: Iterable[str] | None = None) -> Iterator[Demo | DemoProblem]:
    """Every demo of a file, in demo-index order, as a `Demo`, or a `DemoProblem` for one that can't be read.

    A file-level problem (unreadable, truncated, not a demo file, missing attributes) yields one `DemoProblem`
    with `demo=None`. `tasks_root` is VLA-Arena's task folder (bddl_files/, init_files/), for files that store no BDDL.
    `keys` limits the read to those demo groups (`demo_3`, ...).
    """
    path = Path(path)
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        reason = "truncated or unreadable HDF5 file" if path.exists() else "no such file"
        yield DemoProblem(path, None, f"{reason} ({exc.__class__.__name__}: {str(exc).splitlines()[0]})")
        return
    with f:
        try:
            layout = detect_layout(path, f)
            reader = vla_arena.read_noops if layout is Layout.VLA_ARENA_NOOPS else libero.read_libero
            yield from reader(path, f, layout, images=images, tasks_root=tasks_root, keys=keys,
                              instruction=policy_instruction)
        except InputError as exc:
            yield DemoProblem(exc.path, exc.demo, exc.problem)
        except OSError as exc:  # h5py raises OSError reading past a truncation
            yield DemoProblem(path, None, f"truncated or unreadable HDF5 file ({str(exc).splitlines()[0]})")


def read_demos(path: str | Path, **kwargs) -> tuple[list[Demo], list[DemoProblem]]:
    """All readable demos of a file, and the problems of those that are not."""
    demos: list[Demo] = []
    problems: list[DemoProblem] = []
    for item in iter_demos(path, **kwargs):
        (demos if isinstance(item, Demo) else problems).append(item)
    return demos, problems
