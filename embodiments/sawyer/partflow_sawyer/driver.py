"""The Sawyer's driver: the execution policy's verbs on the Sawyer's hand mocap weld, in a Meta-World scene (the
resident robot, :class:`~partflow_sawyer.hosts.MetaWorldSawyer`) or inserted into another MuJoCo world
(:class:`~partflow_sawyer.hosts.InsertedSawyer`).

The hand is welded to a mocap body; the driver commands the hand in full SE(3) by setting the mocap target, and each
:meth:`SawyerDriver.step` is one control step of the host (in Meta-World one ``env.step``). The weld is soft: under
gravity, a held part's weight or a stretched arm the hand settles centimetres short of the target, so the mocap
leads the commanded pose by an integral of the hand's position error (``weld_gain``, capped at ``weld_lead_max_m``),
as Meta-World's own experts do by commanding deltas from the hand.
"""

from __future__ import annotations

import numpy as np
from partflow_metaworld.host import GRIPPER_CLOSED, GRIPPER_OPEN
from scipy.spatial.transform import Rotation

from partflow.errors import InputError
from partflow.robots import RobotDriver, RobotPlacement
from partflow.types import check_pose
from partflow_sawyer.hosts import InsertedSawyer, SawyerHost
from partflow_sawyer.kinematics import ARM_JOINTS, HAND_BODY
from partflow_sawyer.mujoco_model import ROBOT_ROOT
from partflow_sawyer.params import SawyerParams

FINGER_BODIES = ("rightclaw", "leftclaw")
"""The two finger bodies (each with its pad below it)."""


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
    """A Sawyer driven through its hand's mocap weld and Meta-World's gripper action, on either host."""

    def __init__(self, host: SawyerHost, params: SawyerParams, max_width: float,
                 home_joints: np.ndarray | None = None) -> None:
        """``home_joints``: the arm configuration :meth:`home` puts an inserted Sawyer in (a Meta-World scene homes
        its own Sawyer at every reset)."""
        self.host, self.p, self.max_width = host, params, float(max_width)
        self._home = None if home_joints is None else np.asarray(home_joints, dtype=np.float64).copy()
        model = host.model
        self._hand = model.body(host.name(HAND_BODY)).id
        joints = [model.joint(host.name(name)) for name in ARM_JOINTS]
        self._qpos_adr = np.array([j.qposadr[0] for j in joints])
        self._dof_adr = np.array([j.dofadr[0] for j in joints])
        robot = subtree(model, model.body(host.name(ROBOT_ROOT)).id)
        self._robot = robot | {b for b in range(model.nbody) if model.body_mocapid[b] >= 0}
        self._fingers = [subtree(model, model.body(host.name(name)).id) for name in FINGER_BODIES]
        self._target: np.ndarray | None = None
        self._lead = np.zeros(3)

    def placement(self) -> RobotPlacement:
        """The host's placement: in Meta-World the identity base (the Sawyer's kinematics work in its world frame)
        and the mocap box; inserted, the base frame at the mount and a workspace from the kinematics."""
        return self.host.placement

    def home(self) -> None:
        """An inserted Sawyer: the arm at its home joints, fingers open, the mocap on the hand, no command, no lead.
        In Meta-World nothing (the scene's reset homes its Sawyer)."""
        self._target, self._lead = None, np.zeros(3)
        if isinstance(self.host, InsertedSawyer) and self._home is not None:
            self.host.home(self._qpos_adr, self._dof_adr, self._home, self._hand)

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
