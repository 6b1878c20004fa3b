"""The leap-hand embodiment: the LEAP hand used as a two-finger (thumb-index pinch) gripper on the Panda arm, in SAPIEN.

Facts are measured on the models (:mod:`partflow_leap_hand.facts`): the hand's mount on the Panda's flange
(``panda_link8``), the canonical gripper frame between the pads, the finger and palm boxes, the opening and how the
thumb and the index share the closing. The arm's kinematics are the Panda's model (:mod:`partflow_panda`), solved
with pinocchio on a private SAPIEN scene (:mod:`partflow_leap_hand.kinematics`).
"""

from __future__ import annotations

import weakref
from typing import TYPE_CHECKING

import numpy as np

from partflow.end_effector import EndEffectorFacts
from partflow.errors import ConfigError
from partflow.execution import ExecutionProfile
from partflow.interfaces import Embodiment, GripperModel
from partflow.robots import Host, Meeting, RobotDriver, RobotSlot, Simulator, Support
from partflow.types import Grasp
from partflow_leap_hand import facts
from partflow_leap_hand.params import LeapHandParams

if TYPE_CHECKING:
    from partflow_leap_hand.kinematics import LeapArmKinematics


class LeapHandEmbodiment(Embodiment):
    """The Panda arm with the LEAP hand pinching thumb against index, inserted into SAPIEN scenes."""

    supports = (Support(Simulator.SAPIEN, Meeting.INSERT),)
    waypoint_joint_step_rad = 0.5  # the Panda's arm: waypoints ~1 cm apart, a bigger jump is a change of IK branch

    def __init__(self, params: LeapHandParams | None = None) -> None:
        super().__init__(params or LeapHandParams())
        self._kinematics: LeapArmKinematics | None = None
        self._robots: weakref.WeakKeyDictionary[Host, object] = weakref.WeakKeyDictionary()
        """The articulation inserted into each host."""

    # facts --------------------------------------------------------------------------------------------------------
    def end_effector(self) -> EndEffectorFacts:
        """A thumb against an index finger is not the same grasp turned by half a turn: only the detector's own turn.
        A grasp may sit up to half a fingertip pad (1 cm) shallower; a push with the closed pinch (the two tips
        pressed together, a compact contact) may come in turned by quarter turns, 1 cm off its point, 15 deg off."""
        return EndEffectorFacts(approach_distance_m=self.params.approach_distance_m, grasp_turns=(0.0,),
                                grasp_shallower_m=(0.0, 0.01), contact_turns=(0.0, np.pi / 2, np.pi, -np.pi / 2),
                                contact_offset_m=0.01, contact_tilt_deg=15.0)

    def gripper_model(self) -> GripperModel:
        f = facts.measure()
        return GripperModel(max_width=f.max_width, finger_depth=f.finger_depth, finger_boxes=f.finger_boxes,
                            palm_boxes=f.palm_boxes, finger_travel=f.finger_travel)

    def flange_from_gripper(self) -> np.ndarray:
        return facts.measure().flange_from_gripper.copy()

    def preshape(self, grasp: Grasp) -> np.ndarray | None:
        """The 16 hand joints (the synergy's order) of the pinch opened to ``grasp.width`` plus
        ``preshape_clearance_m`` (at most fully open); None when ``preshape`` is off."""
        if not self.params.preshape:
            return None
        from partflow_leap_hand.synergy import table

        pinch = table()
        return pinch.joints(min(grasp.width + self.params.preshape_clearance_m, pinch.max_width))

    def execution_profile(self) -> ExecutionProfile:
        return ExecutionProfile.from_params(self.params)

    # kinematics ---------------------------------------------------------------------------------------------------
    @property
    def kinematics(self) -> LeapArmKinematics:
        """The private SAPIEN scene holding only this robot (made on first use; shared with the drivers)."""
        if self._kinematics is None:
            from partflow_leap_hand.kinematics import LeapArmKinematics

            self._kinematics = LeapArmKinematics(self.params)
        return self._kinematics

    def solve_ik(self, flange_pose: np.ndarray, initial: np.ndarray | None = None) -> np.ndarray:
        return self.kinematics.solve(flange_pose, initial)

    def forward_kinematics(self, joints: np.ndarray) -> np.ndarray:
        return self.kinematics.forward(joints)

    # the simulator ------------------------------------------------------------------------------------------------
    def insert(self, host: Host, slot: RobotSlot) -> None:
        """Load the robot into the SAPIEN host's scene at the slot's mount."""
        self.check_slot(host, slot)
        from partflow_leap_hand.sapien_driver import insert_robot

        self._robots[host] = insert_robot(host, slot.mount, self)

    def connect(self, host: Host, slot: RobotSlot) -> RobotDriver:
        """The driver of the robot :meth:`insert` put into ``host``."""
        self.check_slot(host, slot)
        robot = self._robots.get(host)
        if robot is None:
            raise ConfigError(f"{self.label}: connect() was called before insert() on this SAPIEN host")
        from partflow_leap_hand.sapien_driver import LeapHandSapienDriver

        return LeapHandSapienDriver(self, host, slot, robot)

    def close(self) -> None:
        """Release the private kinematics scene (made again on next use)."""
        self._kinematics = None
