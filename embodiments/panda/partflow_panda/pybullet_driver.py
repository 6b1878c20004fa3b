"""The Panda in a PyBullet host: loaded at the slot's mount, driven by joint position loops (arm and both fingers:
PyBullet ignores the URDF's mimic tag). Only public PyBullet calls, on the host's client."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pybullet as pb
from scipy.spatial.transform import Rotation

from partflow.robots import PyBulletHost, RobotSlot
from partflow_panda import model
from partflow_panda.driver_base import PandaDriver
from partflow_panda.kinematics import check_joints

if TYPE_CHECKING:
    from partflow_panda.embodiment import PandaEmbodiment

BASE_LINK = -1
"""PyBullet's index of the base link (``panda_link0``)."""


def load_panda(host: PyBulletHost, mount: np.ndarray) -> int:
    """Load panda.urdf into the host with its base frame at ``mount`` (fixed base); the body id."""
    position = mount[:3, 3].tolist()
    orientation = Rotation.from_matrix(mount[:3, :3]).as_quat().tolist()
    return pb.loadURDF(str(model.urdf_path()), position, orientation, useFixedBase=True,
                       flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=host.client)


def link_pose(body: int, link: int, client: int) -> np.ndarray:
    """A link frame's world pose (the URDF frame, not its centre of mass)."""
    state = pb.getLinkState(body, link, computeForwardKinematics=True, physicsClientId=client)
    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_quat(state[5]).as_matrix()
    pose[:3, 3] = state[4]
    return pose


class PandaPyBulletDriver(PandaDriver):
    """One Panda in a :class:`PyBulletHost`; the flange is link 11 (``panda_grasptarget``)."""

    def __init__(self, embodiment: PandaEmbodiment, host: PyBulletHost, slot: RobotSlot, body: int) -> None:
        self.embodiment, self.host, self.body = embodiment, host, body
        super().__init__(embodiment, host, slot)
        c = host.client
        info = [pb.getJointInfo(body, j, physicsClientId=c) for j in model.ARM_INDICES]
        self._lower, self._upper = np.array([i[8] for i in info]), np.array([i[9] for i in info])
        self._forces = [i[10] for i in info]
        self.home()

    # verbs ----------------------------------------------------------------------------------------------------------
    def ee_pose(self) -> np.ndarray:
        return link_pose(self.body, model.FLANGE_INDEX, self.host.client)

    def joint_state(self) -> np.ndarray:
        states = pb.getJointStates(self.body, model.ARM_INDICES, physicsClientId=self.host.client)
        return np.array([s[0] for s in states])

    def finger_opening(self) -> float:
        """Sum of the two finger joints (0 shut, 0.08 fully open)."""
        states = pb.getJointStates(self.body, model.FINGER_INDICES, physicsClientId=self.host.client)
        return float(sum(s[0] for s in states))

    def step(self) -> None:
        c = self.host.client
        pb.setJointMotorControlArray(self.body, model.ARM_INDICES, pb.POSITION_CONTROL,
                                     targetPositions=self._arm.advance().tolist(), forces=self._forces,
                                     positionGains=[self.params.pybullet_position_gain] * 7, physicsClientId=c)
        pb.setJointMotorControlArray(self.body, model.FINGER_INDICES, pb.POSITION_CONTROL,
                                     targetPositions=[self._finger_target] * 2,
                                     forces=[self.params.grip_force_n] * 2, physicsClientId=c)
        self.host.step()

    def is_holding(self) -> bool:
        """Both fingers touch something that is not the robot, and the jaw stopped short of shutting."""
        c = self.host.client
        touching = [any(pt[2] != self.body for pt in pb.getContactPoints(bodyA=self.body, linkIndexA=link,
                                                                          physicsClientId=c))
                    for link in model.FINGER_INDICES]
        return all(touching) and self.finger_opening() >= self.params.min_hold_width_m

    def home(self) -> None:
        """The ready pose, fingers open, at rest, with the position loops holding it."""
        c = self.host.client
        for j, v in zip(model.ARM_INDICES, model.READY, strict=True):
            pb.resetJointState(self.body, j, v, 0.0, physicsClientId=c)
        for j in model.FINGER_INDICES:
            pb.resetJointState(self.body, j, model.FINGER_OPEN, 0.0, physicsClientId=c)
        self._arm.reset(np.asarray(model.READY))
        self._finger_target = model.FINGER_OPEN

    def joint_limits(self) -> tuple[np.ndarray, np.ndarray]:
        return self._lower.copy(), self._upper.copy()

    def collision_free(self, joints: np.ndarray) -> bool:
        """Whether the robot at ``joints`` stays ``collision_margin_m`` from every other body (getClosestPoints);
        the base link, which never moves and stands on its mount, is left out. The arm's joint positions and
        velocities are put back afterwards."""
        c = self.host.client
        q = check_joints(joints)
        saved = pb.getJointStates(self.body, model.ARM_INDICES, physicsClientId=c)
        for j, v in zip(model.ARM_INDICES, q, strict=True):
            pb.resetJointState(self.body, j, float(v), physicsClientId=c)
        try:
            others = (pb.getBodyUniqueId(i, physicsClientId=c) for i in range(pb.getNumBodies(physicsClientId=c)))
            margin = self.params.collision_margin_m
            return not any(point[3] != BASE_LINK
                           for other in others if other != self.body
                           for point in pb.getClosestPoints(self.body, other, margin, physicsClientId=c))
        finally:
            for j, s in zip(model.ARM_INDICES, saved, strict=True):
                pb.resetJointState(self.body, j, s[0], s[1], physicsClientId=c)
