"""The one typed demo record every reader returns (sources/libero.py, sources/vla_arena.py), and the checks they
share; `sources/read.py` picks the reader for a file."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable

import h5py
import numpy as np

from premover_data.errors import DemoProblem, InputError  # noqa: F401  (DemoProblem: readers return it)
from premover_data.sources.model_xml import joint_dims

# (benchmark, task, the BDDL's language) -> the instruction its policies are prompted with: the readers are handed
# the registry's rule (benchmarks.policy_instruction) rather than importing the registry, which imports them
Instruction = Callable[[str, str, str], str]


class Layout(str, enum.Enum):
    LIBERO = "libero"  # released <task>_demo.hdf5: states, actions, obs images, model_file
    LIBERO_RAW = "libero-raw"  # raw collection: states and actions, no obs
    VLA_ARENA_NOOPS = "vla-arena-noops"  # regenerated: camera_names only, per-step language_instruction


CAMERAS = ("agentview", "eye_in_hand")


def camera_of_dataset(name: str) -> str | None:
    """`obs/agentview_rgb` -> agentview; `eye_in_hand_rgb` (LIBERO) or `robot0_eye_in_hand_rgb` -> eye_in_hand."""
    if not name.endswith("_rgb"):
        return None
    return "eye_in_hand" if "eye_in_hand" in name else name.removesuffix("_rgb")


def stored_images(group: h5py.Group) -> dict[str, np.ndarray]:
    """The RGB observations a demo group stores under obs/, by camera."""
    if "obs" not in group:
        return {}
    out = {}
    for name in sorted(group["obs"].keys()):
        camera = camera_of_dataset(name)
        if camera is not None:
            out[camera] = np.asarray(group["obs"][name][()])
    return out


@dataclass(frozen=True)
class Demo:
    """One demonstration, as read from any supported file.

    `states[k]` is the flattened MuJoCo state (time, qpos, qvel) before `actions[k]`; `images[camera][k]` (when
    stored) is the observation rendered after it, bottom-up as robosuite writes it.
    """

    path: Path
    layout: Layout
    benchmark: str  # "libero" or "vla_arena"
    suite: str  # libero_spatial, ...; VLA-Arena: <suite>/level_<n>
    task: str  # the task's file name without .bddl
    demo_key: str  # "demo_3"
    demo_index: int
    instruction: str  # policy-facing: derived from the task name, as LIBERO's benchmark does
    bddl_language: str | None  # BDDL's (:language ...)
    stored_instruction: str | None  # an instruction the file itself stores per demo (VLA-Arena no-noops)
    bddl: str | None  # BDDL text
    states: np.ndarray
    actions: np.ndarray
    model_xml: str | None
    images: dict[str, np.ndarray] = field(default_factory=dict)
    image_convention: str | None = None

    @property
    def episode(self) -> str:
        """A key unique across benchmarks, suites and tasks."""
        return f"{self.benchmark}/{self.suite}/{self.task}/{self.demo_key}"

    @property
    def num_steps(self) -> int:
        return int(self.states.shape[0])

    @property
    def obs_offset(self) -> int:
        """`images[camera][k]` shows `states[k + obs_offset]`: 1 where obs are recorded after the action (LIBERO's
        layouts, VLA-Arena's group files), 0 in VLA-Arena's no-noops files."""
        return 0 if self.layout is Layout.VLA_ARENA_NOOPS else 1


def demo_index(key: str) -> int:
    try:
        return int(key.rsplit("_", 1)[1])
    except (IndexError, ValueError):
        raise ValueError(f"demo group {key!r} is not named demo_<n>") from None


def sorted_demo_keys(data: h5py.Group) -> list[str]:
    keys = [k for k in data.keys() if k.startswith("demo_")]
    return sorted(keys, key=lambda k: (demo_index(k) if k[5:].isdigit() else 1 << 30, k))


def select_keys(path: Path, available: list[str], wanted: Iterable[str] | None) -> list[str]:
    if wanted is None:
        return available
    wanted = list(wanted)
    absent = [k for k in wanted if k not in available]
    if absent:
        raise InputError(path, f"no demo group {absent[0]!r} (the file has {len(available)} demos)")
    return [k for k in available if k in wanted]


def attr_text(value, name: str = "attribute") -> str:
    """An HDF5 attribute as text; ValueError naming it when its bytes are not UTF-8."""
    if isinstance(value, np.ndarray) and value.size == 1:
        value = value.reshape(-1)[0]
    if isinstance(value, (bytes, np.bytes_)):
        try:
            return bytes(value).decode("utf-8")
        except UnicodeDecodeError as exc:
            raise ValueError(f"{name} is not UTF-8 text (byte {exc.start}: {bytes(value)[exc.start:exc.start + 1]!r})"
                             ) from None
    return str(value)


def json_attr(attrs, name: str, where: str = "data.attrs") -> dict:
    """A JSON-object attribute, decoded; ValueError naming it when it is not UTF-8, not JSON or not an object."""
    import json

    label = f"{where}[{name!r}]"
    try:
        doc = json.loads(attr_text(attrs[name], label))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{label} is not JSON ({exc})") from None
    if not isinstance(doc, dict):
        raise ValueError(f"{label} is JSON {type(doc).__name__}, expected an object")
    return doc


def check_task(spec, label: str) -> None:
    """Resolve the names a task's goal and targets use; ValueError naming the first one that names nothing."""
    try:
        spec.targets, spec.manipulated  # noqa: B018  (both resolve names against the declarations)
    except (KeyError, ValueError) as exc:
        raise ValueError(f"{label}: {exc.args[0] if exc.args else exc}") from None


def check_arrays(states: np.ndarray, actions: np.ndarray, model_xml: str | None,
                 images: dict[str, np.ndarray]) -> str | None:
    """The first problem with a demo's arrays, or None."""
    if states.ndim != 2 or states.shape[0] == 0:
        return f"empty demo: states has shape {states.shape}"
    if actions.ndim != 2 or actions.shape[0] != states.shape[0]:
        return f"actions has shape {actions.shape}, expected ({states.shape[0]}, action_dim)"
    for name, array in (("states", states), ("actions", actions)):
        bad = ~np.isfinite(array)
        if bad.any():
            step = int(np.argwhere(bad)[0][0])
            return f"{name} has {int(bad.sum())} non-finite values (NaN or inf), the first at step {step}"
    if model_xml is not None:
        try:
            nq, nv = joint_dims(model_xml)
        except Exception as exc:  # ElementTree raises several types
            return f"model_file is not valid MuJoCo XML ({exc})"
        if states.shape[1] != 1 + nq + nv:
            return f"states width {states.shape[1]}, expected 1+nq+nv = {1 + nq + nv} (nq={nq}, nv={nv})"
    for camera, frames in images.items():
        if frames.shape[0] != states.shape[0] or frames.ndim != 4 or frames.shape[-1] != 3:
            return f"{camera} images have shape {frames.shape}, expected ({states.shape[0]}, H, W, 3)"
    return None
