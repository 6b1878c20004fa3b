"""The Sawyer's driver in a Meta-World scene: the execution policy's verbs on a :class:`MetaWorldHost`.

The hand is welded to a mocap body; the driver commands the hand in full SE(3) by setting the mocap target
(:meth:`MetaWorldHost.set_mocap_target`), and each :meth:`SawyerDriver.step` is one Meta-World ``env.step``. The
weld is soft: under gravity, a held part's weight or a stretched arm the hand settles centimetres short of the
target, so the mocap leads the commanded pose by an integral of the hand's position error (``weld_gain``, capped at
``weld_lead_max_m``), as Meta-World's own experts do by commanding deltas from the hand.
"""

from __future__ import annotations

import numpy as np
from partflow_metaworld.host import GRIPPER_CLOSED, GRIPPER_OPEN, MetaWorldHost
from scipy.spatial.transform import Rotation

from partflow.errors import InputError
from partflow.robots import RobotDriver, RobotPlacement
from partflow.types import check_pose
from partflow_sawyer.kinematics import ARM_JOINTS, HAND_BODY
from partflow_sawyer.params import SawyerParams

FINGER_BODIES = ("rightclaw", "leftclaw")
"""The two finger bodies (each with its pad below it)."""
ROBOT_ROOT = "base"
"""The root body of the Sawyer in every Meta-World scene."""


def quat_wxyz(rotation: np.ndarray) -> np.ndarray:
    """MuJoCo's ``(w, x, y, z)`` quaternion of a rotation matrix."""
    x, y, z, w = Rotation.from_matrix(rotation).as_quat()
    return np.array([w, x, y, z])


def subtree(model, root: int) -> set[int]:
    """Body ids of ``root`` and every body below it."""
    out = {root}
    for b in range(root + 1, model.nbody):  # MuJoCo orders bodies parents first
        if int(model.body_parentid[b]) in out:
            out.add(b)
    return out


class SawyerDriver(RobotDriver):
    """Meta-World's resident Sawyer, driven through its hand's mocap weld and Meta-World's gripper action."""

    def __init__(self, host: MetaWorldHost, params: SawyerParams, max_width: float) -> None:
        self.host, self.p, self.max_width = host, params, float(max_width)
        model = host.model
        self._hand = model.body(HAND_BODY).id
        self._qpos_adr = np.array([model.joint(name).qposadr[0] for name in ARM_JOINTS])
        robot = subtree(model, model.body(ROBOT_ROOT).id)
        self._robot = robot | {b for b in range(model.nbody) if model.body_mocapid[b] >= 0}
        self._fingers = [subtree(model, model.body(name).id) for name in FINGER_BODIES]
        self._placement = RobotPlacement(np.eye(4), host.workspace)
        self._target: np.ndarray | None = None
        self._lead = np.zeros(3)

    def placement(self) -> RobotPlacement:
        """Identity base (the Sawyer's kinematics work in Meta-World's world frame); the workspace is the mocap box."""
        return self._placement

    def ee_pose(self) -> np.ndarray:
        """The world pose of the ``hand`` body (the flange)."""
        data = self.host.data
        pose = np.eye(4)
        pose[:3, :3] = data.xmat[self._hand].reshape(3, 3)
        pose[:3, 3] = data.xpos[self._hand]
        return pose

    def command_pose(self, pose: np.ndarray) -> None:
        """The hand's world-pose target for the coming steps (the mocap leads it, see the module)."""
        self._target = check_pose("Sawyer hand target", pose).copy()

    def commanded_pose(self) -> np.ndarray:
        """The last commanded hand pose (kept across plans: the mocap, leading it, stays where it is when a new plan
        starts from it), or the mocap target before any command."""
        if self._target is not None:
            return self._target.copy()
        pos, quat = self.host.mocap_target()
        pose = np.eye(4)
        pose[:3, :3] = Rotation.from_quat(np.roll(quat, -1)).as_matrix()  # (w, x, y, z) -> scipy's (x, y, z, w)
        pose[:3, 3] = pos
        return pose

    def command_gripper(self, width: float) -> None:
        """``max_width`` (or more) opens the fingers fully (action -1), 0 closes them with full force (+1);
        linear in between."""
        width = float(width)
        if not np.isfinite(width) or width < 0:
            raise InputError(f"gripper width must be a finite number of metres >= 0, got {width}")
        opening = min(width / self.max_width, 1.0)
        self.host.set_gripper(GRIPPER_CLOSED + (GRIPPER_OPEN - GRIPPER_CLOSED) * opening)

    def joint_state(self) -> np.ndarray:
        """The seven arm joint angles."""
        return self.host.data.qpos[self._qpos_adr].copy()

    def step(self) -> None:
        """One env step toward the commanded pose, the mocap led by the weld integral (before any command, the
        mocap stays where it is)."""
        if self._target is not None:
            if self.p.weld_gain > 0:
                lead = self._lead + self.p.weld_gain * (self._target[:3, 3] - self.ee_pose()[:3, 3])
                norm = float(np.linalg.norm(lead))
                cap = self.p.weld_lead_max_m
                self._lead = lead if norm <= cap else lead * (cap / norm)
            self.host.set_mocap_target(self._target[:3, 3] + self._lead, quat_wxyz(self._target[:3, :3]))
        self.host.step()

    def is_holding(self) -> bool:
        """Both fingers touch the same movable body that is not the robot (a part, a handle; not the table)."""
        model, data = self.host.model, self.host.data
        touched: list[set[int]] = [set(), set()]
        for k in range(data.ncon):
            b1, b2 = (int(model.geom_bodyid[g]) for g in (data.contact[k].geom1, data.contact[k].geom2))
            for finger, seen in zip(self._fingers, touched, strict=True):
                if b1 in finger and b2 not in self._robot:
                    seen.add(b2)
                elif b2 in finger and b1 not in self._robot:
                    seen.add(b1)
        return any(self._movable(model, b) for b in touched[0] & touched[1])

    @staticmethod
    def _movable(model, body: int) -> bool:
        while body != 0:
            if model.body_jntnum[body] > 0:
                return True
            body = int(model.body_parentid[body])
        return False
