"""A free-floating parallel-jaw gripper: the simplest embodiment that still has a workspace and a finger model."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from partflow.errors import InputError, UnreachableError
from partflow.interfaces import Embodiment, GripperModel
from partflow_example_embodiment.params import FloatingGripperParams


class FloatingGripper(Embodiment):
    """Joints are ``[x, y, z, rx, ry, rz]``: the flange position and rotation vector in the world frame."""

    def __init__(self, params: FloatingGripperParams | None = None) -> None:
        super().__init__(params or FloatingGripperParams())

    def gripper_model(self) -> GripperModel:
        w = self.params.max_width
        finger = (0.005, 0.01, 0.0225)
        return GripperModel(
            max_width=w, finger_depth=0.045,
            finger_boxes=(((-(w / 2 + 0.005), 0.0, -0.0225), finger), (((w / 2 + 0.005), 0.0, -0.0225), finger)),
            palm_boxes=(((0.0, 0.0, -0.055), (w / 2 + 0.01, 0.012, 0.01)),),
        )

    def flange_from_gripper(self) -> np.ndarray:
        offset = np.eye(4)
        offset[2, 3] = self.params.tcp_offset  # the fingertip centre sits tcp_offset ahead of the flange along +z
        return offset

    def solve_ik(self, flange_pose: np.ndarray, initial: np.ndarray | None = None) -> np.ndarray:
        pose = np.asarray(flange_pose, dtype=np.float64)
        if pose.shape != (4, 4) or not np.all(np.isfinite(pose)):
            raise InputError(f"flange pose must be a finite 4x4 matrix, got shape {pose.shape}")
        lo, hi = np.array(self.params.workspace_min), np.array(self.params.workspace_max)
        p = pose[:3, 3]
        if np.any(p < lo) or np.any(p > hi):
            raise UnreachableError(f"floating gripper cannot reach {np.round(p, 3).tolist()}: outside its workspace box "
                                   f"{lo.tolist()} .. {hi.tolist()}")
        return np.concatenate([p, Rotation.from_matrix(pose[:3, :3]).as_rotvec()])

    def forward_kinematics(self, joints: np.ndarray) -> np.ndarray:
        q = np.asarray(joints, dtype=np.float64)
        if q.shape != (6,):
            raise InputError(f"floating gripper joints are [x, y, z, rx, ry, rz], got shape {q.shape}")
        pose = np.eye(4)
        pose[:3, :3] = Rotation.from_rotvec(q[3:]).as_matrix()
        pose[:3, 3] = q[:3]
        return pose
