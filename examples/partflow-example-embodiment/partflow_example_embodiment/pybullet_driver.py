"""The floating gripper's PyBullet driver: a palm and two prismatic fingers built from boxes, moved by a fixed
constraint whose target is the commanded flange pose. Only public PyBullet calls on the host's client."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial.transform import Rotation

from partflow.robots import PyBulletHost, RobotDriver, RobotPlacement, RobotSlot

if TYPE_CHECKING:
    from partflow_example_embodiment.floating import FloatingGripper

FINGER_MASS = 0.05
PALM_MASS = 0.4


def _pose(position, quaternion_xyzw) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_quat(quaternion_xyzw).as_matrix()
    pose[:3, 3] = position
    return pose


def _pos_quat(pose: np.ndarray) -> tuple[list[float], list[float]]:
    return pose[:3, 3].tolist(), Rotation.from_matrix(pose[:3, :3]).as_quat().tolist()


class FloatingGripperDriver(RobotDriver):
    """Drives one floating gripper in a :class:`PyBulletHost`. The flange is the palm body's frame."""

    def __init__(self, gripper: FloatingGripper, host: PyBulletHost, slot: RobotSlot) -> None:
        import pybullet as pb

        self._pb, self.host, self.gripper = pb, host, gripper
        self.params = gripper.params
        self.mount = np.asarray(slot.mount, dtype=np.float64)
        self._body = self._build()
        position, quaternion = _pos_quat(self.ee_pose())
        self._constraint = pb.createConstraint(self._body, -1, -1, -1, pb.JOINT_FIXED, [0, 0, 0], [0, 0, 0],
                                               position, childFrameOrientation=quaternion,
                                               physicsClientId=host.client)
        self._target = self.ee_pose()
        self._finger_target = 0.0
        self.home()

    def _build(self) -> int:
        """Palm box (base, its frame is the flange) + two fingers on prismatic joints along the closing axis."""
        pb, c, p = self._pb, self.host.client, self.params
        model = self.gripper.gripper_model()
        (palm_centre, palm_half), = model.palm_boxes
        tcp = p.tcp_offset  # canonical frame origin, seen from the flange
        palm = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=palm_half,
                                       collisionFramePosition=[palm_centre[0], palm_centre[1], tcp + palm_centre[2]],
                                       physicsClientId=c)
        finger = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=model.finger_boxes[0][1], physicsClientId=c)
        centres = [(b[0][0], b[0][1], tcp + b[0][2]) for b in model.finger_boxes]
        start = self.mount @ self._home_pose()
        return pb.createMultiBody(
            baseMass=PALM_MASS, baseCollisionShapeIndex=palm, basePosition=start[:3, 3].tolist(),
            baseOrientation=Rotation.from_matrix(start[:3, :3]).as_quat().tolist(),
            linkMasses=[FINGER_MASS, FINGER_MASS], linkCollisionShapeIndices=[finger, finger],
            linkVisualShapeIndices=[-1, -1], linkPositions=centres, linkOrientations=[[0, 0, 0, 1]] * 2,
            linkInertialFramePositions=[[0, 0, 0]] * 2, linkInertialFrameOrientations=[[0, 0, 0, 1]] * 2,
            linkParentIndices=[0, 0], linkJointTypes=[pb.JOINT_PRISMATIC] * 2,
            # the -x finger closes along +x, the +x finger along -x
            linkJointAxis=[[1, 0, 0], [-1, 0, 0]], physicsClientId=c)

    def _home_pose(self) -> np.ndarray:
        home = np.eye(4)
        home[:3, :3] = Rotation.from_rotvec([np.pi, 0, 0]).as_matrix()  # fingers (+z) point down
        home[:3, 3] = self.params.home_position
        return home

    # verbs -----------------------------------------------------------------------------------------------------------
    def placement(self) -> RobotPlacement:
        return RobotPlacement(self.mount)

    def ee_pose(self) -> np.ndarray:
        position, quaternion = self._pb.getBasePositionAndOrientation(self._body, physicsClientId=self.host.client)
        return _pose(position, quaternion)

    def command_pose(self, pose: np.ndarray) -> None:
        self._target = np.asarray(pose, dtype=np.float64)

    def command_gripper(self, width: float) -> None:
        half = self.params.max_width / 2
        self._finger_target = float(np.clip((self.params.max_width - width) / 2, 0.0, half))

    def joint_state(self) -> np.ndarray:
        return self.gripper.solve_ik(np.linalg.inv(self.mount) @ self.ee_pose())

    def step(self) -> None:
        pb, c = self._pb, self.host.client
        position, quaternion = _pos_quat(self._target)
        pb.changeConstraint(self._constraint, jointChildPivot=position, jointChildFrameOrientation=quaternion,
                            maxForce=self.params.drive_force_n, physicsClientId=c)
        pb.setJointMotorControlArray(self._body, [0, 1], pb.POSITION_CONTROL,
                                     targetPositions=[self._finger_target] * 2,
                                     forces=[self.params.grip_force_n] * 2, physicsClientId=c)
        self.host.step()

    def is_holding(self) -> bool:
        pb, c = self._pb, self.host.client
        touching = [any(pt[2] != self._body for pt in pb.getContactPoints(bodyA=self._body, linkIndexA=link,
                                                                          physicsClientId=c)) for link in (0, 1)]
        closed = [pb.getJointState(self._body, link, physicsClientId=c)[0] for link in (0, 1)]
        not_shut = min(closed) < self.params.max_width / 2 - 0.002  # fingers stopped by something between them
        return all(touching) and not_shut

    def home(self) -> None:
        pb, c = self._pb, self.host.client
        start = self.mount @ self._home_pose()
        position, quaternion = _pos_quat(start)
        pb.resetBasePositionAndOrientation(self._body, position, quaternion, physicsClientId=c)
        pb.resetBaseVelocity(self._body, [0, 0, 0], [0, 0, 0], physicsClientId=c)
        for link in (0, 1):
            pb.resetJointState(self._body, link, 0.0, physicsClientId=c)
        self._target, self._finger_target = start, 0.0
