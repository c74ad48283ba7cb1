"""Rebuild a demo's MuJoCo scene from its stored `model_file` XML, on whatever machine recorded it.

The XML names every mesh and texture by the collector's absolute path. Each path is remapped by its part after
`/assets/` onto the local asset roots (robosuite's robot meshes, LIBERO's scene and object assets). Compiling a
LIBERO scene takes seconds (mesh processing), and every demo of a task shares one scene structure: fixtures differ
only in their sampled poses, which live in the XML, not in the states. So a task's model is compiled once and each
demo's static body poses are patched in (`apply_body_poses`).
"""

from __future__ import annotations

import os
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from premover_data.errors import SceneError
from premover_data.sim.gl import configure_offscreen_gl

configure_offscreen_gl()
import mujoco  # noqa: E402

FILE_ATTR = re.compile(r'(\sfile=")([^"]+)(")')
BODY_TAG = re.compile(r"<body\b[^>]*>")
POSE_ATTR = re.compile(r'\s(pos|quat)="[^"]*"')


ASSET_ROOTS_ENV = "PREMOVER_ASSET_ROOTS"  # extra asset roots, os.pathsep-separated, searched first

# Asset folders that robosuite renamed between the generations that recorded LIBERO (1.4) and VLA-Arena (1.5.1)
# files: the same bytes under another folder. A recorded path is tried as it is, then under its other name.
RENAMED_ASSET_FOLDERS = (
    ("bases/", "mounts/"),  # robosuite 1.5 bases/meshes/rethink_mount/pedestal.stl is 1.4's mounts/meshes/...
    ("mounts/", "bases/"),
)


@lru_cache(maxsize=1)
def packaged_asset_roots() -> tuple[Path, ...]:
    """The roots this machine's packages carry: robosuite's robot meshes, LIBERO's scene and object assets."""
    from importlib.util import find_spec

    from premover_data.sources.libero import package_root

    robosuite = find_spec("robosuite")  # located, not imported: its import logs warnings and is slow
    roots = [Path(list(robosuite.submodule_search_locations)[0]) / "models" / "assets"] if robosuite else []
    try:
        from libero.libero import get_libero_path

        roots.append(Path(get_libero_path("assets")))
    except ImportError:
        pass
    roots.append(package_root() / "assets")
    return tuple(r for r in roots if r.is_dir())


def user_asset_roots(given: tuple[str, ...] = ()) -> tuple[str, ...]:
    """The user's asset roots: those given (`--asset-root`), then $PREMOVER_ASSET_ROOTS; resolved once, so a stage
    records them among its parameters."""
    env = tuple(filter(None, os.environ.get(ASSET_ROOTS_ENV, "").split(os.pathsep)))
    return tuple(dict.fromkeys(str(Path(r).resolve()) for r in (*given, *env)))


def asset_roots(user: tuple[str, ...] | None = None) -> tuple[Path, ...]:
    """Roots a recorded `.../assets/<rest>` path is resolved against, in order: the user's (default: from
    $PREMOVER_ASSET_ROOTS), then the packaged ones."""
    user = user_asset_roots() if user is None else user
    return tuple(Path(r) for r in user) + packaged_asset_roots()


def asset_candidates(rest: str) -> list[str]:
    """`rest` (the part after `/assets/`) and its names under the other generation's folder."""
    return [rest] + [new + rest[len(old):] for old, new in RENAMED_ASSET_FOLDERS if rest.startswith(old)]


def resolve_asset(recorded: str, roots: tuple[Path, ...]) -> Path | None:
    """The local file for a recorded asset path: its part after some `/assets/`, under the first root that has it."""
    path = recorded.replace("\\", "/")
    if Path(path).is_file():
        return Path(path)
    for start in [m.end() for m in re.finditer(r"(^|/)assets/", path)]:
        for rest in asset_candidates(path[start:]):
            for root in roots:
                candidate = root / rest
                if candidate.is_file():
                    return candidate
    return None


def remap_asset_paths(xml: str, roots: tuple[Path, ...]) -> tuple[str, list[str]]:
    """The XML with every `file="..."` remapped to a local file, and the recorded paths that could not be."""
    missing: list[str] = []

    def swap(match: re.Match) -> str:
        local = resolve_asset(match.group(2), roots)
        if local is None:
            missing.append(match.group(2))
            return match.group(0)
        return f"{match.group(1)}{local}{match.group(3)}"

    return FILE_ATTR.sub(swap, xml), missing


def compile_model(xml: str, roots: tuple[Path, ...] | None = None) -> mujoco.MjModel:
    roots = asset_roots() if roots is None else roots
    remapped, missing = remap_asset_paths(xml, roots)
    if missing:
        first = missing[0].replace("\\", "/")
        first = first[first.rfind("/assets/") + len("/assets/"):] if "/assets/" in first else first
        raise SceneError(f"{len(missing)} asset(s) not found locally, first {first} (recorded as {missing[0]}); "
                         f"searched {', '.join(map(str, roots))}: add the folder that holds it with --asset-root "
                         f"or ${ASSET_ROOTS_ENV}")
    try:
        return mujoco.MjModel.from_xml_string(remapped)
    except ValueError as exc:
        raise SceneError(f"MuJoCo cannot compile the model XML: {str(exc).splitlines()[0]}") from None


def body_poses(xml: str) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Every named body's (pos, quat) as the XML writes them (MuJoCo's defaults where omitted)."""
    poses = {}
    for body in ET.fromstring(xml).iter("body"):
        name = body.get("name")
        if name is None:
            continue
        if any(body.get(a) is not None for a in ("euler", "axisangle", "xyaxes", "zaxis")):
            raise SceneError(f"body {name} has a non-quaternion orientation: patching unsupported")
        pos = np.array([float(v) for v in body.get("pos", "0 0 0").split()])
        quat = np.array([float(v) for v in body.get("quat", "1 0 0 0").split()])
        poses[name] = (pos, quat / np.linalg.norm(quat))
    return poses


def structure_key(xml: str) -> str:
    """The XML with body poses and asset paths blanked: demos whose keys match share one compiled model (asset
    paths differ between machines, not the assets)."""
    return FILE_ATTR.sub(r"\1\3", BODY_TAG.sub(lambda tag: POSE_ATTR.sub("", tag.group(0)), xml))


def apply_body_poses(model: mujoco.MjModel, xml: str) -> None:
    """Set each body's rest pose from a demo's XML (fixtures are static bodies placed per reset)."""
    for name, (pos, quat) in body_poses(xml).items():
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)
        if bid < 0:
            raise SceneError(f"body {name} of the demo's XML is not in the task's model")
        model.body_pos[bid] = pos
        model.body_quat[bid] = quat


@dataclass
class Scene:
    """A compiled task model, re-posed per demo, and its state setter."""

    model: mujoco.MjModel
    data: mujoco.MjData
    key: str
    roots: tuple[Path, ...] = ()

    @classmethod
    def from_xml(cls, xml: str, roots: tuple[Path, ...] | None = None) -> "Scene":
        roots = asset_roots() if roots is None else roots
        model = compile_model(xml, roots)
        return cls(model, mujoco.MjData(model), structure_key(xml), roots)

    def for_demo(self, xml: str) -> "Scene":
        """This scene re-posed for a demo of the same structure, else a freshly compiled one."""
        if structure_key(xml) != self.key:
            return Scene.from_xml(xml, self.roots)
        apply_body_poses(self.model, xml)
        return self

    @property
    def state_width(self) -> int:
        return 1 + self.model.nq + self.model.nv

    def check_states(self, states: np.ndarray) -> None:
        if states.shape[1] != self.state_width:
            raise SceneError(f"states width {states.shape[1]}, model has 1+nq+nv = {self.state_width} "
                             f"(nq={self.model.nq}, nv={self.model.nv})")

    def set_state(self, state: np.ndarray) -> None:
        """Set a recorded (time, qpos, qvel) state and recompute positions; physics is never stepped."""
        nq, nv = self.model.nq, self.model.nv
        self.data.time = state[0]
        self.data.qpos[:] = state[1:1 + nq]
        self.data.qvel[:] = state[1 + nq:1 + nq + nv]
        mujoco.mj_forward(self.model, self.data)


def scene_from_bddl(bddl_file: str | Path) -> str:
    """Fallback when a demo's XML cannot be resolved: LIBERO builds the task from its BDDL; returns the XML."""
    from premover_data.sim.libero_env import make_env

    env = make_env(bddl_file)
    try:
        env.reset()
        return env.env.sim.model.get_xml()
    finally:
        env.close()
