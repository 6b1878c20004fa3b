"""What an embodiment can reach where it stands: its IK (in its base frame) behind a world-frame, workspace-checked
call. Planning and execution ask reach questions only through this, so neither reads the live simulator."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from partflow.errors import UnreachableError
from partflow.guard import running
from partflow.robots import IDENTITY_PLACEMENT, RobotPlacement

if TYPE_CHECKING:
    from partflow.interfaces import Embodiment


class Reach:
    """IK of ``embodiment`` placed at ``placement``, on world-frame flange poses."""

    def __init__(self, embodiment: Embodiment, placement: RobotPlacement | None = None) -> None:
        self.embodiment = embodiment
        self.placement = placement or IDENTITY_PLACEMENT
        with running(embodiment):
            self.facts = embodiment.end_effector()
            self.flange_from_gripper = np.asarray(embodiment.flange_from_gripper(), dtype=np.float64)
        self._gripper_from_flange = np.linalg.inv(self.flange_from_gripper)

    def flange_pose(self, gripper_pose: np.ndarray) -> np.ndarray:
        """World pose of the flange that puts the canonical gripper frame at ``gripper_pose``."""
        return gripper_pose @ self._gripper_from_flange

    def flange_trajectory(self, trajectory: np.ndarray) -> np.ndarray:
        return np.stack([self.flange_pose(p) for p in trajectory])

    def solve(self, flange_world: np.ndarray, initial: np.ndarray | None = None) -> np.ndarray:
        """Joints that put the flange at ``flange_world``; :class:`UnreachableError` outside the workspace or IK."""
        workspace = self.placement.workspace
        if workspace is not None and not workspace.contains(flange_world[:3, 3]):
            raise UnreachableError(f"flange target {np.round(flange_world[:3, 3], 3).tolist()} is outside the "
                                   f"workspace {list(workspace.low)} .. {list(workspace.high)}")
        with running(self.embodiment):
            return self.embodiment.solve_ik(self.placement.to_base(flange_world), initial)

    def error(self, flange_world: np.ndarray, joints: np.ndarray) -> tuple[float, float]:
        """FK(IK) residual of a solution: (millimetres, degrees)."""
        with running(self.embodiment):
            achieved = self.placement.to_world(self.embodiment.forward_kinematics(joints))
        dp = 1000 * float(np.linalg.norm(achieved[:3, 3] - flange_world[:3, 3]))
        cos = (np.trace(achieved[:3, :3].T @ flange_world[:3, :3]) - 1) / 2
        return dp, float(np.rad2deg(np.arccos(np.clip(cos, -1.0, 1.0))))
