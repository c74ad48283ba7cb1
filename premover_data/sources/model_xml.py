"""The MuJoCo model XML stored with each demo (`model_file`): sizes read without compiling it."""

from __future__ import annotations

import xml.etree.ElementTree as ET

# (qpos width, qvel width) per joint type.
JOINT_DIMS = {"free": (7, 6), "ball": (4, 3), "slide": (1, 1), "hinge": (1, 1)}


def _default_joint_types(root: ET.Element) -> dict[str, str]:
    """Joint type per default class, inherited down nested <default> elements ("main" is the top class)."""
    types: dict[str, str] = {}

    def walk(node: ET.Element, inherited: str) -> None:
        name = node.get("class", "main")
        joint = node.find("joint")
        own = joint.get("type") if joint is not None else None
        types[name] = own or inherited
        for child in node.findall("default"):
            walk(child, types[name])

    for top in root.findall("default"):
        walk(top, "hinge")
    return types


def joint_dims(xml: str) -> tuple[int, int]:
    """(nq, nv) of the model: the widths of qpos and qvel, hence a state row is 1 + nq + nv wide."""
    root = ET.fromstring(xml)
    defaults = _default_joint_types(root)
    nq = nv = 0
    worldbody = root.find("worldbody")
    if worldbody is None:
        raise ValueError("model XML has no <worldbody>")

    def walk(body: ET.Element, childclass: str) -> None:
        nonlocal nq, nv
        childclass = body.get("childclass", childclass)
        for el in body:
            if el.tag == "freejoint":
                q, v = JOINT_DIMS["free"]
            elif el.tag == "joint":
                jtype = el.get("type") or defaults.get(el.get("class", childclass), defaults.get("main", "hinge"))
                q, v = JOINT_DIMS[jtype]
            elif el.tag in ("body", "frame"):
                walk(el, childclass)
                continue
            else:
                continue
            nq += q
            nv += v

    walk(worldbody, "main")
    return nq, nv
