"""The two MuJoCo hosts a Sawyer lives in, behind one small interface the driver uses: its hand's mocap target, its
gripper action, the control step, its names and its placement.

* :class:`MetaWorldSawyer`: the Sawyer a Meta-World scene holds (adopted); Meta-World's ``env.step`` applies the
  mocap target (clipped to the task's mocap box) and the gripper action.
* :class:`InsertedSawyer`: the Sawyer :func:`partflow_sawyer.mujoco_model.attach_sawyer` put into any other
  :class:`~partflow.robots.MuJoCoHost`; the driver writes ``data.mocap_pos/quat`` of the prefixed mocap body and the
  finger ``ctrl`` itself (as Meta-World does: ``ctrl = (a, -a)``), then steps the host.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import mujoco
import numpy as np
from partflow_metaworld.host import GRIPPER_CLOSED, GRIPPER_OPEN, MetaWorldHost

from partflow.errors import ConfigError, InputError
from partflow.robots import MuJoCoHost, RobotPlacement, Workspace
from partflow_sawyer.mujoco_model import FINGER_ACTUATORS, FINGER_JOINTS, MOCAP_BODY, PREFIX


class SawyerHost(ABC):
    """What the Sawyer's driver needs of the simulator its robot lives in."""

    def __init__(self, host: MuJoCoHost, prefix: str, placement: RobotPlacement) -> None:
        self.host, self.prefix, self.placement = host, prefix, placement

    @property
    def model(self) -> mujoco.MjModel:
        """The host's compiled model."""
        return self.host.model

    @property
    def data(self) -> mujoco.MjData:
        """The host's live data."""
        return self.host.data

    def name(self, element: str) -> str:
        """The host's name of one of the Sawyer's elements (``hand`` -> ``sawyer/hand`` when inserted)."""
        return self.prefix + element

    @abstractmethod
    def mocap_target(self) -> tuple[np.ndarray, np.ndarray]:
        """The hand's mocap target the next step applies: world position (3,) and quaternion ``(w, x, y, z)``."""

    @abstractmethod
    def set_mocap_target(self, pos: np.ndarray, quat: np.ndarray) -> None:
        """The hand's absolute mocap target for the coming steps (world position, quaternion ``(w, x, y, z)``)."""

    @abstractmethod
    def set_gripper(self, action: float) -> None:
        """Meta-World's gripper action for the coming steps: +1 closes with full force, -1 opens fully."""

    @abstractmethod
    def step(self) -> None:
        """Apply the targets and advance one control step."""


class MetaWorldSawyer(SawyerHost):
    """The resident Sawyer of a Meta-World scene (names unprefixed, the base at the world origin)."""

    def __init__(self, host: MetaWorldHost) -> None:
        super().__init__(host, "", RobotPlacement(np.eye(4), host.workspace))
        self.mw = host

    def mocap_target(self) -> tuple[np.ndarray, np.ndarray]:
        return self.mw.mocap_target()

    def set_mocap_target(self, pos: np.ndarray, quat: np.ndarray) -> None:
        self.mw.set_mocap_target(pos, quat)

    def set_gripper(self, action: float) -> None:
        self.mw.set_gripper(action)

    def step(self) -> None:
        self.mw.step()


class InsertedSawyer(SawyerHost):
    """The Sawyer attached to another MuJoCo world under :data:`~partflow_sawyer.mujoco_model.PREFIX`; mocap
    targets are clipped to the placement's workspace (as Meta-World clips them to its mocap box)."""

    def __init__(self, host: MuJoCoHost, placement: RobotPlacement) -> None:
        if placement.workspace is None:
            raise InputError("an inserted Sawyer needs a workspace box to clip its mocap targets to")
        super().__init__(host, PREFIX, placement)
        model = host.model
        body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, self.name(MOCAP_BODY))
        acts = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, self.name(a)) for a in FINGER_ACTUATORS]
        if body < 0 or model.body_mocapid[body] < 0 or min(acts) < 0:
            raise ConfigError(f"the MuJoCo host's model holds no Sawyer under {PREFIX!r} (no mocap body "
                              f"{self.name(MOCAP_BODY)!r} or finger actuators): was it inserted with attach_sawyer?")
        self._mocap, self._acts = int(model.body_mocapid[body]), np.array(acts)
        self._workspace: Workspace = placement.workspace
        self._pos, self._quat = self.data.mocap_pos[self._mocap].copy(), self.data.mocap_quat[self._mocap].copy()
        self._gripper = GRIPPER_OPEN

    def mocap_target(self) -> tuple[np.ndarray, np.ndarray]:
        return self._pos.copy(), self._quat.copy()

    def set_mocap_target(self, pos: np.ndarray, quat: np.ndarray) -> None:
        quat = np.asarray(quat, dtype=np.float64)
        self._pos = self._workspace.clip(pos)
        self._quat = quat / np.linalg.norm(quat)

    def set_gripper(self, action: float) -> None:
        self._gripper = float(np.clip(action, GRIPPER_OPEN, GRIPPER_CLOSED))

    def step(self) -> None:
        self._apply()
        self.host.step()

    def _apply(self) -> None:
        data = self.data
        data.mocap_pos[self._mocap], data.mocap_quat[self._mocap] = self._pos, self._quat
        data.ctrl[self._acts] = (self._gripper, -self._gripper)

    def home(self, qpos_adr: np.ndarray, dof_adr: np.ndarray, joints: np.ndarray, hand: int) -> None:
        """The arm at ``joints`` at rest, the fingers open, the mocap on the hand (so the weld holds it there)."""
        model, data = self.model, self.data
        fingers = [model.joint(self.name(j)) for j in FINGER_JOINTS]
        data.qpos[qpos_adr], data.qvel[dof_adr] = joints, 0.0
        for joint in fingers:
            data.qpos[joint.qposadr[0]], data.qvel[joint.dofadr[0]] = 0.0, 0.0
        mujoco.mj_kinematics(model, data)
        pos = data.xpos[hand].copy()
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, data.xmat[hand])
        self._pos, self._quat, self._gripper = pos, quat, GRIPPER_OPEN
        self._apply()
        mujoco.mj_forward(model, data)
