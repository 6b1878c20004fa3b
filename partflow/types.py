"""Typed data that flows between the roles of the method.

Every type checks its arrays when it is built (shape, dtype, finite values), so bad data is stopped where it enters
with an error that names the field, instead of surfacing later as a silently wrong plan.

Conventions
-----------
* Images are ``H x W``; pixel coordinates are ``(x, y)`` = (column, row), OpenCV style.
* Cameras follow OpenCV axes: +x right, +y down, +z forward (depth is the z coordinate, metres).
* ``world_from_camera`` is a 4x4 homogeneous transform taking camera-frame points to the world frame.
* Grasps live in the canonical gripper frame: approach along +z, fingers close along x, origin between the fingertips.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from partflow.errors import InputError

# ----------------------------------------------------------------------------------------------------------------------
# validation helpers


def _check_array(name: str, value: Any, *, dtype: Any, ndim: int | None = None, shape: tuple | None = None) -> np.ndarray:
    """Check that ``value`` is an ndarray of ``dtype`` with ``ndim``/``shape`` (``None`` entries in shape are free)."""
    if not isinstance(value, np.ndarray):
        raise InputError(f"{name} must be a numpy array, got {type(value).__name__}")
    if value.dtype != np.dtype(dtype):
        raise InputError(f"{name} must have dtype {np.dtype(dtype)}, got {value.dtype}")
    if ndim is not None and value.ndim != ndim:
        raise InputError(f"{name} must have {ndim} dimensions, got shape {value.shape}")
    if shape is not None and (value.ndim != len(shape)
                              or any(s is not None and s != v for s, v in zip(shape, value.shape))):
        want = "x".join("?" if s is None else str(s) for s in shape)
        raise InputError(f"{name} must have shape {want}, got {'x'.join(map(str, value.shape))}")
    return value


def _check_finite(name: str, value: np.ndarray) -> None:
    if not np.all(np.isfinite(value)):
        raise InputError(f"{name} contains NaN or infinite values")


def check_pose(name: str, pose: Any) -> np.ndarray:
    """Check a 4x4 rigid transform: finite, orthonormal rotation with det +1, last row [0, 0, 0, 1]."""
    pose = np.asarray(pose, dtype=np.float64)
    if pose.shape != (4, 4):
        raise InputError(f"{name} must be a 4x4 matrix, got shape {pose.shape}")
    _check_finite(name, pose)
    r = pose[:3, :3]
    if not np.allclose(r @ r.T, np.eye(3), atol=1e-4) or np.linalg.det(r) < 0:
        raise InputError(f"{name} rotation block is not a proper rotation (R R^T != I or det < 0)")
    if not np.allclose(pose[3], [0, 0, 0, 1], atol=1e-9):
        raise InputError(f"{name} last row must be [0, 0, 0, 1], got {pose[3].tolist()}")
    return pose


# ----------------------------------------------------------------------------------------------------------------------
# camera and observation


@dataclass(frozen=True)
class CameraIntrinsics:
    """Pinhole intrinsics of an ``width x height`` image (no distortion; simulators render none)."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self) -> None:
        for key in ("fx", "fy", "cx", "cy"):
            v = getattr(self, key)
            if not np.isfinite(v):
                raise InputError(f"camera intrinsics {key} must be finite, got {v}")
        if self.fx <= 0 or self.fy <= 0:
            raise InputError(f"camera focal lengths must be positive, got fx={self.fx}, fy={self.fy}")
        if self.width <= 0 or self.height <= 0:
            raise InputError(f"camera image size must be positive, got {self.width}x{self.height}")

    @property
    def matrix(self) -> np.ndarray:
        """The 3x3 camera matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @classmethod
    def from_fovy(cls, fovy_deg: float, width: int, height: int) -> CameraIntrinsics:
        """Square pixels, principal point at the image centre, vertical field of view ``fovy_deg``."""
        f = 0.5 * height / np.tan(np.deg2rad(fovy_deg) / 2)
        return cls(fx=f, fy=f, cx=(width - 1) / 2, cy=(height - 1) / 2, width=width, height=height)

    def to_dict(self) -> dict[str, float]:
        return {"fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy, "width": self.width, "height": self.height}


def _check_depth(name: str, depth: np.ndarray, shape: tuple[int, int]) -> None:
    _check_array(name, depth, dtype=np.float32, shape=shape)
    if np.isnan(depth).all():
        raise InputError(f"{name} is all NaN: the renderer or sensor returned no depth")
    if np.any(depth < 0):
        raise InputError(f"{name} has negative values; depth must be metres along the optical axis (>= 0)")
    if not np.any(np.isfinite(depth) & (depth > 0)):
        raise InputError(f"{name} has no valid (finite, > 0) pixel: is the depth in metres and the camera looking at the scene?")


@dataclass
class Observation:
    """One RGBD frame from a calibrated camera.

    ``depth`` is metric z-depth in metres; pixels without a measurement are 0 or NaN (they are ignored, never lifted).
    ``segmentation`` is optional simulator ground truth (an int32 object id per pixel) used only by oracle backends.
    """

    rgb: np.ndarray
    depth: np.ndarray
    intrinsics: CameraIntrinsics
    world_from_camera: np.ndarray
    segmentation: np.ndarray | None = None
    camera: str = ""

    def __post_init__(self) -> None:
        _check_array("observation rgb", self.rgb, dtype=np.uint8, shape=(None, None, 3))
        h, w = self.rgb.shape[:2]
        if (w, h) != (self.intrinsics.width, self.intrinsics.height):
            raise InputError(f"observation rgb is {w}x{h} but the intrinsics are for "
                             f"{self.intrinsics.width}x{self.intrinsics.height}")
        _check_depth("observation depth", self.depth, (h, w))
        self.world_from_camera = check_pose("observation world_from_camera", self.world_from_camera)
        if self.segmentation is not None:
            _check_array("observation segmentation", self.segmentation, dtype=np.int32, shape=(h, w))

    @property
    def shape(self) -> tuple[int, int]:
        return self.rgb.shape[:2]


@dataclass
class PartMask:
    """Boolean ``H x W`` mask of the object part the end effector must hold or touch, in frame 0.

    ``track_mask`` optionally names a larger region that moves rigidly with the part (the whole door around its
    handle); the tracker follows it because a small textureless part alone is hard to follow. Default: the part itself.
    """

    mask: np.ndarray
    source: str = ""
    track_mask: np.ndarray | None = None

    def __post_init__(self) -> None:
        _check_array("part mask", self.mask, dtype=np.bool_, ndim=2)
        if not self.mask.any():
            raise InputError("part mask is empty: the segmenter found no pixel of the target part")
        if self.track_mask is not None:
            _check_array("part track_mask", self.track_mask, dtype=np.bool_, shape=self.mask.shape)
            if not self.track_mask.any():
                raise InputError("part track_mask is empty")

    @property
    def tracked(self) -> np.ndarray:
        """The region whose pixels are tracked (``track_mask`` if given, else the part mask)."""
        return self.mask if self.track_mask is None else self.track_mask

    @property
    def area(self) -> int:
        return int(self.mask.sum())


@dataclass
class RGBDVideo:
    """Frames 0..N of a (predicted or recorded) future, frame 0 being the current observation.

    ``masks`` optionally carries the part mask per frame (generators that predict a mask channel, oracles).
    ``oracle`` is True when the frames come from the simulator's ground truth rather than a model; such videos may
    carry ``part_poses`` (N+1, 4, 4), the world pose of the part's body in each frame, which oracle trackers follow.
    """

    rgb: np.ndarray
    depth: np.ndarray
    intrinsics: CameraIntrinsics
    world_from_camera: np.ndarray
    masks: np.ndarray | None = None
    source: str = ""
    oracle: bool = False
    part_poses: np.ndarray | None = None
    info: dict[str, Any] = field(default_factory=dict)
    """What the generator wants recorded about this video (the demo it retrieved, its goal); JSON-able values."""

    def __post_init__(self) -> None:
        _check_array("video rgb", self.rgb, dtype=np.uint8, shape=(None, None, None, 3))
        n, h, w = self.rgb.shape[:3]
        if n < 2:
            raise InputError(f"a video needs at least 2 frames (the current one and a future one), got {n}")
        if (w, h) != (self.intrinsics.width, self.intrinsics.height):
            raise InputError(f"video frames are {w}x{h} but the intrinsics are for "
                             f"{self.intrinsics.width}x{self.intrinsics.height}")
        _check_array("video depth", self.depth, dtype=np.float32, shape=(n, h, w))
        for i in range(n):
            _check_depth(f"video depth frame {i}", self.depth[i], (h, w))
        self.world_from_camera = check_pose("video world_from_camera", self.world_from_camera)
        if self.masks is not None:
            _check_array("video masks", self.masks, dtype=np.bool_, shape=(n, h, w))
        if self.part_poses is not None:
            _check_array("video part_poses", self.part_poses, dtype=np.float64, shape=(n, 4, 4))
            _check_finite("video part_poses", self.part_poses)

    @property
    def num_frames(self) -> int:
        return int(self.rgb.shape[0])


@dataclass
class Tracks:
    """2D tracks of ``M`` query pixels through frames 0..N: ``points`` (N+1, M, 2) float32 xy, ``visible`` (N+1, M) bool.

    A point is invisible from the frame it was lost on; its coordinates there are meaningless and must not be used.
    """

    points: np.ndarray
    visible: np.ndarray
    source: str = ""
    info: dict[str, Any] = field(default_factory=dict)
    """What the tracker wants recorded about these tracks (per-frame motions, restarts); JSON-able values."""

    def __post_init__(self) -> None:
        _check_array("track points", self.points, dtype=np.float32, shape=(None, None, 2))
        n, m = self.points.shape[:2]
        _check_array("track visibility", self.visible, dtype=np.bool_, shape=(n, m))
        if m == 0:
            raise InputError("tracks have no query point")
        _check_finite("visible track points", self.points[self.visible])

    @property
    def num_frames(self) -> int:
        return int(self.points.shape[0])

    @property
    def num_points(self) -> int:
        return int(self.points.shape[1])


@dataclass
class SceneFlow:
    """3D part points per frame in the world frame: ``points`` (N+1, M, 3), ``valid`` (N+1, M).

    A point is valid in a frame when its track is visible there and lands on valid depth. The scene flow of frame n is
    ``points[n] - points[n-1]`` on the points valid in both frames.
    """

    points: np.ndarray
    valid: np.ndarray

    def __post_init__(self) -> None:
        _check_array("scene-flow points", self.points, dtype=np.float64, shape=(None, None, 3))
        n, m = self.points.shape[:2]
        _check_array("scene-flow validity", self.valid, dtype=np.bool_, shape=(n, m))
        _check_finite("valid scene-flow points", self.points[self.valid])

    @property
    def num_frames(self) -> int:
        return int(self.points.shape[0])

    def flow(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Flow vectors from frame n-1 to n and the boolean selection of points they belong to."""
        both = self.valid[n - 1] & self.valid[n]
        return self.points[n][both] - self.points[n - 1][both], both

    @property
    def valid_counts(self) -> list[int]:
        return [int(c) for c in self.valid.sum(axis=1)]


@dataclass
class RigidFit:
    """The rigid motion ``transform`` (4x4, world frame) that carries the part from frame n-1 to frame n."""

    transform: np.ndarray
    num_points: int
    num_inliers: int
    rmse: float
    """Root-mean-square residual of the inliers, metres."""

    def to_dict(self) -> dict[str, Any]:
        return {"transform": self.transform.tolist(), "num_points": self.num_points, "num_inliers": self.num_inliers,
                "rmse_m": self.rmse}


@dataclass(frozen=True)
class GraspKind:
    """What a grasp does with the part: ``closes`` says whether the end effector closes on it (a grasp) or presses
    with the closed fingertips (a contact, for pushed parts)."""

    name: str
    closes: bool
    description: str = ""


GRASP_KINDS: dict[str, GraspKind] = {
    "grasp": GraspKind("grasp", closes=True, description="close the fingers on the part and carry it"),
    "contact": GraspKind("contact", closes=False, description="push the part with the closed fingertips"),
}
"""The grasp kinds a :class:`Grasp` may have; plugins add theirs with :func:`register_grasp_kind`."""


def register_grasp_kind(kind: GraspKind) -> GraspKind:
    """Make ``kind`` a valid :attr:`Grasp.kind` (a plugin's detector and embodiment agree on what it means)."""
    known = GRASP_KINDS.get(kind.name)
    if known is not None and known != kind:
        raise InputError(f"grasp kind {kind.name!r} is already registered with another meaning: {known}")
    GRASP_KINDS[kind.name] = kind
    return kind


@dataclass
class Grasp:
    """A grasp (or a contact, for pushed parts) as a pose of the canonical gripper frame in the world.

    ``width`` is the opening between the fingers in metres (0 for a contact); ``score`` is higher for better grasps;
    ``kind`` names a :data:`GRASP_KINDS` entry; ``preshape`` optionally gives a hand configuration (joint positions
    of a multi-finger hand) for this grasp.
    """

    pose: np.ndarray
    width: float = 0.0
    score: float = 0.0
    kind: str = "grasp"
    source: str = ""
    preshape: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.pose = check_pose("grasp pose", self.pose)
        if self.kind not in GRASP_KINDS:
            raise InputError(f"unknown grasp kind {self.kind!r}; known kinds: {', '.join(sorted(GRASP_KINDS))}")
        if not np.isfinite(self.width) or self.width < 0:
            raise InputError(f"grasp width must be a finite non-negative number of metres, got {self.width}")
        if self.preshape is not None:
            self.preshape = np.asarray(self.preshape, dtype=np.float64)
            if self.preshape.ndim != 1 or not np.all(np.isfinite(self.preshape)):
                raise InputError(f"grasp preshape must be a finite 1-D joint vector, got shape {self.preshape.shape}")

    @property
    def closes(self) -> bool:
        """Whether executing it closes the end effector on the part."""
        return GRASP_KINDS[self.kind].closes

    def moved_to(self, pose: np.ndarray) -> Grasp:
        """The same grasp at another pose (a symmetric variant)."""
        return Grasp(pose, self.width, self.score, self.kind, self.source, self.preshape)

    def to_dict(self) -> dict[str, Any]:
        out = {"pose": self.pose.tolist(), "width": self.width, "score": self.score, "kind": self.kind,
               "source": self.source}
        if self.preshape is not None:
            out["preshape"] = self.preshape.tolist()
        return out


@dataclass
class ReachResult:
    """What the planner found out about the embodiment's reach along the chosen trajectory.

    ``joints[n]`` is the IK solution of waypoint n (None from the first unreachable one on), in the embodiment's
    joint order; ``pregrasp_joints`` the solution of the pre-grasp pose ``approach_distance_m`` back along the
    approach; ``max_error_mm``/``max_error_deg`` the largest FK(IK) residual over the solved waypoints."""

    joints: list[np.ndarray | None]
    pregrasp_joints: np.ndarray | None
    approach_distance_m: float
    candidates_tried: int
    failure: str = ""
    max_error_mm: float = 0.0
    max_error_deg: float = 0.0

    @property
    def reachable_waypoints(self) -> int:
        return int(sum(q is not None for q in self.joints))

    @property
    def complete(self) -> bool:
        """Every waypoint and the pre-grasp were solved."""
        return self.pregrasp_joints is not None and all(q is not None for q in self.joints)

    def to_dict(self) -> dict[str, Any]:
        return {"reachable_waypoints": self.reachable_waypoints, "waypoints": len(self.joints),
                "complete": self.complete, "approach_distance_m": self.approach_distance_m,
                "candidates_tried": self.candidates_tried, "failure": self.failure,
                "max_error_mm": round(self.max_error_mm, 3), "max_error_deg": round(self.max_error_deg, 3),
                "joints": [None if q is None else q.tolist() for q in self.joints],
                "pregrasp_joints": None if self.pregrasp_joints is None else self.pregrasp_joints.tolist()}


@dataclass
class PlanEvidence:
    """How the plan was arrived at, per stage (for people and results records; nothing downstream acts on it)."""

    mask_area_px: int
    tracked_region_px: int
    queries: int
    visible_per_frame: list[int]
    lifted_per_frame: list[int]
    fit_points_per_frame: list[int]
    fit_inliers_per_frame: list[int]
    fit_rmse_mm_per_frame: list[float]
    video_source: str
    video_oracle: bool
    tracker_source: str
    carries_rotation: bool
    frames_planned: int
    notes: list[str] = field(default_factory=list)
    video_info: dict[str, Any] = field(default_factory=dict)
    """What the video generator reported about this video (:attr:`RGBDVideo.info`)."""
    tracker_info: dict[str, Any] = field(default_factory=dict)
    """What the tracker reported about these tracks (:attr:`Tracks.info`)."""

    def to_dict(self) -> dict[str, Any]:
        return {k: _jsonable(v) for k, v in self.__dict__.items()}


def _jsonable(value: Any) -> Any:
    """Arrays and numpy scalars inside backend info dicts, as JSON values."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    return value


@dataclass
class Plan:
    """What the planner returns: the part's motion, the grasp and the end-effector trajectory, with the evidence.

    ``part_poses[n]`` is the part's rigid displacement from frame 0 to frame n (``part_poses[0]`` is identity);
    ``trajectory[n]`` is ``P_n``, the pose of the canonical gripper frame in the world (``trajectory[0] = P_0``);
    ``reach`` is what the embodiment's IK found along it (None when planning without an embodiment).
    """

    task: str
    part_poses: np.ndarray
    trajectory: np.ndarray
    grasp: Grasp | None
    fits: list[RigidFit]
    mask: PartMask
    video: RGBDVideo
    tracks: Tracks
    scene_flow: SceneFlow
    evidence: PlanEvidence
    reach: ReachResult | None = None
    timings: dict[str, float] = field(default_factory=dict)
    reliable: bool = True
    warnings: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (the arrays that define the plan, not the video)."""
        return {
            "task": self.task,
            "reliable": self.reliable,
            "warnings": list(self.warnings),
            "grasp": None if self.grasp is None else self.grasp.to_dict(),
            "trajectory": self.trajectory.tolist(),
            "part_poses": self.part_poses.tolist(),
            "fits": [f.to_dict() for f in self.fits],
            "timings_s": dict(self.timings),
            "evidence": self.evidence.to_dict(),
            "reach": None if self.reach is None else self.reach.to_dict(),
            "video": {"frames": self.video.num_frames, "source": self.video.source, "oracle": self.video.oracle},
            "tracks": {"points": self.tracks.num_points, "source": self.tracks.source},
            "mask": {"area_px": self.mask.area, "source": self.mask.source},
        }
