"""The abstract roles of the method. A backend of a role subclasses one of these and is registered by a plugin.

Every backend is built from its own parameter dataclass (see :mod:`partflow.registry`) and may be bound to the simulator
scene it runs in; only oracle backends need that binding, and they say so when it is missing.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, ClassVar, Self

import numpy as np

from partflow.errors import ConfigError, backend_label
from partflow.types import Grasp, Observation, PartMask, Plan, RGBDVideo, Tracks

ROLES: tuple[str, ...] = ("segmenter", "video_generator", "tracker", "grasp_detector", "embodiment", "suite")
"""Role names, as used in configs, in ``partflow backends`` and in the registry."""


class Backend(ABC):
    """Common base: keeps the validated parameters and the optional scene binding."""

    role: ClassVar[str] = ""
    oracle: ClassVar[bool] = False
    """True for backends that read the simulator's ground truth; they are labelled as oracles in every output."""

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
    """An embodiment's two-finger geometry in the canonical gripper frame (approach +z, closing along x).

    Each collision box is ``(centre xyz, half extents xyz)`` in the canonical frame with the fingers at ``max_width``;
    ``finger_boxes`` move with the opening, ``palm_boxes`` do not.
    """

    max_width: float
    finger_depth: float
    finger_boxes: tuple[tuple[tuple[float, float, float], tuple[float, float, float]], ...]
    palm_boxes: tuple[tuple[tuple[float, float, float], tuple[float, float, float]], ...] = ()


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


@dataclass
class ExecutionResult:
    """How executing one plan in a simulator went."""

    steps: int
    """Environment steps spent (they count toward the suite's episode cap)."""
    success: bool
    reason: str = ""
    """Why execution ended: 'success', 'plan finished', 'stalled', 'unreachable', 'step budget'."""
    details: dict[str, Any] = field(default_factory=dict)


class Embodiment(Backend):
    """A robot arm + end effector: maps canonical grasps onto its flange, solves IK, executes in its simulator."""

    role = "embodiment"

    def approach_distance(self) -> float:
        """Stand-off (metres, along the grasp's approach axis) from which the embodiment moves in to grasp; the
        planner checks that this pre-grasp pose is reachable too."""
        return 0.0

    @abstractmethod
    def gripper_model(self) -> GripperModel:
        """The finger collision model the grasp detector checks candidates with."""

    @abstractmethod
    def flange_from_gripper(self) -> np.ndarray:
        """Grasp offset: the 4x4 pose of the canonical gripper frame expressed in the embodiment's flange frame."""

    @abstractmethod
    def solve_ik(self, flange_pose: np.ndarray, initial: np.ndarray | None = None) -> np.ndarray:
        """Joint positions reaching ``flange_pose`` (world frame); raises UnreachableError when none is found."""

    @abstractmethod
    def forward_kinematics(self, joints: np.ndarray) -> np.ndarray:
        """The 4x4 world pose of the flange for ``joints``."""

    def execute(self, scene: Scene, plan: Plan, max_steps: int) -> ExecutionResult:
        """Approach, grasp (or touch) and follow ``plan.trajectory`` in ``scene``'s simulator, within ``max_steps``.

        Embodiments that drive a simulator override this; the default says that this one cannot drive ``scene``."""
        raise ConfigError(f"embodiment {type(self).__name__} has no driver for {type(scene).__name__} scenes")


class Scene(ABC):
    """One episode of a benchmark suite in its simulator: seeded reset, named cameras, a success judge."""

    task: str
    """The task sentence handed to the segmenter and the video generator."""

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


class Suite(Backend):
    """A benchmark suite: builds scenes for its tasks."""

    role = "suite"

    @property
    @abstractmethod
    def tasks(self) -> tuple[str, ...]: ...

    @abstractmethod
    def make_scene(self, task: str) -> Scene:
        """A scene of ``task``; close it (``with suite.make_scene(task) as scene:``) when done with it."""

    def close(self) -> None:
        """Release what the suite itself holds (nothing by default; scenes are closed by whoever made them)."""
        return None

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
