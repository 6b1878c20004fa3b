"""The abstract roles of the method. A backend of a role subclasses one of these and is registered by a plugin.

Every backend is built from its own parameter dataclass (see :mod:`partflow.registry`) and may be bound to the simulator
scene it runs in; only oracle backends need that binding, and they say so when it is missing.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, Self

import numpy as np

from partflow.end_effector import EndEffectorFacts, grasp_variants
from partflow.errors import ConfigError, InputError, backend_label
from partflow.execution import ExecutionProfile
from partflow.robots import Host, RobotDriver, RobotSlot, Support, UnsupportedPairError
from partflow.types import Grasp, Observation, PartMask, RGBDVideo, Tracks

ROLES: tuple[str, ...] = ("segmenter", "video_generator", "tracker", "grasp_detector", "embodiment", "motion_planner",
                          "suite")
"""Role names, as used in configs, in ``partflow backends`` and in the registry."""


class Backend(ABC):
    """Common base: keeps the validated parameters and the optional scene binding."""

    role: ClassVar[str] = ""
    oracle: ClassVar[bool] = False
    """True for backends that read the simulator's ground truth; they are labelled as oracles in every output."""
    hybrid: ClassVar[bool] = False
    """True for backends that read recorded demonstrations at inference (retrieval of a demo): not an oracle, but not
    a model that generalises from its weights alone either; results label them HYBRID. A backend that reads demos only
    in some configurations leaves this False and overrides :meth:`reads_demonstrations`."""

    backend_name: str = ""
    """The name it was registered under (set by the registry when it builds the backend)."""
    backend_distribution: str = ""
    """``distribution version`` of the package that registered it (set by the registry), e.g. ``partflow-opencv 0.1.0``."""

    def __init__(self, params: Any = None) -> None:
        self.params = params
        self.scene: Scene | None = None

    @property
    def label(self) -> str:
        """How errors and records name this backend: ``tracker 'lucas-kanade' (partflow-opencv 0.1.0)``."""
        return backend_label(self.role, self.backend_name or type(self).__name__, self.backend_distribution)

    def reads_demonstrations(self) -> bool:
        """Whether this built backend reads recorded demonstrations at inference (labelled HYBRID in results):
        :attr:`hybrid` unless a backend decides it from its configuration."""
        return self.hybrid

    @classmethod
    def reads_demonstrations_with(cls, params: Mapping[str, Any]) -> bool:
        """The same decision for a backend configured with ``params`` (a config section without its ``name``), not
        built: how results written before they named their hybrids are labelled. Must agree with
        :meth:`reads_demonstrations` of the backend built from them."""
        return cls.hybrid

    def bind_scene(self, scene: Scene | None) -> None:
        """Give the backend the simulator scene of the episode (oracles read ground truth from it)."""
        self.scene = scene

    def require_scene(self) -> Scene:
        if self.scene is None:
            raise ConfigError(
                f"{type(self).__name__} is an oracle backend and needs a simulator scene; it cannot run on a bare "
                "observation. Use it inside `partflow eval`/`partflow plan` on a suite, or pick a non-oracle backend.")
        return self.scene


class Segmenter(Backend):
    """Finds the part the end effector must hold or touch: RGB(D) + task sentence -> part mask of frame 0."""

    role = "segmenter"

    @abstractmethod
    def segment(self, observation: Observation, task: str) -> PartMask: ...


class VideoGenerator(Backend):
    """Predicts a robot-less RGBD future: current observation + task sentence -> frames 0..N (frame 0 is the input)."""

    role = "video_generator"

    @abstractmethod
    def generate(self, observation: Observation, task: str, mask: PartMask) -> RGBDVideo: ...


class Tracker(Backend):
    """Follows query pixels of frame 0 through a video: -> 2D tracks with visibility."""

    role = "tracker"

    @abstractmethod
    def track(self, video: RGBDVideo, queries: np.ndarray, mask: PartMask) -> Tracks:
        """``queries`` is (M, 2) float32 pixel xy in frame 0, all inside ``mask``."""


@dataclass(frozen=True)
class GripperModel:
    """An embodiment's finger geometry in the canonical gripper frame (approach +z, closing along x).

    Each collision box is ``(centre xyz, half extents xyz)`` in the canonical frame with the fingers at ``max_width``;
    ``finger_boxes`` move with the opening, ``palm_boxes`` do not. ``finger_travel`` says how the closing is shared
    between the -x and the +x finger (a parallel jaw: half each; a thumb against fixed fingers: ``(1.0, 0.0)``);
    ``compliance_m`` is how far a soft finger may press into the scene before a candidate counts as colliding.
    """

    max_width: float
    finger_depth: float
    finger_boxes: tuple[tuple[tuple[float, float, float], tuple[float, float, float]], ...]
    palm_boxes: tuple[tuple[tuple[float, float, float], tuple[float, float, float]], ...] = ()
    finger_travel: tuple[float, float] = (0.5, 0.5)
    compliance_m: float = 0.0

    def __post_init__(self) -> None:
        travel = tuple(float(t) for t in self.finger_travel)
        if len(travel) != 2 or min(travel) < 0 or abs(sum(travel) - 1.0) > 1e-6:
            raise ConfigError(f"gripper finger_travel must be two shares >= 0 that sum to 1, got {self.finger_travel}")
        if not (np.isfinite(self.compliance_m) and self.compliance_m >= 0):
            raise ConfigError(f"gripper compliance_m must be a finite distance >= 0, got {self.compliance_m}")


class GraspDetector(Backend):
    """Ranks collision-free grasps (or contacts, for pushed parts) on the part's point cloud."""

    role = "grasp_detector"

    @abstractmethod
    def detect(self, part_points: np.ndarray, scene_points: np.ndarray, gripper: GripperModel,
               part_motion: np.ndarray | None = None, viewpoint: np.ndarray | None = None,
               body_points: np.ndarray | None = None) -> list[Grasp]:
        """Grasps best first. ``part_points``/``scene_points`` are world-frame (M, 3); ``part_motion`` the predicted
        part displacements from frame 0 (N+1, 4, 4), which tells a pushed part from a held one; ``viewpoint`` the
        camera position the (single-view) clouds were seen from; ``body_points`` the cloud of the whole rigid body
        the part belongs to, when it is larger than the part (a detector may ignore it)."""


class Embodiment(Backend):
    """A robot arm + end effector: facts about its end effector, grasp offsets, IK, and drivers for the hosts it runs
    in. The one execution policy (:mod:`partflow.execution`) drives it through a :class:`~partflow.robots.RobotDriver`.

    Kinematics work in the robot's base frame; the scene says where that frame is
    (:meth:`~partflow.robots.RobotDriver.placement`)."""

    role = "embodiment"
    supports: ClassVar[tuple[Support, ...]] = ()
    """Where it runs: each simulator it has a driver for, and whether it inserts its model there or adopts a resident
    robot (checked against a suite before any episode runs)."""
    waypoint_joint_step_rad: ClassVar[float | None] = None
    """The most any joint may move between two consecutive waypoints of a plan (they are about a centimetre apart):
    a larger IK jump is a change of branch the arm cannot follow, and the planner counts that waypoint unreachable.
    None: not checked (IK that cannot jump, such as a mocap-driven hand)."""

    @abstractmethod
    def end_effector(self) -> EndEffectorFacts:
        """Grasp symmetries and variants, how much shallower a grasp may sit, the approach distance."""

    @abstractmethod
    def gripper_model(self) -> GripperModel:
        """The finger collision model the grasp detector checks candidates with."""

    @abstractmethod
    def flange_from_gripper(self) -> np.ndarray:
        """Grasp offset: the 4x4 pose of the canonical gripper frame expressed in the embodiment's flange frame."""

    @abstractmethod
    def solve_ik(self, flange_pose: np.ndarray, initial: np.ndarray | None = None) -> np.ndarray:
        """Joint positions reaching ``flange_pose`` (in the robot's base frame); raises UnreachableError when none
        is found. A pure function of its arguments and the embodiment's parameters (it never reads a scene)."""

    @abstractmethod
    def forward_kinematics(self, joints: np.ndarray) -> np.ndarray:
        """The 4x4 pose of the flange in the robot's base frame for ``joints`` (the planner checks IK with it)."""

    def grasp_variants(self, grasp: Grasp) -> list[np.ndarray]:
        """Poses that realise ``grasp`` with this end effector, best first (default: from :meth:`end_effector`)."""
        return grasp_variants(grasp, self.end_effector())

    def preshape(self, grasp: Grasp) -> np.ndarray | None:
        """The hand configuration to open into before approaching ``grasp`` (a closing grasp the planner chose), in
        the order its drivers' :meth:`~partflow.robots.RobotDriver.command_preshape` takes; the planner puts it on
        :attr:`Grasp.preshape`. None (the default): open to the widest, ``command_gripper(max width)``."""
        return None

    def execution_profile(self) -> ExecutionProfile:
        """How the execution policy moves this robot (step sizes, stall detection); default: the profile's defaults."""
        return ExecutionProfile()

    def check_slot(self, host: Host, slot: RobotSlot) -> None:
        """What :meth:`insert` and :meth:`connect` check first: the slot offers a :class:`Support` this embodiment
        declares, in a host of that simulator; otherwise an :class:`UnsupportedPairError` naming both."""
        if slot.support not in self.supports or slot.support.simulator is not host.simulator:
            where = ", ".join(str(s) for s in self.supports) or "nowhere (it declares no Support)"
            raise UnsupportedPairError(f"{self.label} runs on {where}; this slot offers {slot.support} in a "
                                       f"{host.simulator.value} host")

    def insert(self, host: Host, slot: RobotSlot) -> None:
        """Add this robot's model to ``host`` at ``slot.mount`` (build phase: for MuJoCo, before the world compiles).
        Embodiments that insert themselves somewhere override this."""
        raise UnsupportedPairError(f"{self.label} cannot insert itself into a {host.simulator.value} scene")

    def connect(self, host: Host, slot: RobotSlot) -> RobotDriver:
        """A driver for this robot in ``host`` (after :meth:`insert`, or for the resident robot it adopts)."""
        raise UnsupportedPairError(f"{self.label} has no driver for {slot.support}")


@dataclass
class JointPath:
    """A collision-free joint-space path from start to goal (both included)."""

    waypoints: np.ndarray
    planning_s: float
    raw_waypoints: int = 0


class MotionPlanner(Backend):
    """Plans collision-free joint-space moves (transit to the pre-grasp, between replans)."""

    role = "motion_planner"

    @abstractmethod
    def plan_path(self, start: np.ndarray, goal: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                  is_valid: Callable[[np.ndarray], bool]) -> JointPath:
        """A path whose every state ``is_valid`` (the host's collision query); PlanningError when none is found."""


class Scene(ABC):
    """One episode of a benchmark suite in its simulator: seeded reset, named cameras, a success judge."""

    task: str
    """The task sentence handed to the segmenter and the video generator."""
    task_name: str = ""
    """The suite's key of this scene's task (e.g. ``door-open``); a learned generator settles a sentence shared by two
    tasks with it. Empty when the scene does not say."""

    @property
    @abstractmethod
    def cameras(self) -> tuple[str, ...]: ...

    @abstractmethod
    def reset(self, seed: int) -> None: ...

    @abstractmethod
    def observe(self, camera: str) -> Observation:
        """RGB, metric depth and segmentation from ``camera``, with the robot hidden (perception is robot-less)."""

    @abstractmethod
    def part_ids(self) -> np.ndarray:
        """Segmentation ids (int32) whose pixels form the ground-truth target part."""

    def tracked_ids(self) -> np.ndarray:
        """Segmentation ids of the rigid body that carries the part (tracked as a whole); default: the part itself."""
        return self.part_ids()

    @abstractmethod
    def success(self) -> bool: ...

    @property
    @abstractmethod
    def max_steps(self) -> int:
        """The episode's cap on control steps."""

    @property
    def driver(self) -> RobotDriver:
        """The driver of the robot in this scene (scenes made with an embodiment); valid after :meth:`reset`."""
        raise ConfigError(f"{type(self).__name__} holds no robot: make it with an embodiment to execute plans")

    def render_view(self, camera: str) -> np.ndarray | None:
        """An RGB picture for people, robot shown (None when this scene cannot render one)."""
        return None

    @property
    def all_cameras(self) -> tuple[str, ...]:
        """Every camera this scene can render: :attr:`cameras` (the defaults a benchmark runs) and any others a caller
        may name explicitly (``partflow eval --cameras``). Default: :attr:`cameras`."""
        return self.cameras

    def close(self) -> None:
        """Release renderers and simulator resources (nothing to release by default).

        Idempotent; a scene that holds resources raises :class:`~partflow.errors.SceneClosedError` when it is used
        after it was closed."""
        return None

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def oracle_future(self, camera: str, num_frames: int, **options: Any) -> RGBDVideo:
        """Ground-truth robot-less future rendered by the simulator, with ``part_poses`` filled (oracle generators)."""
        raise ConfigError(f"{type(self).__name__} cannot render an oracle future")


def check_oracle_request(num_frames: object, options: Mapping[str, Any], known: tuple[str, ...]) -> int:
    """What every :meth:`Scene.oracle_future` checks first: ``num_frames`` a positive integer (returned as an int)
    and every option one of the scene's ``known`` ones; otherwise an InputError naming the bad value."""
    if isinstance(num_frames, bool) or not isinstance(num_frames, (int, np.integer)) or num_frames < 1:
        raise InputError(f"num_frames must be a positive integer (future frames after frame 0), got {num_frames!r}")
    unknown = sorted(set(options) - set(known))
    if unknown:
        raise InputError(f"unknown oracle_future option(s) {unknown}; valid options: {list(known)}")
    return int(num_frames)


class Suite(Backend):
    """A benchmark suite: builds scenes for its tasks."""

    role = "suite"
    offers: ClassVar[tuple[Support, ...]] = ()
    """Every way a robot can meet this suite's scenes, over all its parameters (``partflow backends`` lists them);
    :meth:`robot_support` says which one a configured suite offers."""

    @property
    @abstractmethod
    def tasks(self) -> tuple[str, ...]: ...

    def robot_support(self) -> Support | None:
        """How a robot meets this suite's scenes (None: they hold no robot and only perception runs on them)."""
        return None

    @abstractmethod
    def make_scene(self, task: str, embodiment: Embodiment | None = None) -> Scene:
        """A scene of ``task``, with ``embodiment``'s robot inserted or adopted (see :meth:`robot_support`); close
        it (``with suite.make_scene(task) as scene:``) when done with it."""

    def close(self) -> None:
        """Release what the suite itself holds (nothing by default; scenes are closed by whoever made them)."""
        return None

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
