"""The Panda + LEAP robot in a SAPIEN host: loaded into the host's scene at the slot's mount, driven by per-joint drive
targets (the arm: IK on the embodiment's private scene, rate limited to the Panda's joint speeds; the hand: the pinch
synergy at the ramped opening), with gravity, Coriolis and centrifugal forces compensated every control step.

Self-collision is off for the whole robot (one collision group): the MJCF itself excludes the hand's palm-phalanx
pairs, and the arm's links overlap at their joints as in PyBullet. Only public SAPIEN calls on the host's scene.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import sapien
from partflow_panda import model as panda
from partflow_panda.joint_target import JointTarget
from partflow_panda.kinematics import check_joints

from partflow.errors import ConfigError, InputError
from partflow.robots import RobotDriver, RobotPlacement, RobotSlot, SapienHost
from partflow_leap_hand.hand_model import PALM, load
from partflow_leap_hand.kinematics import joint_indices, load_robot
from partflow_leap_hand.synergy import INDEX_TIP, THUMB_TIP, gap_along, table, tip_points
from partflow_leap_hand.urdf import FLANGE_LINK, LINK_PREFIX

if TYPE_CHECKING:
    from partflow_leap_hand.embodiment import LeapHandEmbodiment

ROBOT_GROUPS = [1, 1, 1 << 3, 0x1EA9]
"""Collision groups of every robot shape: collide with the scene (bits 0/1, SAPIEN's default), never with each other
(the same bit in the third word and the same id in the fourth)."""
PAD_LINKS = {"th": LINK_PREFIX + THUMB_TIP[0], "if": LINK_PREFIX + INDEX_TIP[0]}
CONTACT_IMPULSE = 1e-6
"""A contact point with less impulse than this (N s) does not count as touching."""


def insert_robot(host: SapienHost, mount: np.ndarray, embodiment: LeapHandEmbodiment) -> object:
    """Load the robot into ``host.scene`` with its base at ``mount``; shapes, materials and drives set up."""
    p = embodiment.params
    robot = load_robot(host.scene)
    robot.set_root_pose(sapien.Pose(np.asarray(mount, dtype=np.float64)))
    material = sapien.physx.PhysxMaterial(p.pad_friction, p.pad_friction, 0.0)
    for link in robot.links:
        for shape in link.collision_shapes:
            shape.set_collision_groups(ROBOT_GROUPS)
            if link.name.startswith(LINK_PREFIX):
                shape.set_physical_material(material)
    arm = set(panda.ARM_JOINTS)
    for joint in robot.active_joints:
        if joint.name in arm:
            effort = panda.joint_limit(joint.name, "effort")
            joint.set_drive_properties(p.arm_stiffness, p.arm_damping, force_limit=effort)
        else:
            joint.set_drive_properties(p.hand_stiffness, p.hand_damping, force_limit=p.hand_force_limit)
    return robot


class LeapHandSapienDriver(RobotDriver):
    """One Panda + LEAP robot in a :class:`SapienHost`; the flange is ``panda_link8``. Joint space: it takes joint
    targets and answers collision queries (PhysX's own, on a packed and restored copy of the scene's state)."""

    joint_space = True

    def __init__(self, embodiment: LeapHandEmbodiment, host: SapienHost, slot: RobotSlot, robot: object) -> None:
        self.embodiment, self.params, self.host, self.robot = embodiment, embodiment.params, host, robot
        self.mount = np.asarray(slot.mount, dtype=np.float64)
        self._base_inv = np.linalg.inv(self.mount)
        self._pinch = table()
        self._arm_index = joint_indices(robot, panda.ARM_JOINTS)
        self._hand_index = joint_indices(robot, self._pinch.joint_names)
        joints = robot.active_joints
        self._arm_joints = [joints[i] for i in self._arm_index]
        self._hand_joints = [joints[i] for i in self._hand_index]
        links = {link.name: link for link in robot.links}
        if FLANGE_LINK not in links:
            raise ConfigError(f"the SAPIEN articulation has no {FLANGE_LINK} (was it loaded by insert()?)")
        self._flange = links[FLANGE_LINK]
        self._pads = {side: links[name] for side, name in PAD_LINKS.items()}
        self._palm = links[LINK_PREFIX + PALM]
        self._robot_entities = {link.entity for link in robot.links}
        self._base_entity = robot.links[0].entity  # stands on its mount: left out of the collision query
        self._arm = JointTarget(embodiment.kinematics, host.control_dt)
        self._width_goal = self._width = self._pinch.max_width
        self._posture: np.ndarray | None = None
        """The hand's commanded posture while it follows a preshape (None: the synergy at ``_width``)."""
        self._posture_goal: np.ndarray | None = None
        self.home()

    # verbs ----------------------------------------------------------------------------------------------------------
    def placement(self) -> RobotPlacement:
        return RobotPlacement(self.mount)

    def ee_pose(self) -> np.ndarray:
        return self._flange.entity_pose.to_transformation_matrix()

    def command_pose(self, pose: np.ndarray) -> None:
        """IK of the base-frame pose on the private scene, continuing from the last IK goal."""
        self._arm.to_pose(self._base_inv @ np.asarray(pose, dtype=np.float64))

    def command_gripper(self, width: float) -> None:
        """Open the pinch to ``width``; 0 closes it past touching by ``squeeze_m`` (the grip). The opening is ramped
        toward this goal by :meth:`step`."""
        w = float(np.clip(width, 0.0, self._pinch.max_width))
        if self._posture is not None:  # from a preshape: the synergy goes on from the opening nearest to it
            self._width = self._pinch.width_of(self._posture)
            self._posture = self._posture_goal = None
        self._width_goal = max(-self.params.squeeze_m, self._pinch.min_width) if w <= 0.0 else w

    def command_preshape(self, configuration: np.ndarray) -> None:
        """Drive the 16 hand joints (the synergy's order) to ``configuration``, each ramped by ``hand_ramp_rad`` per
        step from where the hand is commanded now; :meth:`command_gripper` then closes from there."""
        goal = np.asarray(configuration, dtype=np.float64)
        if goal.shape != (len(self._hand_joints),) or not np.all(np.isfinite(goal)):
            raise InputError(f"a LEAP hand preshape is {len(self._hand_joints)} finite joint positions, got shape "
                             f"{goal.shape}")
        if self._posture is None:
            self._posture = self._pinch.joints(self._width)
        self._posture_goal = goal

    @property
    def gripper_goal(self) -> float:
        """The pad gap the synergy is being driven to (m; negative: the squeeze past touching)."""
        return self._width_goal

    def joint_state(self) -> np.ndarray:
        return np.asarray(self.robot.qpos)[self._arm_index].copy()

    def hand_state(self) -> np.ndarray:
        """The 16 hand joints in the synergy's (MJCF) order."""
        return np.asarray(self.robot.qpos)[self._hand_index].copy()

    def step(self) -> None:
        ramp = self.params.gripper_ramp_m
        self._width += float(np.clip(self._width_goal - self._width, -ramp, ramp))
        before = self._arm.target.copy()
        after = self._arm.advance()
        # the drive's damping acts on the error to a velocity target: with none (0) it brakes every motion, and the
        # Panda's 12 N m wrist limit then holds joints 5-7 to a few hundredths of a rad/s
        velocity = (after - before) / self.host.control_dt
        for joint, target, speed in zip(self._arm_joints, after, velocity, strict=True):
            joint.set_drive_target(float(target))
            joint.set_drive_velocity_target(float(speed))
        for joint, target in zip(self._hand_joints, self._hand_targets(), strict=True):
            joint.set_drive_target(float(target))
        self.robot.set_qf(self.robot.compute_passive_force(gravity=True, coriolis_and_centrifugal=True))
        self.host.step()

    def _hand_targets(self) -> np.ndarray:
        """This step's hand joint targets: the posture ramped toward a preshape, or the synergy at the opening."""
        if self._posture is None or self._posture_goal is None:
            return self._pinch.joints(self._width)
        ramp = self.params.hand_ramp_rad
        self._posture = self._posture + np.clip(self._posture_goal - self._posture, -ramp, ramp)
        return self._posture

    def pad_gap(self) -> float:
        """The pads' measured separation along the closing axis (m), from the live link poses."""
        axis = self._palm.entity_pose.to_transformation_matrix()[:3, :3] @ self._pinch.axis  # fixed in the palm
        points = []
        for side, (body, geom) in (("if", INDEX_TIP), ("th", THUMB_TIP)):
            pose = self._pads[side].entity_pose.to_transformation_matrix()
            points.append(tip_points(load(), body, geom) @ pose[:3, :3].T + pose[:3, 3])
        return gap_along(points[0], points[1], axis)

    def is_holding(self) -> bool:
        """Both pads' phalanges touch something that is not the robot, and the pads stopped short of passing each
        other (closed on nothing they do: self-collision is off)."""
        touching = {side: False for side in self._pads}
        pad_entities = {link.entity: side for side, link in self._pads.items()}
        for contact in self.host.scene.get_contacts():
            entities = [body.entity for body in contact.bodies]
            if not any(np.linalg.norm(point.impulse) > CONTACT_IMPULSE for point in contact.points):
                continue
            for mine, other in ((entities[0], entities[1]), (entities[1], entities[0])):
                if mine in pad_entities and other not in self._robot_entities:
                    touching[pad_entities[mine]] = True
        return all(touching.values()) and self.pad_gap() >= self.params.min_hold_width_m

    def home(self) -> None:
        """The Panda's ready pose, the pinch fully open, at rest, with the drives holding it."""
        q = np.zeros(self.robot.dof)
        q[self._arm_index] = panda.READY
        q[self._hand_index] = self._pinch.joints(self._pinch.max_width)
        self.robot.set_qpos(q)
        self.robot.set_qvel(np.zeros(self.robot.dof))
        self._arm.reset(np.asarray(panda.READY))
        self._width_goal = self._width = self._pinch.max_width
        self._posture = self._posture_goal = None
        for joint, target in zip(self._arm_joints, panda.READY, strict=True):
            joint.set_drive_target(float(target))
            joint.set_drive_velocity_target(0.0)
        for joint, target in zip(self._hand_joints, q[self._hand_index], strict=True):
            joint.set_drive_target(float(target))

    def command_joints(self, joints: np.ndarray) -> None:
        self._arm.to_joints(joints)

    def joint_limits(self) -> tuple[np.ndarray, np.ndarray]:
        kin = self.embodiment.kinematics
        return kin.lower.copy(), kin.upper.copy()

    def collision_free(self, joints: np.ndarray) -> bool:
        """Whether the robot at arm ``joints`` stays ``collision_margin_m`` from everything else: the scene's physics
        state is packed, the arm set there at rest, one PhysX step run for its contacts (PhysX reports pairs within
        the shapes' contact offset, with their separation), and the state unpacked again, so the episode does not
        see the query."""
        q = check_joints(joints)
        system = self.host.scene.physx_system
        state = system.pack()
        try:
            qpos = np.asarray(self.robot.qpos).copy()
            qpos[self._arm_index] = q
            self.robot.set_qpos(qpos)
            self.robot.set_qvel(np.zeros(self.robot.dof))
            self.host.scene.step()
            for contact in self.host.scene.get_contacts():
                a, b = (body.entity for body in contact.bodies)
                if (a in self._robot_entities) == (b in self._robot_entities) or self._base_entity in (a, b):
                    continue
                if any(point.separation < self.params.collision_margin_m for point in contact.points):
                    return False
            return True
        finally:
            system.unpack(state)
