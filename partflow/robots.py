"""The execution contract: how an embodiment's robot meets the simulator a suite's scene runs in.

The core imports no simulator. It declares:

* :class:`Simulator`, and one typed :class:`Host` per simulator (:class:`MuJoCoHost`, :class:`PyBulletHost`,
  :class:`SapienHost`): the handles a robot driver may use (a MuJoCo model and data, a PyBullet client id, a SAPIEN
  scene) and the control step.
* :class:`Meeting`: an embodiment either *inserts* its own model into a scene at a mount pose the suite gives
  (the tabletop suite), or *adopts* the robot the scene already holds (Meta-World's Sawyer).
* :class:`Support`: what a suite's scenes offer and what an embodiment can drive; :func:`check_support` turns an
  unsupported embodiment x suite x simulator into a named error before any episode runs.
* :class:`RobotDriver`: the verbs the one execution policy (:mod:`partflow.execution`) is written against.

Poses are 4x4 world-frame transforms; the driver's end-effector pose is the embodiment's *flange* (the frame its
``flange_from_gripper`` grasp offset is expressed in).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from enum import StrEnum
from typing import Any, ClassVar

import numpy as np

from partflow.errors import ConfigError, InputError
from partflow.types import check_pose


class Simulator(StrEnum):
    """The simulators partflow hosts robots in."""

    MUJOCO = "mujoco"
    PYBULLET = "pybullet"
    SAPIEN = "sapien"


class Meeting(StrEnum):
    """How a robot meets a scene."""

    INSERT = "insert"
    """The embodiment adds its own model to the host at the mount pose the scene gives."""
    ADOPT = "adopt"
    """The scene already holds the robot (Meta-World's Sawyer); the embodiment drives it."""


@dataclass(frozen=True)
class Support:
    """One way of meeting a scene: a simulator, insert or adopt, and for adopt the resident robot's name."""

    simulator: Simulator
    meeting: Meeting
    robot: str = ""
    """For :attr:`Meeting.ADOPT`, the name the scene gives its resident robot (e.g. ``metaworld-sawyer``)."""

    def __post_init__(self) -> None:
        if (self.meeting is Meeting.ADOPT) != bool(self.robot):
            raise InputError("a Support names a resident robot exactly when it adopts one "
                             f"(got meeting={self.meeting.value!r}, robot={self.robot!r})")

    def __str__(self) -> str:
        if self.meeting is Meeting.ADOPT:
            return f"{self.simulator.value} (adopts {self.robot})"
        return f"{self.simulator.value} (inserted)"


@dataclass(frozen=True)
class Workspace:
    """An axis-aligned world-frame box the flange can be commanded in (a mocap range, a safety box)."""

    low: tuple[float, float, float]
    high: tuple[float, float, float]

    def __post_init__(self) -> None:
        low, high = np.asarray(self.low, float), np.asarray(self.high, float)
        if low.shape != (3,) or high.shape != (3,) or not (np.isfinite(low).all() and np.isfinite(high).all()):
            raise InputError(f"a workspace is two finite xyz corners, got {self.low} .. {self.high}")
        if np.any(low > high):
            raise InputError(f"workspace low corner {self.low} is above its high corner {self.high}")

    def contains(self, point: np.ndarray, tol: float = 1e-6) -> bool:
        p = np.asarray(point, float)
        return bool(np.all(p >= np.asarray(self.low) - tol) and np.all(p <= np.asarray(self.high) + tol))

    def clip(self, point: np.ndarray) -> np.ndarray:
        return np.clip(np.asarray(point, float), self.low, self.high)


@dataclass(frozen=True)
class RobotPlacement:
    """Where the robot stands, as planning may know it: fixed facts of the episode, not a live view of the simulator.

    ``base_pose`` is the world pose of the frame the embodiment's kinematics work in (its IK and FK take and return
    flange poses in that frame); ``workspace`` optionally bounds where the flange can be commanded."""

    base_pose: np.ndarray
    workspace: Workspace | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "base_pose", check_pose("robot base pose", self.base_pose))

    def to_base(self, world_pose: np.ndarray) -> np.ndarray:
        return np.linalg.inv(self.base_pose) @ world_pose

    def to_world(self, base_pose: np.ndarray) -> np.ndarray:
        return self.base_pose @ base_pose


IDENTITY_PLACEMENT = RobotPlacement(np.eye(4))
"""A robot whose kinematics work in the world frame, with no workspace box (planning without a scene)."""


@dataclass(frozen=True)
class RobotSlot:
    """What one scene offers a robot: how it meets the scene (:class:`Support`) and, to insert, the mount pose."""

    support: Support
    mount: np.ndarray | None = None
    """For :attr:`Meeting.INSERT`: the world pose of the robot's base frame."""

    def __post_init__(self) -> None:
        if self.support.meeting is Meeting.INSERT:
            if self.mount is None:
                raise InputError("a slot for an inserted robot needs its mount pose")
            object.__setattr__(self, "mount", check_pose("robot mount pose", self.mount))
        elif self.mount is not None:
            raise InputError("a slot for an adopted robot has no mount pose (the robot is already in the scene)")


# ----------------------------------------------------------------------------------------------------------------------
# hosts: what a simulator offers a driver


class Host(ABC):
    """A running simulator a robot lives in. The scene owns it; the driver steps it through :meth:`step`."""

    simulator: ClassVar[Simulator]

    @property
    @abstractmethod
    def control_dt(self) -> float:
        """Seconds of simulated time per control step."""

    @abstractmethod
    def step(self) -> None:
        """Advance one control step (the scene counts it toward its episode cap)."""


class MuJoCoHost(Host):
    """A MuJoCo world. While the scene is being built, :attr:`spec` is the world's ``mujoco.MjSpec`` (an inserting
    embodiment attaches its model to it); once compiled, :attr:`model` and :attr:`data` are the live handles."""

    simulator = Simulator.MUJOCO

    @property
    @abstractmethod
    def spec(self) -> Any:
        """The world's ``mujoco.MjSpec`` (build phase)."""

    @property
    @abstractmethod
    def model(self) -> Any:
        """The compiled ``mujoco.MjModel``."""

    @property
    @abstractmethod
    def data(self) -> Any:
        """The live ``mujoco.MjData``."""


class PyBulletHost(Host):
    """A PyBullet physics client (DIRECT mode)."""

    simulator = Simulator.PYBULLET

    @property
    @abstractmethod
    def client(self) -> int:
        """The physics client id every pybullet call of the driver passes as ``physicsClientId``."""

    @property
    @abstractmethod
    def physics_steps(self) -> int:
        """``stepSimulation`` calls per control step."""


class SapienHost(Host):
    """A SAPIEN scene (physics only on CPU)."""

    simulator = Simulator.SAPIEN

    @property
    @abstractmethod
    def scene(self) -> Any:
        """The ``sapien.Scene``."""


# ----------------------------------------------------------------------------------------------------------------------
# the driver's verbs


class RobotDriver(ABC):
    """One robot in one host. The execution policy uses only these verbs; commands take effect on :meth:`step`.

    The joint-space verbs (:meth:`command_joints`, :meth:`joint_limits`, :meth:`collision_free`) are offered when
    :attr:`joint_space` is True (collision-free transit through a motion planner needs them)."""

    joint_space: ClassVar[bool] = False

    @abstractmethod
    def placement(self) -> RobotPlacement:
        """The robot's base pose and workspace in this scene (fixed for the episode; planning reads only this)."""

    @abstractmethod
    def ee_pose(self) -> np.ndarray:
        """The flange's current world pose (4x4)."""

    @abstractmethod
    def command_pose(self, pose: np.ndarray) -> None:
        """Set the flange's world-pose target for the coming steps."""

    def commanded_pose(self) -> np.ndarray:
        """The flange pose the robot is held at now, where each plan's moves start: :meth:`ee_pose` by default. A
        driver whose flange hangs on a soft drive (a mocap weld that leaves it lagging) returns its last command, so
        a new plan does not pull the command back onto the lagging flange."""
        return self.ee_pose()

    @abstractmethod
    def command_gripper(self, width: float) -> None:
        """Open the end effector to ``width`` metres between the fingers; 0 closes it (with its grip force)."""

    def command_preshape(self, configuration: np.ndarray) -> None:
        """Move the hand into ``configuration`` (a grasp's :attr:`~partflow.types.Grasp.preshape`, from the
        embodiment's :meth:`~partflow.interfaces.Embodiment.preshape`) for the coming steps; a later
        :meth:`command_gripper` closes from there. Drivers of embodiments that give preshapes override this."""
        raise ConfigError(f"{type(self).__name__} takes no hand preshape, but the plan's grasp carries one (its "
                          "embodiment's preshape() and its driver disagree)")

    @abstractmethod
    def joint_state(self) -> np.ndarray:
        """The arm's joint positions."""

    @abstractmethod
    def step(self) -> None:
        """Apply the commands and advance the host one control step."""

    @abstractmethod
    def is_holding(self) -> bool:
        """Whether the closed end effector holds something that is not the robot."""

    def home(self) -> None:
        """Put the robot in its start configuration (called after every scene reset; nothing by default)."""
        return None

    def command_joints(self, joints: np.ndarray) -> None:
        """Set an arm joint target for the coming steps (drivers with :attr:`joint_space`)."""
        raise ConfigError(f"{type(self).__name__} cannot follow joint-space paths")

    def joint_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper arm joint limits (drivers with :attr:`joint_space`)."""
        raise ConfigError(f"{type(self).__name__} has no joint-space interface")

    def collision_free(self, joints: np.ndarray) -> bool:
        """The host's collision query: would the robot at ``joints`` touch anything but itself? (drivers with
        :attr:`joint_space`; the robot is put back where it was)."""
        raise ConfigError(f"{type(self).__name__} has no collision query")


class UnsupportedPairError(ConfigError):
    """An embodiment that cannot drive a suite's robot slot (caught before any episode runs)."""


def check_support(embodiment_label: str, supports: tuple[Support, ...], suite_label: str, offered: Support) -> Support:
    """``offered`` if the embodiment ``supports`` it; else an :class:`UnsupportedPairError` that says where each
    side runs."""
    if offered in supports:
        return offered
    where = ", ".join(str(s) for s in supports) or "nowhere (it declares no Support)"
    raise UnsupportedPairError(f"{embodiment_label} cannot run in {suite_label}: the suite's scenes offer "
                               f"{offered}, the embodiment runs on {where}. See `partflow backends` for which "
                               "embodiment runs where.")
