"""The Panda's model: pybullet_data's ``franka_panda/panda.urdf``, its names, and its collision geometry read from the
files (no simulator is imported here; both drivers and the kinematics load this same file).

Link indices are PyBullet's (a link's index is its parent joint's): 0-6 the arm, 8 ``panda_hand``, 9-10 the fingers
(prismatic, 0..0.04 m each), 11 ``panda_grasptarget`` (the flange, 0.105 m along the hand's z axis).
"""

from __future__ import annotations

import importlib.util
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from partflow.errors import ConfigError

ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
FINGER_JOINTS = ("panda_finger_joint1", "panda_finger_joint2")
HAND_LINK = "panda_hand"
FINGER_LINKS = ("panda_leftfinger", "panda_rightfinger")
FLANGE_LINK = "panda_grasptarget"
ARM_INDICES = tuple(range(7))
FINGER_INDICES = (9, 10)
FLANGE_INDEX = 11
FINGER_OPEN = 0.04
"""Travel of each finger (the URDF's upper limit): the jaw opens to twice this."""

READY = (0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785)
"""Franka's 'ready' pose: the hand above the table in front of the base, pointing down."""


def urdf_path() -> Path:
    """The installed ``franka_panda/panda.urdf`` (found without importing pybullet)."""
    spec = importlib.util.find_spec("pybullet_data")
    if spec is None or not spec.submodule_search_locations:
        raise ConfigError("the panda embodiment needs the pybullet_data package (pip install pybullet==3.2.7)")
    path = Path(next(iter(spec.submodule_search_locations))) / "franka_panda" / "panda.urdf"
    if not path.is_file():
        raise ConfigError(f"pybullet_data has no franka_panda/panda.urdf (looked for {path})")
    return path


def origin_matrix(element: ET.Element | None) -> np.ndarray:
    """The 4x4 transform of a URDF ``<origin xyz rpy>`` (identity when absent)."""
    pose = np.eye(4)
    if element is None:
        return pose
    pose[:3, 3] = [float(v) for v in element.get("xyz", "0 0 0").split()]
    pose[:3, :3] = Rotation.from_euler("xyz", [float(v) for v in element.get("rpy", "0 0 0").split()]).as_matrix()
    return pose


@dataclass(frozen=True)
class FingerJoint:
    """A prismatic finger joint: its origin in the hand frame and the axis it opens along."""

    origin: np.ndarray
    axis: np.ndarray

    def child_in_hand(self, opening: float) -> np.ndarray:
        """The finger link's pose in the hand frame with the finger opened by ``opening`` metres."""
        shift = np.eye(4)
        shift[:3, 3] = self.axis * opening
        return self.origin @ shift


@cache
def _tree() -> ET.Element:
    return ET.parse(urdf_path()).getroot()


def collision_vertices(link: str) -> np.ndarray:
    """(M, 3) vertices of ``link``'s collision meshes, in the link frame."""
    root = _tree()
    node = root.find(f"link[@name='{link}']")
    if node is None:
        raise ConfigError(f"panda.urdf has no link {link!r}")
    folder = urdf_path().parent
    points = []
    for collision in node.findall("collision"):
        mesh = collision.find("geometry/mesh")
        if mesh is None:
            continue
        path = folder / mesh.get("filename", "").removeprefix("package://")
        with path.open() as f:
            v = np.array([line.split()[1:4] for line in f if line.startswith("v ")], dtype=np.float64)
        pose = origin_matrix(collision.find("origin"))
        points.append(v @ pose[:3, :3].T + pose[:3, 3])
    if not points:
        raise ConfigError(f"panda.urdf link {link!r} has no collision mesh")
    return np.concatenate(points)


def finger_joint(name: str) -> FingerJoint:
    """A finger joint's origin (in the hand frame) and axis, read from the URDF."""
    node = _tree().find(f"joint[@name='{name}']")
    if node is None:
        raise ConfigError(f"panda.urdf has no joint {name!r}")
    if node.find("parent").get("link") != HAND_LINK:
        raise ConfigError(f"panda.urdf joint {name!r} does not hang from {HAND_LINK}")
    axis = np.array([float(v) for v in node.find("axis").get("xyz").split()])
    return FingerJoint(origin_matrix(node.find("origin")), axis / np.linalg.norm(axis))


def fixed_child_in_hand(link: str) -> np.ndarray:
    """The pose in the hand frame of a link fixed to the hand (the grasp target)."""
    for node in _tree().findall("joint"):
        if node.find("child").get("link") == link and node.find("parent").get("link") == HAND_LINK:
            return origin_matrix(node.find("origin"))
    raise ConfigError(f"panda.urdf has no link {link!r} fixed to {HAND_LINK}")


def joint_limit(name: str, key: str) -> float:
    """A joint's ``effort`` (N m or N) or ``velocity`` (rad/s or m/s) limit from the URDF."""
    node = _tree().find(f"joint[@name='{name}']/limit")
    if node is None or node.get(key) is None:
        raise ConfigError(f"panda.urdf has no {key} limit on joint {name!r}")
    return float(node.get(key))
