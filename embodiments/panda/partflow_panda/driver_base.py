"""What the Panda's two drivers share: the mount, the arm's joint target (IK on the embodiment's private client, rate
limited to the URDF's joint speeds) and the finger target. Each simulator's driver reads and writes its own host."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from partflow.robots import Host, RobotDriver, RobotPlacement, RobotSlot
from partflow_panda import model
from partflow_panda.joint_target import JointTarget

if TYPE_CHECKING:
    from partflow_panda.embodiment import PandaEmbodiment


class PandaDriver(RobotDriver):
    """The simulator-independent half of a Panda driver (joint space: it offers joint commands and collision queries
    through its subclasses)."""

    joint_space = True

    def __init__(self, embodiment: PandaEmbodiment, host: Host, slot: RobotSlot) -> None:
        self.embodiment, self.params = embodiment, embodiment.params
        self.mount = np.asarray(slot.mount, dtype=np.float64)
        self._base_inv = np.linalg.inv(self.mount)
        self._arm = JointTarget(embodiment.kinematics, host.control_dt)
        self._finger_target = model.FINGER_OPEN

    def placement(self) -> RobotPlacement:
        return RobotPlacement(self.mount)

    def command_pose(self, pose: np.ndarray) -> None:
        """IK of the base-frame pose on the private client, continuing from the last IK goal."""
        self._arm.to_pose(self._base_inv @ np.asarray(pose, dtype=np.float64))

    def command_joints(self, joints: np.ndarray) -> None:
        self._arm.to_joints(joints)

    def command_gripper(self, width: float) -> None:
        max_width = self.embodiment.gripper_model().max_width
        self._finger_target = float(np.clip(model.FINGER_OPEN - (max_width - width) / 2, 0.0, model.FINGER_OPEN))
