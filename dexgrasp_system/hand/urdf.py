"""A small URDF reader: the joint tree, limits, primitive collision shapes and primitive visuals.

It exists so that torch kinematics read the *same* file Drake parses: no kinematic number is
written twice. Only what the hand needs is supported (revolute and fixed joints; box and sphere
collisions; box, sphere, cylinder and Drake's capsule and ellipsoid visuals); anything else raises
a ValueError that names the element.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class UrdfJoint:
    name: str
    kind: str  # "revolute" or "fixed"
    parent: str
    child: str
    X_PJ: np.ndarray  # 4x4, joint frame J in parent link frame P (the URDF <origin>)
    axis_J: np.ndarray  # (3,), unit axis in J; zeros for fixed joints
    lower: float  # radians; 0 for fixed joints
    upper: float


@dataclass(frozen=True)
class UrdfShape:
    link: str
    kind: str  # "box" or "sphere"
    X_LS: np.ndarray  # 4x4, shape frame S in its link frame L
    size: np.ndarray  # box: full extents (3,), sphere: (radius,)


@dataclass(frozen=True)
class UrdfVisual:
    """A visual primitive (what a viewer draws; never used for contact or kinematics)."""

    link: str
    kind: str  # "box", "sphere", "cylinder", "capsule" or "ellipsoid"
    X_LS: np.ndarray  # 4x4, shape frame S in its link frame L (cylinders and capsules lie along z of S)
    size: np.ndarray  # box: extents (3,); sphere: (radius,); cylinder, capsule: (radius, length); ellipsoid: (a, b, c)
    rgba: np.ndarray  # (4,), the material colour (opaque grey if none)


DRAKE_NS = "{http://drake.mit.edu}"
_VISUAL_ATTRS = {"box": ("size",), "sphere": ("radius",), "cylinder": ("radius", "length"),
                 f"{DRAKE_NS}capsule": ("radius", "length"), f"{DRAKE_NS}ellipsoid": ("a", "b", "c")}


@dataclass(frozen=True)
class UrdfModel:
    name: str
    root: str
    links: tuple[str, ...]
    joints: tuple[UrdfJoint, ...]  # topologically ordered: a parent link is posed before its child
    shapes: tuple[UrdfShape, ...]
    visuals: tuple[UrdfVisual, ...] = ()

    @property
    def revolute(self) -> tuple[UrdfJoint, ...]:
        return tuple(j for j in self.joints if j.kind == "revolute")


def rpy_to_matrix(rpy) -> np.ndarray:
    """URDF fixed-axis roll-pitch-yaw: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def _origin(elem) -> np.ndarray:
    X = np.eye(4)
    o = elem.find("origin") if elem is not None else None
    if o is not None:
        X[:3, :3] = rpy_to_matrix(o.get("rpy", "0 0 0").split())
        X[:3, 3] = [float(v) for v in o.get("xyz", "0 0 0").split()]
    return X


def read_urdf(path: str | Path) -> UrdfModel:
    """Parses ``path``; raises FileNotFoundError or ValueError with the offending element."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"URDF not found: '{path}'")
    try:
        robot = ET.parse(path).getroot()
    except ET.ParseError as e:
        raise ValueError(f"URDF '{path}' is not valid XML: {e}") from e
    links = tuple(link.get("name") for link in robot.findall("link"))
    joints: dict[str, UrdfJoint] = {}
    for j in robot.findall("joint"):
        kind = j.get("type")
        if kind not in ("revolute", "fixed"):
            raise ValueError(f"URDF '{path}': joint '{j.get('name')}' has unsupported type '{kind}'")
        axis = np.zeros(3)
        lower = upper = 0.0
        if kind == "revolute":
            axis = np.array([float(v) for v in j.find("axis").get("xyz").split()])
            axis /= np.linalg.norm(axis)
            lim = j.find("limit")
            lower, upper = float(lim.get("lower")), float(lim.get("upper"))
        child = j.find("child").get("link")
        joints[child] = UrdfJoint(j.get("name"), kind, j.find("parent").get("link"), child,
                                  _origin(j), axis, lower, upper)
    roots = [name for name in links if name not in joints]
    if len(roots) != 1:
        raise ValueError(f"URDF '{path}' must have exactly one root link, found {roots}")
    ordered: list[UrdfJoint] = []
    frontier = [roots[0]]
    while frontier:
        parent = frontier.pop(0)
        for j in joints.values():
            if j.parent == parent:
                ordered.append(j)
                frontier.append(j.child)
    shapes = []
    for link in robot.findall("link"):
        for c in link.findall("collision"):
            geo = c.find("geometry")
            if geo.find("box") is not None:
                size = np.array([float(v) for v in geo.find("box").get("size").split()])
                shapes.append(UrdfShape(link.get("name"), "box", _origin(c), size))
            elif geo.find("sphere") is not None:
                radius = float(geo.find("sphere").get("radius"))
                shapes.append(UrdfShape(link.get("name"), "sphere", _origin(c), np.array([radius])))
            else:
                tag = geo[0].tag if len(geo) else "<empty>"
                raise ValueError(f"URDF '{path}': link '{link.get('name')}' has unsupported collision '{tag}'")
    return UrdfModel(robot.get("name"), roots[0], links, tuple(ordered), tuple(shapes), _visuals(robot, path))


def _visuals(robot, path: Path) -> tuple[UrdfVisual, ...]:
    out = []
    for link in robot.findall("link"):
        for v in link.findall("visual"):
            geo = v.find("geometry")
            elem = geo[0] if geo is not None and len(geo) else None
            if elem is None or elem.tag not in _VISUAL_ATTRS:
                tag = elem.tag.replace(DRAKE_NS, "drake:") if elem is not None else "<empty>"
                raise ValueError(f"URDF '{path}': link '{link.get('name')}' has unsupported visual '{tag}'")
            size = np.array([float(x) for a in _VISUAL_ATTRS[elem.tag] for x in elem.get(a).split()])
            color = v.find("material/color")
            rgba = np.array([float(x) for x in color.get("rgba").split()]) if color is not None \
                else np.array([0.6, 0.6, 0.6, 1.0])
            out.append(UrdfVisual(link.get("name"), elem.tag.replace(DRAKE_NS, ""), _origin(v), size, rgba))
    return tuple(out)
