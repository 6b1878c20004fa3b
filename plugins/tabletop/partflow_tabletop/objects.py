"""Articulated objects made of primitives (boxes and cylinders), and their URDF.

An :class:`ObjectModel` is a root link and at most a few child links on prismatic or revolute joints. It is the one
description every simulator loads: PyBullet and MuJoCo read the URDF :func:`write_urdf` writes from it, and the render
twin (:mod:`partflow_tabletop.twin`) builds its bodies from the same geoms. No simulator is imported here.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from partflow.errors import InputError

DENSITY = 600.0
"""kg/m^3 of every object unless a link says otherwise (light wood)."""


@dataclass(frozen=True)
class Geom:
    """A box (``size`` = half extents xyz) or a cylinder along local z (``size`` = radius, half length) at ``pos`` /
    ``rpy`` in its link frame. ``role`` tags the geoms a task points at (``handle``)."""

    kind: str
    size: tuple[float, ...]
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rgba: tuple[float, float, float, float] = (0.7, 0.7, 0.7, 1.0)
    role: str = ""

    def __post_init__(self) -> None:
        want = {"box": 3, "cylinder": 2}
        if self.kind not in want:
            raise InputError(f"geom kind must be one of {list(want)}, got {self.kind!r}")
        if len(self.size) != want[self.kind] or min(self.size) <= 0:
            raise InputError(f"a {self.kind} needs {want[self.kind]} positive sizes, got {self.size}")

    @property
    def volume(self) -> float:
        if self.kind == "box":
            return 8.0 * float(np.prod(self.size))
        r, h = self.size
        return float(np.pi * r * r * 2.0 * h)

    def inertia_about_centre(self, mass: float) -> np.ndarray:
        """3x3 inertia of the solid primitive about its own centre, in its own axes."""
        if self.kind == "box":
            x, y, z = (2.0 * s for s in self.size)
            return mass / 12.0 * np.diag([y * y + z * z, x * x + z * z, x * x + y * y])
        r, h = self.size[0], 2.0 * self.size[1]
        side = mass * (3 * r * r + h * h) / 12.0
        return np.diag([side, side, 0.5 * mass * r * r])


@dataclass(frozen=True)
class Link:
    """A rigid link: its geoms (visual = collision) and a density for its mass."""

    name: str
    geoms: tuple[Geom, ...]
    density: float = DENSITY

    def inertial(self) -> tuple[float, np.ndarray, np.ndarray]:
        """Mass, centre of mass (link frame) and 3x3 inertia about the centre of mass (link axes)."""
        masses = [g.volume * self.density for g in self.geoms]
        total = float(sum(masses))
        com = sum(m * np.asarray(g.pos) for m, g in zip(masses, self.geoms, strict=True)) / total
        inertia = np.zeros((3, 3))
        for m, g in zip(masses, self.geoms, strict=True):
            r = rpy_matrix(g.rpy)
            d = np.asarray(g.pos) - com
            inertia += r @ g.inertia_about_centre(m) @ r.T + m * (float(d @ d) * np.eye(3) - np.outer(d, d))
        return total, com, inertia


@dataclass(frozen=True)
class Joint:
    """A prismatic or revolute joint from ``parent`` to ``child``, at ``pos`` in the parent frame (axes aligned)."""

    name: str
    kind: str
    parent: str
    child: str
    pos: tuple[float, float, float]
    axis: tuple[float, float, float]
    lower: float
    upper: float
    damping: float = 2.0
    friction: float = 0.0


@dataclass(frozen=True)
class ObjectModel:
    """One object: ``links[0]`` is the root; ``fixed`` objects are welded to the world, the others move freely."""

    name: str
    links: tuple[Link, ...]
    joints: tuple[Joint, ...] = ()
    fixed: bool = True
    meta: dict[str, float] = field(default_factory=dict, compare=False, hash=False)
    """Task facts of the object (inner radius of a bowl, the drawer's travel), read by judges and oracles."""

    def link(self, name: str) -> Link:
        for link in self.links:
            if link.name == name:
                return link
        raise InputError(f"object {self.name!r} has no link {name!r}; its links: {[k.name for k in self.links]}")

    def joint(self, name: str) -> Joint:
        for joint in self.joints:
            if joint.name == name:
                return joint
        raise InputError(f"object {self.name!r} has no joint {name!r}; its joints: {[j.name for j in self.joints]}")

    def link_poses(self, root: np.ndarray, q: dict[str, float]) -> dict[str, np.ndarray]:
        """World poses of every link for the root pose ``root`` and joint positions ``q`` (missing joints at 0)."""
        poses = {self.links[0].name: np.asarray(root, float)}
        for joint in self.joints:  # parents come before children (the builders write them so)
            motion = np.eye(4)
            value = float(q.get(joint.name, 0.0))
            axis = np.asarray(joint.axis, float)
            if joint.kind == "prismatic":
                motion[:3, 3] = axis * value
            else:
                motion[:3, :3] = axis_angle_matrix(axis, value)
            origin = np.eye(4)
            origin[:3, 3] = joint.pos
            poses[joint.child] = poses[joint.parent] @ origin @ motion
        return poses


# ----------------------------------------------------------------------------------------------------------------------
# small rotation helpers


def rpy_matrix(rpy: tuple[float, float, float]) -> np.ndarray:
    """URDF roll-pitch-yaw (fixed axes x, y, z) as a rotation matrix."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def matrix_rpy(r: np.ndarray) -> tuple[float, float, float]:
    """Roll-pitch-yaw of a rotation matrix (inverse of :func:`rpy_matrix` away from pitch +-90 degrees)."""
    pitch = float(np.arcsin(np.clip(-r[2, 0], -1.0, 1.0)))
    return float(np.arctan2(r[2, 1], r[2, 2])), pitch, float(np.arctan2(r[1, 0], r[0, 0]))


def axis_angle_matrix(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation by ``angle`` radians about the unit ``axis`` (Rodrigues)."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def pose(xyz: np.ndarray | tuple[float, ...], yaw: float = 0.0) -> np.ndarray:
    """A 4x4 pose at ``xyz`` turned ``yaw`` radians about world z."""
    out = np.eye(4)
    out[:3, :3] = axis_angle_matrix(np.array([0.0, 0.0, 1.0]), yaw)
    out[:3, 3] = xyz
    return out


def quat_wxyz(r: np.ndarray) -> np.ndarray:
    """A rotation matrix as a unit quaternion (w, x, y, z), w >= 0."""
    m = np.asarray(r, float)
    w = np.sqrt(max(0.0, 1.0 + m[0, 0] + m[1, 1] + m[2, 2])) / 2.0
    x = np.sqrt(max(0.0, 1.0 + m[0, 0] - m[1, 1] - m[2, 2])) / 2.0
    y = np.sqrt(max(0.0, 1.0 - m[0, 0] + m[1, 1] - m[2, 2])) / 2.0
    z = np.sqrt(max(0.0, 1.0 - m[0, 0] - m[1, 1] + m[2, 2])) / 2.0
    x = np.copysign(x, m[2, 1] - m[1, 2])
    y = np.copysign(y, m[0, 2] - m[2, 0])
    z = np.copysign(z, m[1, 0] - m[0, 1])
    q = np.array([w, x, y, z])
    return q / np.linalg.norm(q)


def quat_matrix(q: np.ndarray) -> np.ndarray:
    """A unit quaternion (w, x, y, z) as a rotation matrix."""
    w, x, y, z = np.asarray(q, float) / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


# ----------------------------------------------------------------------------------------------------------------------
# URDF


def _f(values: np.ndarray | tuple[float, ...]) -> str:
    return " ".join(f"{float(v):.9g}" for v in values)


def _geometry(g: Geom) -> str:
    if g.kind == "box":
        return f'<box size="{_f([2 * s for s in g.size])}"/>'
    return f'<cylinder radius="{g.size[0]:.9g}" length="{2 * g.size[1]:.9g}"/>'


def _link_xml(link: Link, visuals: bool) -> str:
    mass, com, inertia = link.inertial()
    parts = [f'  <link name="{link.name}">',
             f'    <inertial><origin xyz="{_f(com)}" rpy="0 0 0"/><mass value="{mass:.9g}"/>'
             f'<inertia ixx="{inertia[0, 0]:.9g}" ixy="{inertia[0, 1]:.9g}" ixz="{inertia[0, 2]:.9g}" '
             f'iyy="{inertia[1, 1]:.9g}" iyz="{inertia[1, 2]:.9g}" izz="{inertia[2, 2]:.9g}"/></inertial>']
    for i, g in enumerate(link.geoms):
        origin = f'<origin xyz="{_f(g.pos)}" rpy="{_f(g.rpy)}"/>'
        if visuals:
            parts.append(f'    <visual name="{link.name}_v{i}">{origin}<geometry>{_geometry(g)}</geometry>'
                         f'<material name="{link.name}_m{i}"><color rgba="{_f(g.rgba)}"/></material></visual>')
        parts.append(f'    <collision name="{link.name}_c{i}">{origin}<geometry>{_geometry(g)}</geometry></collision>')
    parts.append("  </link>")
    return "\n".join(parts)


def _joint_xml(j: Joint) -> str:
    return (f'  <joint name="{j.name}" type="{j.kind}"><parent link="{j.parent}"/><child link="{j.child}"/>'
            f'<origin xyz="{_f(j.pos)}" rpy="0 0 0"/><axis xyz="{_f(j.axis)}"/>'
            f'<limit lower="{j.lower:.9g}" upper="{j.upper:.9g}" effort="100" velocity="10"/>'
            f'<dynamics damping="{j.damping:.9g}" friction="{j.friction:.9g}"/></joint>')


def urdf_text(obj: ObjectModel, visuals: bool = True) -> str:
    """The URDF of ``obj``, with the ``<mujoco>`` compiler block MuJoCo needs to keep a fixed root as a body;
    ``visuals=False`` leaves out every ``<visual>`` (SAPIEN on CPU refuses them: it has no rendering device)."""
    body = "\n".join([_link_xml(k, visuals) for k in obj.links] + [_joint_xml(j) for j in obj.joints])
    return (f'<?xml version="1.0"?>\n<robot name="{obj.name}">\n'
            '  <mujoco><compiler fusestatic="false" discardvisual="false" strippath="false"/></mujoco>\n'
            f"{body}\n</robot>\n")


def cache_dir() -> Path:
    """This process's folder for generated object files (under the system temp folder, never the repository)."""
    path = Path(tempfile.gettempdir()) / f"partflow-tabletop-{os.getuid()}-{os.getpid()}"
    path.mkdir(parents=True, exist_ok=True)
    return path


def write_urdf(obj: ObjectModel, visuals: bool = True) -> Path:
    """Write ``obj``'s URDF once into :func:`cache_dir` (named by its content hash) and return the path."""
    text = urdf_text(obj, visuals)
    digest = hashlib.sha1(text.encode()).hexdigest()[:16]
    path = cache_dir() / f"{obj.name}-{digest}.urdf"
    if not path.exists():
        tmp = path.with_suffix(".tmp")
        tmp.write_text(text)
        tmp.replace(path)
    return path
