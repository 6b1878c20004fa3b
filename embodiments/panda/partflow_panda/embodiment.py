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

    Kinematics follow the robot driven: :meth:`solve_ik` and :meth:`forward_kinematics` use the kitchen Franka's
    model from the :meth:`connect` that adopted it until a connect to an inserted Panda, and the URDF's otherwise (the
    kitchen's arm has other joint zeros and ranges; the hand, the flange and the grasp offset are the same)."""

    supports = (Support(Simulator.PYBULLET, Meeting.INSERT), Support(Simulator.MUJOCO, Meeting.INSERT),
                KITCHEN_FRANKA)
    waypoint_joint_step_rad = 0.5  # waypoints ~1 cm apart: a bigger jump is a change of IK branch

    def __init__(self, params: PandaParams | None = None) -> None:
        super().__init__(params or PandaParams())
        self._kinematics: PandaKinematics | None = None
        self._adopted: KitchenKinematics | None = None
        """The kitchen Franka's kinematics while the last connect() adopted it."""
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

    def solve_ik(self, flange_pose: np.ndarray, initial: np.ndarray | None = None) -> np.ndarray:
        """IK of the robot driven: the adopted kitchen Franka's, else the URDF Panda's (base frame)."""
        return (self._adopted or self.kinematics).solve(flange_pose, initial)

    def forward_kinematics(self, joints: np.ndarray) -> np.ndarray:
        return (self._adopted or self.kinematics).forward(joints)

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
        self._adopted = None
        if isinstance(host, PyBulletHost):
            from partflow_panda.pybullet_driver import PandaPyBulletDriver

            body = self._bodies.get(host)
            if body is None:
                raise ConfigError(f"{self.label}: connect() was called before insert() on this PyBullet host")
            return PandaPyBulletDriver(self, host, slot, body)
        from partflow_panda.mujoco_driver import PandaMuJoCoDriver

        return PandaMuJoCoDriver(self, host, slot)

    def _adopt_kitchen(self, host: MuJoCoHost) -> RobotDriver:
        """A driver of the kitchen's Franka, IK on a private copy of the host's compiled model."""
        from partflow_panda.kitchen_driver import KitchenFrankaDriver
        from partflow_panda.kitchen_kinematics import KitchenKinematics

        self._adopted = KitchenKinematics(host.model, self.params)
        return KitchenFrankaDriver(self, host, self._adopted)

    def close(self) -> None:
        """Disconnect the private kinematics client."""
        if self._kinematics is not None:
            self._kinematics.close()
            self._kinematics = None
