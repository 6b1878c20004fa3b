"""Franka Kitchen's resident Franka (gymnasium-robotics 1.4.2, ``kitchen_env_model.xml``): its names, and where the
Panda package's hand frame sits on it. No simulator import here.

The kitchen's Franka is not pybullet_data's URDF: its joints 4 and 6 have other zeros and ranges, and its fingers are
longer (capsules reaching 9.45 cm along the finger, against the URDF mesh's 5.4 cm). What the two share is the hand:
the kitchen's fingers hang 0.1654 m along ``panda0_link7``'s z axis turned -45 deg about it, exactly where the URDF's
finger joints sit on ``panda_hand`` (0.107 m flange + 0.0584 m) turned the same way. So the kitchen's *hand frame* is
``panda0_link7`` moved 0.107 m along z and turned -45 deg, and the flange is the URDF's ``panda_grasptarget`` on it
(0.105 m further): 0.212 m along link 7, 2 mm beyond the model's ``end_effector`` site (0.210 m, same turn).
"""

from __future__ import annotations

from importlib.util import find_spec
from pathlib import Path

import numpy as np

from partflow.errors import ConfigError
from partflow_panda import model

MODEL_RELPATH = ("envs", "assets", "kitchen_franka", "kitchen_assets", "kitchen_env_model.xml")
"""The kitchen MJCF inside the gymnasium_robotics package."""


def kitchen_xml() -> Path:
    """The kitchen MJCF of the installed gymnasium-robotics, found without importing it (its import is slow); a
    ConfigError when it is not installed."""
    spec = find_spec("gymnasium_robotics")
    if spec is None or not spec.submodule_search_locations:
        raise ConfigError("arm_model = 'kitchen-franka' needs gymnasium-robotics 1.4.2 (its kitchen model): "
                          "pip install -c constraints.txt gymnasium-robotics")
    path = Path(next(iter(spec.submodule_search_locations))).joinpath(*MODEL_RELPATH)
    if not path.is_file():
        raise ConfigError(f"gymnasium-robotics has no kitchen model at {path} (expected version 1.4.2)")
    return path


ROBOT = "kitchen-franka"
"""The name the kitchen suite gives its resident robot in its :class:`~partflow.robots.Support`."""
ARM_JOINTS = tuple(f"robot:panda0_joint{i}" for i in range(1, 8))
FINGER_JOINTS = ("robot:panda0_finger_joint1", "robot:panda0_finger_joint2")
ARM_ACTUATORS = tuple(f"panda0_joint{i}" for i in range(1, 8))
FINGER_ACTUATORS = ("r_gripper_finger_joint", "l_gripper_finger_joint")
"""Position actuators, in the order of :data:`FINGER_JOINTS` (``r_gripper`` drives finger joint 1)."""
BASE_BODY = "panda0_link0"
WRIST_BODY = "panda0_link7"
FINGER_BODIES = ("panda0_leftfinger", "panda0_rightfinger")
HOME = (0.16, -1.76, 1.84, -2.51, 0.36, 0.79, 1.55)
"""The arm of the model's keyframe (the pose FrankaKitchen-v1 resets to before its noise)."""


def quat_matrix(quat: np.ndarray) -> np.ndarray:
    """The 3x3 rotation of a MuJoCo (w, x, y, z) quaternion."""
    w, x, y, z = np.asarray(quat, dtype=np.float64) / np.linalg.norm(quat)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def wrist_from_finger(finger_pos: np.ndarray, finger_quat: np.ndarray) -> np.ndarray:
    """The 4x4 pose of a finger body (closed) in the wrist frame, from the model's body_pos / body_quat (w, x, y, z)."""
    pose = np.eye(4)
    pose[:3, :3] = quat_matrix(finger_quat)
    pose[:3, 3] = finger_pos
    return pose


def wrist_from_flange(finger_pos: np.ndarray, finger_quat: np.ndarray) -> np.ndarray:
    """The flange (the URDF's ``panda_grasptarget``) in the kitchen wrist frame: the kitchen's left finger body is
    where the URDF's ``panda_finger_joint1`` origin is on the hand, so hand = finger . inverse(that origin), and the
    flange sits on the hand as in the URDF."""
    hand_from_finger = model.finger_joint(model.FINGER_JOINTS[0]).origin
    wrist_from_hand = wrist_from_finger(finger_pos, finger_quat) @ np.linalg.inv(hand_from_finger)
    return wrist_from_hand @ model.fixed_child_in_hand(model.FLANGE_LINK)
