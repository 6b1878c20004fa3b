"""The Panda embodiment: one model (pybullet_data's panda.urdf), one set of kinematic facts, two inserting drivers,
and one adopting driver for Franka Kitchen's resident Franka (its own kinematics, the same hand facts).

Facts measured on the model (:mod:`partflow_panda.hand`): the flange is ``panda_grasptarget`` (0.105 m along the
hand's z axis); the canonical gripper frame sits 1.7 mm behind it, midway between the finger pads, closing along
the hand's y axis; the pads open to 7.97 cm and are 1.76 cm long. IK is PyBullet's solver on a private client
(:mod:`partflow_panda.kinematics`); the drivers share it and never let planning see the live scene.
"""

from __future__ import annotations

import weakref
from typing import TYPE_CHECKING

import numpy as np

from partflow.end_effector import EndEffectorFacts
from partflow.errors import ConfigError
from partflow.execution import ExecutionProfile
from partflow.interfaces import Embodiment, GripperModel
from partflow.robots import (
    Host,
    Meeting,
    MuJoCoHost,
    PyBulletHost,
    RobotDriver,
    RobotSlot,
    Simulator,
    Support,
)
from partflow_panda import hand
from partflow_panda.params import PandaParams

if TYPE_CHECKING:
    from partflow_panda.kinematics import PandaKinematics
    from partflow_panda.kitchen_kinematics import KitchenKinematics

KITCHEN_FRANKA = Support(Simulator.MUJOCO, Meeting.ADOPT, "kitchen-franka")
"""Franka Kitchen's scenes: the Franka already stands in the kitchen (gymnasium-robotics' kitchen_env_model.xml)."""


class PandaEmbodiment(Embodiment):
    """The Franka Panda arm with its parallel-jaw hand, inserted into PyBullet or MuJoCo scenes, or adopting the
    Franka a Franka Kitchen scene holds.

    Its kinematics are the parameters' ``arm_model``: the URDF's (inserted Pandas) or the kitchen Franka's (adopted;
    other joint zeros and ranges, the same hand, flange and grasp offset). A slot of the other robot is refused."""

    supports = (Support(Simulator.PYBULLET, Meeting.INSERT), Support(Simulator.MUJOCO, Meeting.INSERT),
                KITCHEN_FRANKA)
    waypoint_joint_step_rad = 0.5  # waypoints ~1 cm apart: a bigger jump is a change of IK branch

    def __init__(self, params: PandaParams | None = None) -> None:
        super().__init__(params or PandaParams())
        self._kinematics: PandaKinematics | None = None
        self._kitchen: KitchenKinematics | None = None
        """The kitchen Franka's kinematics (``arm_model = "kitchen-franka"``; made on first use)."""
        self._bodies: weakref.WeakKeyDictionary[Host, int] = weakref.WeakKeyDictionary()
        """The PyBullet body inserted into each host (MuJoCo finds its robot by name)."""

    # facts --------------------------------------------------------------------------------------------------------
    def end_effector(self) -> EndEffectorFacts:
        """A parallel jaw: unchanged by a half turn; a grasp may sit up to half a pad length shallower and still
        hold on the pads; a closed-jaw push may come in turned by quarter turns, 1 cm off its point, 15 deg off."""
        facts = hand.measure()
        return EndEffectorFacts(approach_distance_m=self.params.approach_distance_m, grasp_turns=(0.0, np.pi),
                                grasp_shallower_m=(0.0, round(facts.pad_length / 2, 4)),
                                contact_turns=(0.0, np.pi / 2, np.pi, -np.pi / 2), contact_offset_m=0.01,
                                contact_tilt_deg=15.0)

    def gripper_model(self) -> GripperModel:
        facts = hand.measure()
        return GripperModel(max_width=facts.max_width, finger_depth=facts.finger_length,
                            finger_boxes=facts.finger_boxes, palm_boxes=facts.palm_boxes)

    def flange_from_gripper(self) -> np.ndarray:
        return hand.measure().flange_from_gripper.copy()

    def execution_profile(self) -> ExecutionProfile:
        return ExecutionProfile.from_params(self.params)

    # kinematics ---------------------------------------------------------------------------------------------------
    @property
    def kinematics(self) -> PandaKinematics:
        """The private PyBullet client holding only the Panda (made on first use; shared with the drivers)."""
        if self._kinematics is None:
            from partflow_panda.kinematics import PandaKinematics

            self._kinematics = PandaKinematics(self.params)
        return self._kinematics

    @property
    def kitchen_kinematics(self) -> KitchenKinematics:
        """The kitchen Franka's kinematics, on a private copy of gymnasium-robotics' kitchen model (made on first use)."""
        if self._kitchen is None:
            import mujoco

            from partflow_panda.kitchen_kinematics import KitchenKinematics
            from partflow_panda.kitchen_model import kitchen_xml

            self._kitchen = KitchenKinematics(mujoco.MjModel.from_xml_path(str(kitchen_xml())), self.params)
        return self._kitchen

    def _arm(self) -> PandaKinematics | KitchenKinematics:
        return self.kitchen_kinematics if self.params.arm_model == "kitchen-franka" else self.kinematics

    def solve_ik(self, flange_pose: np.ndarray, initial: np.ndarray | None = None) -> np.ndarray:
        """IK of the ``arm_model``'s arm (base frame)."""
        return self._arm().solve(flange_pose, initial)

    def forward_kinematics(self, joints: np.ndarray) -> np.ndarray:
        return self._arm().forward(joints)

    def check_slot(self, host: Host, slot: RobotSlot) -> None:
        """The core's check, then: the slot's robot is the ``arm_model``'s (kitchen-franka adopts, urdf inserts)."""
        super().check_slot(host, slot)
        kitchen = slot.support == KITCHEN_FRANKA
        if kitchen != (self.params.arm_model == "kitchen-franka"):
            want = "kitchen-franka" if kitchen else "urdf"
            raise ConfigError(f"{self.label}: this slot is {slot.support}, but arm_model is "
                              f"'{self.params.arm_model}', whose IK is another arm's; set "
                              f"--set embodiment.arm_model={want} (the kitchen's Franka has other joint zeros)")

    # the simulators -----------------------------------------------------------------------------------------------
    def insert(self, host: Host, slot: RobotSlot) -> None:
        """Load the Panda into a PyBullet host, or attach it to a MuJoCo host's world spec (before it compiles)."""
        self.check_slot(host, slot)
        if isinstance(host, PyBulletHost):
            from partflow_panda.pybullet_driver import load_panda

            self._bodies[host] = load_panda(host, slot.mount)
        elif isinstance(host, MuJoCoHost):
            from partflow_panda.mujoco_model import attach_panda

            attach_panda(host.spec, slot.mount, self.params.grip_force_n)

    def connect(self, host: Host, slot: RobotSlot) -> RobotDriver:
        """The driver of the Panda :meth:`insert` put into ``host``, or of the kitchen's resident Franka."""
        self.check_slot(host, slot)
        if slot.support == KITCHEN_FRANKA:
            return self._adopt_kitchen(host)
        if isinstance(host, PyBulletHost):
            from partflow_panda.pybullet_driver import PandaPyBulletDriver

            body = self._bodies.get(host)
            if body is None:
                raise ConfigError(f"{self.label}: connect() was called before insert() on this PyBullet host")
            return PandaPyBulletDriver(self, host, slot, body)
        from partflow_panda.mujoco_driver import PandaMuJoCoDriver

        return PandaMuJoCoDriver(self, host, slot)

    def _adopt_kitchen(self, host: MuJoCoHost) -> RobotDriver:
        """A driver of the kitchen's Franka (IK on the embodiment's own copy of the kitchen model)."""
        from partflow_panda.kitchen_driver import KitchenFrankaDriver

        return KitchenFrankaDriver(self, host, self.kitchen_kinematics)

    def close(self) -> None:
        """Disconnect the private kinematics client."""
        if self._kinematics is not None:
            self._kinematics.close()
            self._kinematics = None
