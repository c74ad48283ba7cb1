"""VLA-Arena's regenerated "no-noops" demo files (`level_<n>/<task>_demo.hdf5`) and its task files.

Those files store no BDDL and no scene XML: the task is the file's name, its BDDL comes from VLA-Arena's task
folder (`bddl_files/<suite>/level_<n>/<task>.bddl`), and the scene must come from another file of the same task
that stores `model_file`. VLA-Arena's LIBERO-layout files are read by `sources.libero`.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Iterator

import h5py
import numpy as np

from premover_data.errors import InputError
from premover_data.sources.bddl import parse_bddl
from premover_data.sources.demo import (Demo, DemoProblem, Instruction, Layout, attr_text, check_arrays, check_task,
                                        demo_index, select_keys, sorted_demo_keys, stored_images)

TASKS_ENV = "PREMOVER_VLA_ARENA_TASKS"


PACKAGED_TASKS = Path(__file__).parent / "vla_arena_tasks"  # VLA-Arena's task files, carried as package data

# vla-arena 1.0.0 renamed suite folders; its code and the files it records use the new names, the repository's task
# files (the packaged copy) the old ones. Outputs, manifests and splits use the new (1.0.0) names.
SUITE_RENAMES = {
    "safety_object_state_preservation": "safety_state_preservation",
    "safety_risk_aware_grasping": "safety_cautious_grasp",
    "robustness_dynamic_distractors": "distractor_dynamic_distractors",
    "robustness_static_distractors": "distractor_static_distractors",
    "generalization_object_preposition_combinations": "extrapolation_preposition_combinations",
    "generalization_task_workflows": "extrapolation_task_workflows",
    "generalization_unseen_objects": "extrapolation_unseen_objects",
}


def canonical_suite(suite: str) -> str:
    """A VLA-Arena suite (optionally `<suite>/level_<n>`) under vla-arena 1.0.0's name, whichever generation
    named it."""
    head, sep, rest = suite.partition("/")
    return SUITE_RENAMES.get(head, head) + sep + rest


def default_tasks_root() -> Path:
    """VLA-Arena's task folder: $PREMOVER_VLA_ARENA_TASKS, else the copy the package carries."""
    return Path(os.environ[TASKS_ENV]) if os.environ.get(TASKS_ENV) else PACKAGED_TASKS


def task_bddl_files(tasks_root: Path) -> list[Path]:
    return sorted((tasks_root / "bddl_files").glob("*/level_*/*.bddl"))


def find_task_bddl(tasks_root: Path, task: str, level: str | None, suite_hint: str | None) -> Path | None:
    """The BDDL of a task by name; the level (and the suite, when the folders name it) disambiguate."""
    candidates = [p for p in task_bddl_files(tasks_root) if p.stem == task]
    if level:
        candidates = [p for p in candidates if p.parent.name == level]
    if suite_hint and len(candidates) > 1:
        candidates = [p for p in candidates
                      if canonical_suite(p.parent.parent.name) == canonical_suite(suite_hint)] or candidates
    return candidates[0] if len(candidates) == 1 else None


def read_noops(path: Path, f: h5py.File, layout: Layout, *, images: bool = True,
               tasks_root: Path | None = None, keys=None, instruction: Instruction) -> Iterator[Demo | DemoProblem]:
    task = path.name.removesuffix(".hdf5").removesuffix("_demo")
    level = path.parent.name if path.parent.name.startswith("level_") else None
    suite_hint = path.parent.parent.name if level else None
    tasks_root = tasks_root or default_tasks_root()
    bddl_file = find_task_bddl(tasks_root, task, level, suite_hint)
    if bddl_file is None:
        raise InputError(path, f"no unique VLA-Arena task {task!r}{' at ' + level if level else ''} "
                               f"under {tasks_root}/bddl_files (name the file <task>_demo.hdf5 in level_<n>/)")
    bddl = bddl_file.read_text(encoding="utf-8")
    try:
        spec = parse_bddl(bddl)
        check_task(spec, str(bddl_file))
    except ValueError as exc:
        raise InputError(path, str(exc)) from None
    suite = canonical_suite(f"{bddl_file.parent.parent.name}/{bddl_file.parent.name}")
    all_keys = sorted_demo_keys(f["data"])
    if not all_keys:
        raise InputError(path, "the file holds no demo_<n> groups")
    for key in select_keys(path, all_keys, keys):
        group = f["data"][key]
        try:
            index = demo_index(key)
            for needed in ("states", "actions"):
                if needed not in group:
                    raise ValueError(f"missing dataset {needed!r}")
            states = np.asarray(group["states"][()], dtype=np.float64)
            actions = np.asarray(group["actions"][()], dtype=np.float64)
            stored = stored_images(group) if images else {}
            problem = check_arrays(states, actions, None, stored)
            if problem:
                raise ValueError(problem)
            language = group["language_instruction"][()] if "language_instruction" in group else None
            if isinstance(language, np.ndarray):
                language = language.reshape(-1)[0] if language.size else None
            stored_instruction = (attr_text(language, "dataset 'language_instruction'").strip()
                                  if language is not None else None)
        except (ValueError, OSError, KeyError) as exc:
            yield DemoProblem(path, key, str(exc).splitlines()[0])
            continue
        yield Demo(path=path, layout=layout, benchmark="vla_arena", suite=suite, task=task, demo_key=key,
                   demo_index=index, instruction=instruction("vla_arena", task, spec.language),
                   bddl_language=spec.language,
                   stored_instruction=stored_instruction, bddl=bddl, states=states, actions=actions,
                   model_xml=None, images=stored, image_convention="opengl")


def suite_bddl_files(suite: str, tasks_root: Path | None = None) -> list[Path]:
    """The BDDL files of a VLA-Arena suite level (`<suite>/level_<n>`, level 1 when not named; either
    generation's suite name), in VLA-Arena's task order (its task map lists each level's tasks by name)."""
    head, _, level = canonical_suite(suite).partition("/")
    root = (tasks_root or default_tasks_root()) / "bddl_files"
    folders = sorted(p for p in root.iterdir() if p.is_dir()) if root.is_dir() else []
    match = [p for p in folders if canonical_suite(p.name) == head]
    if not match:
        known = ", ".join(sorted(canonical_suite(p.name) for p in folders))
        raise KeyError(f"unknown suite {suite!r}; LIBERO's are libero_spatial, libero_object, libero_goal, "
                       f"libero_10, libero_90, VLA-Arena's (as <suite>/level_<n>): {known}")
    files = sorted((match[0] / (level or "level_1")).glob("*.bddl"))
    if not files:
        raise KeyError(f"VLA-Arena suite {head} has no {level} (levels: "
                       f"{', '.join(sorted(p.name for p in match[0].glob('level_*')))})")
    return files


def init_states(bddl_file: Path) -> list:
    """The task's packaged initial states (`init_files/<suite>/level_<n>/<task>.pruned_init`, a torch pickle of
    flattened MuJoCo states: VLA-Arena ships one per task)."""
    parts = bddl_file.parts
    at = parts.index("bddl_files")
    return read_init_states(Path(*parts[:at], "init_files", *parts[at + 1:]).with_suffix(".pruned_init"))


def read_init_states(path: Path) -> list:
    """An init-state file's numeric arrays, read without running any of its code: torch's weights-only unpickler,
    which admits numpy's array reconstruction and nothing else; a file holding any other object is one line."""
    import pickle
    import warnings

    import torch

    reconstruct = np._core.multiarray._reconstruct  # named numpy.core.* in files pickled under numpy 1
    numeric_dtypes = {type(np.dtype(code)) for code in "?" + np.typecodes["AllInteger"] + np.typecodes["AllFloat"]}
    allowed = [np.ndarray, np.dtype, *numeric_dtypes, (reconstruct, "numpy.core.multiarray._reconstruct"),
               (reconstruct, "numpy._core.multiarray._reconstruct")]
    try:
        # torch warns of the protocol a file was pickled with (VLA-Arena's use protocol 4) before it refuses one:
        # the refusal's own line says all there is to say
        with torch.serialization.safe_globals(allowed), warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="Detected pickle protocol", category=UserWarning)
            states = torch.load(path, weights_only=True)
    except pickle.UnpicklingError as exc:
        found = str(exc).split("Unsupported global: GLOBAL ")[-1].split(" ")[0] if "GLOBAL" in str(exc) else ""
        raise InputError(path, f"not an init-state file of numeric arrays: it holds {found or 'other objects'}, "
                               f"refused unread (a pickle can run code)") from None
    arrays = [np.asarray(s) for s in states]
    if not arrays or any(a.dtype.kind not in "biuf" for a in arrays):
        raise InputError(path, "not an init-state file of numeric arrays")
    return list(states)
