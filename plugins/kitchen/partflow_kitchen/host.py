"""The kitchen as a MuJoCo host: the typed handles a driver of the resident Franka may use.

The Franka's nine actuators are position servos (seven arm joints, two fingers) on the model's own gains; a driver
writes ``data.ctrl`` (joint targets) and calls :meth:`KitchenHost.step`, which advances :data:`FRAME_SKIP` physics
steps (0.08 s, gymnasium's control period) and counts the step toward the episode cap. The robot is resident (the
scene adopts it): there is no build phase, so :attr:`KitchenHost.spec` raises.
"""

from __future__ import annotations

import mujoco
import numpy as np

from partflow.errors import PlanningError, SceneClosedError
from partflow.robots import MuJoCoHost, UnsupportedPairError
from partflow_kitchen.model import ARM_JOINTS, FINGER_JOINTS, ROBOT_ROOT

FRAME_SKIP = 40
"""Physics steps of 2 ms per control step: gymnasium's FrankaKitchen-v1 frame_skip (0.08 s)."""


class KitchenHost(MuJoCoHost):
    """One kitchen world (the scene owns it): model, data, and one :meth:`step` = :data:`FRAME_SKIP` physics steps."""

    arm_joints: tuple[str, ...] = ARM_JOINTS
    """The Franka's seven arm joint names, base to flange."""
    finger_joints: tuple[str, ...] = FINGER_JOINTS
    """Its two finger slide joints (0 closed .. 0.04 m open, each)."""
    robot_root: str = ROBOT_ROOT
    """The body whose subtree is the robot (its base, at the world pose :meth:`base_pose` gives)."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, max_steps: int) -> None:
        self._model: mujoco.MjModel | None = model
        self._data: mujoco.MjData | None = data
        self._max_steps = int(max_steps)
        self._steps = 0
        self.arm_actuators = self._actuators_of(ARM_JOINTS)
        """Actuator ids driving :attr:`arm_joints` (position servos: ``data.ctrl`` is the joint target, rad)."""
        self.finger_actuators = self._actuators_of(FINGER_JOINTS)
        """Actuator ids driving :attr:`finger_joints` (position servos, metres per finger)."""

    @property
    def spec(self) -> mujoco.MjSpec:
        """No build phase: the kitchen already holds its Franka (embodiments adopt it, never insert)."""
        raise UnsupportedPairError("a kitchen scene has no build phase: its Franka is resident, so an embodiment "
                                   "adopts it (Meeting.ADOPT) and cannot insert a robot of its own")

    @property
    def model(self) -> mujoco.MjModel:
        """The compiled kitchen model (with the suite's cameras; the robot's geoms are in the hidden group)."""
        return self._live()[0]

    @property
    def data(self) -> mujoco.MjData:
        """The live MuJoCo data."""
        return self._live()[1]

    @property
    def control_dt(self) -> float:
        """Simulated seconds per control step (0.08)."""
        return float(self.model.opt.timestep * FRAME_SKIP)

    @property
    def steps_taken(self) -> int:
        """Control steps taken in this episode."""
        return self._steps

    @property
    def max_steps(self) -> int:
        """The episode cap in control steps."""
        return self._max_steps

    def base_pose(self) -> np.ndarray:
        """World pose (4x4) of the robot's base body :attr:`robot_root` (fixed: the base is never moved)."""
        model, data = self._live()
        body = model.body(ROBOT_ROOT).id
        pose = np.eye(4)
        pose[:3, :3] = data.xmat[body].reshape(3, 3)
        pose[:3, 3] = data.xpos[body]
        return pose

    def step(self) -> None:
        """Advance one control step with the current ``data.ctrl``; a step past the cap is a PlanningError."""
        model, data = self._live()
        if self._steps >= self._max_steps:
            raise PlanningError(f"the episode is over: {self._steps} of {self._max_steps} control steps taken; "
                                "reset() the scene before stepping again")
        mujoco.mj_step(model, data, nstep=FRAME_SKIP)
        self._steps += 1

    def reset(self) -> None:
        """A new episode: the step count back to 0 (the scene sets the state)."""
        self._steps = 0

    def close(self) -> None:
        """Drop the model and data (the scene closes the host); the host cannot be used afterwards."""
        self._model = self._data = None

    def _live(self) -> tuple[mujoco.MjModel, mujoco.MjData]:
        if self._model is None or self._data is None:
            raise SceneClosedError("the kitchen scene of this host was closed; make a new scene to keep driving")
        return self._model, self._data

    def _actuators_of(self, joints: tuple[str, ...]) -> np.ndarray:
        model = self.model
        by_joint = {int(model.actuator_trnid[a, 0]): a for a in range(model.nu)
                    if model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_JOINT}
        return np.array([by_joint[model.joint(name).id] for name in joints], dtype=np.int32)
