"""A free-floating parallel-jaw gripper: the simplest embodiment that still has a workspace, a finger model and a
simulator driver (PyBullet, inserted into the scene at the mount pose the suite gives)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from partflow.end_effector import EndEffectorFacts
from partflow.errors import InputError, UnreachableError
from partflow.execution import ExecutionProfile
from partflow.interfaces import Embodiment, GripperModel
from partflow.robots import Host, Meeting, PyBulletHost, RobotDriver, RobotSlot, Simulator, Support, UnsupportedPairError
from partflow_example_embodiment.params import FloatingGripperParams

FINGER_HALF = (0.005, 0.01, 0.0225)
"""Half extents of each finger box (x thickness, y width, z length), canonical gripper frame."""


class FloatingGripper(Embodiment):
    """Joints are ``[x, y, z, rx, ry, rz]``: the flange position and rotation vector in the robot's base frame
    (the mount pose the scene gives)."""

    supports = (Support(Simulator.PYBULLET, Meeting.INSERT),)

    def __init__(self, params: FloatingGripperParams | None = None) -> None:
        super().__init__(params or FloatingGripperParams())

    # facts -------------------------------------------------------------------------------------------------------------
    def end_effector(self) -> EndEffectorFacts:
        # a parallel jaw: a half turn about the approach leaves a grasp unchanged; the 4.5 cm fingers still hold a
        # part 1.5 cm shallower
        return EndEffectorFacts(approach_distance_m=self.params.approach_distance_m, grasp_turns=(0.0, np.pi),
                                grasp_shallower_m=(0.0, 0.005, 0.01, 0.015), contact_turns=(0.0, np.pi / 2),
                                contact_offset_m=0.01, contact_tilt_deg=15.0)

    def gripper_model(self) -> GripperModel:
        w = self.params.max_width
        x = w / 2 + FINGER_HALF[0]
        return GripperModel(
            max_width=w, finger_depth=2 * FINGER_HALF[2],
            finger_boxes=(((-x, 0.0, -FINGER_HALF[2]), FINGER_HALF), ((x, 0.0, -FINGER_HALF[2]), FINGER_HALF)),
            palm_boxes=(((0.0, 0.0, -0.055), (w / 2 + 0.01, 0.012, 0.01)),),
        )

    def flange_from_gripper(self) -> np.ndarray:
        offset = np.eye(4)
        offset[2, 3] = self.params.tcp_offset  # the fingertip centre sits tcp_offset ahead of the flange along +z
        return offset

    def execution_profile(self) -> ExecutionProfile:
        return ExecutionProfile(approach_step_m=0.005, move_step_m=0.01, follow_step_m=0.006, close_steps=20)

    # kinematics (pure: the "joints" are the flange pose) ---------------------------------------------------------------
    def solve_ik(self, flange_pose: np.ndarray, initial: np.ndarray | None = None) -> np.ndarray:
        pose = np.asarray(flange_pose, dtype=np.float64)
        if pose.shape != (4, 4) or not np.all(np.isfinite(pose)):
            raise InputError(f"flange pose must be a finite 4x4 matrix, got shape {pose.shape}")
        lo, hi = np.array(self.params.workspace_min), np.array(self.params.workspace_max)
        p = pose[:3, 3]
        if np.any(p < lo) or np.any(p > hi):
            raise UnreachableError(f"floating gripper cannot reach {np.round(p, 3).tolist()}: outside its workspace box "
                                   f"{lo.tolist()} .. {hi.tolist()} (base frame)")
        return np.concatenate([p, Rotation.from_matrix(pose[:3, :3]).as_rotvec()])

    def forward_kinematics(self, joints: np.ndarray) -> np.ndarray:
        q = np.asarray(joints, dtype=np.float64)
        if q.shape != (6,):
            raise InputError(f"floating gripper joints are [x, y, z, rx, ry, rz], got shape {q.shape}")
        pose = np.eye(4)
        pose[:3, :3] = Rotation.from_rotvec(q[3:]).as_matrix()
        pose[:3, 3] = q[:3]
        return pose

    # the simulator ---------------------------------------------------------------------------------------------------
    def insert(self, host: Host, slot: RobotSlot) -> None:
        if not isinstance(host, PyBulletHost):
            raise UnsupportedPairError(f"{self.label} inserts itself only into PyBullet scenes")
        # the body is made in connect(): PyBullet adds bodies at any time, there is no build phase

    def connect(self, host: Host, slot: RobotSlot) -> RobotDriver:
        if not isinstance(host, PyBulletHost) or slot.support not in self.supports:
            raise UnsupportedPairError(f"{self.label} has no driver for {slot.support}")
        from partflow_example_embodiment.pybullet_driver import FloatingGripperDriver

        return FloatingGripperDriver(self, host, slot)
