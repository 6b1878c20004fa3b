"""The Panda in a MuJoCo host (attached by :func:`partflow_panda.mujoco_model.attach_panda`): position actuators on
the arm and both fingers, IK on the embodiment's private PyBullet client, collision queries on a scratch copy."""

from __future__ import annotations

import copy
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from partflow.errors import ConfigError
from partflow.robots import MuJoCoHost, RobotSlot
from partflow_panda import model
from partflow_panda.driver_base import PandaDriver
from partflow_panda.kinematics import check_joints
from partflow_panda.mujoco_model import PREFIX, arm_actuator, finger_actuator

if TYPE_CHECKING:
    from partflow_panda.embodiment import PandaEmbodiment


def _ids(m: mujoco.MjModel, kind: mujoco.mjtObj, names: list[str]) -> np.ndarray:
    ids = [mujoco.mj_name2id(m, kind, name) for name in names]
    missing = [n for n, i in zip(names, ids, strict=True) if i < 0]
    if missing:
        raise ConfigError(f"the MuJoCo host's model has no {missing} (was the Panda attached with attach_panda?)")
    return np.array(ids)


class PandaMuJoCoDriver(PandaDriver):
    """One Panda in a compiled :class:`MuJoCoHost`; the flange is the body ``panda/panda_grasptarget``."""

    def __init__(self, embodiment: PandaEmbodiment, host: MuJoCoHost, slot: RobotSlot) -> None:
        self.embodiment, self.host = embodiment, host
        super().__init__(embodiment, host, slot)
        m = host.model
        joints = _ids(m, mujoco.mjtObj.mjOBJ_JOINT, [PREFIX + n for n in model.ARM_JOINTS])
        fingers = _ids(m, mujoco.mjtObj.mjOBJ_JOINT, [PREFIX + n for n in model.FINGER_JOINTS])
        self._qpos, self._dof = m.jnt_qposadr[joints], m.jnt_dofadr[joints]
        self._finger_qpos, self._finger_dof = m.jnt_qposadr[fingers], m.jnt_dofadr[fingers]
        self._arm_act = _ids(m, mujoco.mjtObj.mjOBJ_ACTUATOR, [arm_actuator(i) for i in range(7)])
        self._finger_act = _ids(m, mujoco.mjtObj.mjOBJ_ACTUATOR, [finger_actuator(i) for i in range(2)])
        self._flange = _ids(m, mujoco.mjtObj.mjOBJ_BODY, [PREFIX + model.FLANGE_LINK])[0]
        finger_bodies = _ids(m, mujoco.mjtObj.mjOBJ_BODY, [PREFIX + n for n in model.FINGER_LINKS])
        base = _ids(m, mujoco.mjtObj.mjOBJ_BODY, [PREFIX + "panda_link0"])[0]
        self._robot_geom = m.body_rootid[m.geom_bodyid] == m.body_rootid[base]
        self._moving_geom = self._robot_geom & (m.geom_bodyid != base)
        """Robot geoms the collision query checks: all but the base's, which stands on its mount."""
        self._finger_geoms = [set(np.flatnonzero(m.geom_bodyid == b)) for b in finger_bodies]
        self._lower, self._upper = m.jnt_range[joints, 0].copy(), m.jnt_range[joints, 1].copy()
        self._scratch: tuple[mujoco.MjModel, mujoco.MjData] | None = None
        self.home()

    # verbs ----------------------------------------------------------------------------------------------------------
    def ee_pose(self) -> np.ndarray:
        d = self.host.data
        pose = np.eye(4)
        pose[:3, :3] = d.xmat[self._flange].reshape(3, 3)
        pose[:3, 3] = d.xpos[self._flange]
        return pose

    def joint_state(self) -> np.ndarray:
        return self.host.data.qpos[self._qpos].copy()

    def finger_opening(self) -> float:
        """Sum of the two finger joints (0 shut, 0.08 fully open)."""
        return float(self.host.data.qpos[self._finger_qpos].sum())

    def step(self) -> None:
        d = self.host.data
        d.ctrl[self._arm_act] = self._arm.advance()
        d.ctrl[self._finger_act] = self._finger_target
        self.host.step()

    def is_holding(self) -> bool:
        """Both fingers touch a geom that is not the robot's, and the jaw stopped short of shutting."""
        d = self.host.data
        touching = [False, False]
        for c in d.contact[: d.ncon]:
            for mine, other in ((c.geom1, c.geom2), (c.geom2, c.geom1)):
                if self._robot_geom[other]:
                    continue
                for k, geoms in enumerate(self._finger_geoms):
                    touching[k] = touching[k] or mine in geoms
        return all(touching) and self.finger_opening() >= self.params.min_hold_width_m

    def home(self) -> None:
        """The ready pose, fingers open, at rest, with the actuators holding it."""
        m, d = self.host.model, self.host.data
        d.qpos[self._qpos], d.qvel[self._dof] = model.READY, 0.0
        d.qpos[self._finger_qpos], d.qvel[self._finger_dof] = model.FINGER_OPEN, 0.0
        self._arm.reset(np.asarray(model.READY))
        self._finger_target = model.FINGER_OPEN
        d.ctrl[self._arm_act], d.ctrl[self._finger_act] = self._arm.target, self._finger_target
        mujoco.mj_forward(m, d)

    def joint_limits(self) -> tuple[np.ndarray, np.ndarray]:
        return self._lower.copy(), self._upper.copy()

    def collision_free(self, joints: np.ndarray) -> bool:
        """Whether the robot at ``joints`` stays ``collision_margin_m`` from every non-robot geom (its base, which
        stands on its mount, left out): the live state is
        copied into a scratch MjData of a model copy whose robot geoms carry that margin (the live data is not
        touched), the arm set, and the contacts of ``mj_collision`` read."""
        q = check_joints(joints)
        m, d = self._scratch_pair()
        d.qpos[:] = self.host.data.qpos
        d.qpos[self._qpos] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
        for c in d.contact[: d.ncon]:
            robot = self._robot_geom[c.geom1], self._robot_geom[c.geom2]
            moving = self._moving_geom[c.geom1] or self._moving_geom[c.geom2]
            if robot[0] != robot[1] and moving and c.dist < self.params.collision_margin_m:
                return False
        return True

    def _scratch_pair(self) -> tuple[mujoco.MjModel, mujoco.MjData]:
        if self._scratch is None:
            m = copy.copy(self.host.model)
            m.geom_margin[self._robot_geom] = self.params.collision_margin_m
            self._scratch = (m, mujoco.MjData(m))
        return self._scratch

