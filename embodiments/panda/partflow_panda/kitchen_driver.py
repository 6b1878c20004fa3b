"""The Panda driving Franka Kitchen's resident Franka (adopted, not inserted): the kitchen's own position actuators
on the seven arm joints and both fingers, IK on a private copy of the kitchen model
(:class:`~partflow_panda.kitchen_kinematics.KitchenKinematics`), collision queries on a scratch copy
(:class:`~partflow_panda.mujoco_contacts.MuJoCoRobotContacts`), holds read from finger contacts.

The kitchen's robot has no gravity compensation and stiff joint damping (100 N m s/rad on joints 1-4), so a bare
position target sags (about 0.03 rad on joint 3 at the keyframe, over a centimetre at the hand): each step adds the
joint's bias force (gravity and Coriolis) divided by the actuator's gain to its target, so the loop's steady state is
the target itself. Its speed is capped by the damping (87 N m / 100 N m s/rad), so the joint target moves at most
:data:`SPEED_FRACTION` of that per second.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import mujoco
import numpy as np

from partflow.robots import MuJoCoHost, RobotDriver, RobotPlacement
from partflow_panda import kitchen_model as km
from partflow_panda import model
from partflow_panda.joint_target import JointTarget
from partflow_panda.kitchen_kinematics import KitchenKinematics, named_ids
from partflow_panda.mujoco_contacts import MuJoCoRobotContacts

if TYPE_CHECKING:
    from partflow_panda.embodiment import PandaEmbodiment

SPEED_FRACTION = 0.5
"""Of the speed each joint's actuator force can hold against its damping."""


class KitchenFrankaDriver(RobotDriver):
    """The kitchen's Franka in its :class:`MuJoCoHost`; the flange is the Panda's ``panda_grasptarget`` on the
    kitchen's hand (:mod:`partflow_panda.kitchen_model`). Joints, actuators and bodies are found by name."""

    joint_space = True

    def __init__(self, embodiment: PandaEmbodiment, host: MuJoCoHost, kinematics: KitchenKinematics) -> None:
        self.embodiment, self.params, self.host, self.kinematics = embodiment, embodiment.params, host, kinematics
        m = host.model
        joints = named_ids(m, mujoco.mjtObj.mjOBJ_JOINT, km.ARM_JOINTS)
        fingers = named_ids(m, mujoco.mjtObj.mjOBJ_JOINT, km.FINGER_JOINTS)
        self._qpos, self._dof = m.jnt_qposadr[joints], m.jnt_dofadr[joints]
        self._finger_qpos = m.jnt_qposadr[fingers]
        self._arm_act = named_ids(m, mujoco.mjtObj.mjOBJ_ACTUATOR, km.ARM_ACTUATORS)
        self._finger_act = named_ids(m, mujoco.mjtObj.mjOBJ_ACTUATOR, km.FINGER_ACTUATORS)
        self._gain = m.actuator_gainprm[self._arm_act, 0].copy()
        self._wrist = int(named_ids(m, mujoco.mjtObj.mjOBJ_BODY, (km.WRIST_BODY,))[0])
        base = int(named_ids(m, mujoco.mjtObj.mjOBJ_BODY, (km.BASE_BODY,))[0])
        # the pedestal the base stands on is the robot's root body and rests on the floor: the base-and-pedestal
        # geoms are the fixed ones collision_free leaves out, so the query starts at the root
        self._contacts = MuJoCoRobotContacts(host, int(m.body_rootid[base]), self._qpos, self.params.collision_margin_m)
        finger_bodies = named_ids(m, mujoco.mjtObj.mjOBJ_BODY, km.FINGER_BODIES)
        self._finger_geoms = [set(np.flatnonzero(m.geom_bodyid == b)) for b in finger_bodies]
        self._arm = JointTarget(kinematics, host.control_dt)
        force = m.actuator_forcerange[self._arm_act, 1]
        self._arm.max_step = np.minimum(self._arm.max_step,
                                        SPEED_FRACTION * force / m.dof_damping[self._dof] * host.control_dt)
        self._finger_target = model.FINGER_OPEN
        self.home()

    # verbs ----------------------------------------------------------------------------------------------------------
    def placement(self) -> RobotPlacement:
        """The base (``panda0_link0``) where the kitchen model puts it: the base is never moved."""
        return RobotPlacement(self.kinematics.base_pose.copy())

    def ee_pose(self) -> np.ndarray:
        d = self.host.data
        wrist = np.eye(4)
        wrist[:3, :3] = d.xmat[self._wrist].reshape(3, 3)
        wrist[:3, 3] = d.xpos[self._wrist]
        return wrist @ self.kinematics.wrist_from_flange

    def command_pose(self, pose: np.ndarray) -> None:
        """IK of the base-frame pose on the private model copy, continuing from the last IK goal."""
        self._arm.to_pose(np.linalg.inv(self.kinematics.base_pose) @ np.asarray(pose, dtype=np.float64))

    def command_joints(self, joints: np.ndarray) -> None:
        self._arm.to_joints(joints)

    def command_gripper(self, width: float) -> None:
        """The Panda's finger mapping (each finger 0..0.04 m; the kitchen's pads meet at 0 as the URDF's do)."""
        max_width = self.embodiment.gripper_model().max_width
        self._finger_target = float(np.clip(model.FINGER_OPEN - (max_width - width) / 2, 0.0, model.FINGER_OPEN))

    def joint_state(self) -> np.ndarray:
        return self.host.data.qpos[self._qpos].copy()

    def finger_opening(self) -> float:
        """Sum of the two finger joints (0 shut, 0.08 fully open)."""
        return float(self.host.data.qpos[self._finger_qpos].sum())

    def step(self) -> None:
        d = self.host.data
        # the bias force feed-forward: without it the undamped-by-gravcomp arm sags off its target
        d.ctrl[self._arm_act] = self._arm.advance() + d.qfrc_bias[self._dof] / self._gain
        d.ctrl[self._finger_act] = self._finger_target
        self.host.step()

    def is_holding(self) -> bool:
        """Both fingers touch a geom that is not the robot's, and the jaw stopped short of shutting."""
        return all(self._contacts.touching(self._finger_geoms)) and self.finger_opening() >= self.params.min_hold_width_m

    def home(self) -> None:
        """Hold the arm where the scene's reset put it (the kitchen seeds that pose), fingers commanded open."""
        mujoco.mj_forward(self.host.model, self.host.data)  # qfrc_bias of the reset state, for the first step
        self._arm.reset(self.joint_state())
        self._finger_target = model.FINGER_OPEN

    def joint_limits(self) -> tuple[np.ndarray, np.ndarray]:
        return self.kinematics.lower.copy(), self.kinematics.upper.copy()

    def collision_free(self, joints: np.ndarray) -> bool:
        """Whether the robot at ``joints`` stays ``collision_margin_m`` from every non-robot geom, on a scratch copy
        of the model (:class:`MuJoCoRobotContacts`; the live data is not touched)."""
        return self._contacts.collision_free(joints)
