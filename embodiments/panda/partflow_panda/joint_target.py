"""The arm's joint target as both drivers feed it to their position loops: the IK goal, approached no faster than
the URDF's joint velocity limits allow in one control step (a goal on another IK branch is reached by a joint-space
move, not a snap)."""

from __future__ import annotations

import numpy as np

from partflow_panda import model
from partflow_panda.kinematics import PandaKinematics, check_joints


class JointTarget:
    """The goal (last IK answer or joint command) and the rate-limited target the position loops hold."""

    def __init__(self, kinematics: PandaKinematics, control_dt: float) -> None:
        self.kinematics = kinematics
        speeds = np.array([model.joint_limit(name, "velocity") for name in model.ARM_JOINTS])
        self.max_step = speeds * control_dt
        self.goal = np.asarray(model.READY, dtype=np.float64)
        self.target = self.goal.copy()

    def reset(self, joints: np.ndarray) -> None:
        """Hold ``joints`` (after a reset of the arm)."""
        self.goal = check_joints(joints).copy()
        self.target = self.goal.copy()

    def to_pose(self, base_pose: np.ndarray) -> None:
        """IK of a base-frame flange pose, continuing from the last goal (see :meth:`PandaKinematics.track`)."""
        self.goal = self.kinematics.track(base_pose, self.goal)

    def to_joints(self, joints: np.ndarray) -> None:
        self.goal = np.clip(check_joints(joints), self.kinematics.lower, self.kinematics.upper)

    def advance(self) -> np.ndarray:
        """Move the target toward the goal by at most one control step's joint travel (all joints in proportion,
        so the hand keeps to its path); the new target."""
        delta = self.goal - self.target
        scale = float(np.max(np.abs(delta) / self.max_step))
        self.target = self.goal.copy() if scale <= 1.0 else self.target + delta / scale
        return self.target
