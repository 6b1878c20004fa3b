"""Rigid alignment of a recorded demonstration onto the current part, and the bend of its motion onto a goal.

A demo is moved onto the current part by a yaw about the world vertical through the demo's frame-0 part centroid
followed by the translation between the two centroids (:class:`YawAlignment`). The yaw comes from the surface the
part is mounted on (the cabinet front behind a handle: :func:`support_yaw`), which turns with the object; a part
that stands on a horizontal surface (a block or a cup on the table) has no such yaw, and is turned instead so that the
demo's horizontal travel points at the goal (:func:`travel_yaw`), when there is one.

Bending onto a goal (:func:`hinge_of`, :func:`hinge_bend`): a demo whose part turns about one fixed axis (a door on
its hinge) is bent by scaling its rotation angle, so the part stays on its arc; other motions are bent by a straight
shift that grows with the path travelled (the retrieval generator's own bend).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from partflow.geometry.camera import depth_to_points
from partflow.types import CameraIntrinsics

SUPPORT_RADIUS = 0.08
"""Points within this distance (m) of the part centroid, outside the part mask, are the candidates for its support."""
PLANE_TOLERANCE = 0.006
"""A point within this distance (m) of a plane is an inlier of it."""
MIN_SUPPORT_POINTS = 30
"""Fewer support points than this (or too few inliers) gives no yaw."""
MAX_VERTICAL_TILT = 0.5
"""A support plane whose normal has a vertical component above this (|n_z|) is not a vertical face: no yaw."""


def rot_z(angle: float) -> np.ndarray:
    """The 3x3 rotation by ``angle`` (rad) about the world vertical."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def wrap(angle: float) -> float:
    """``angle`` wrapped into [-pi, pi)."""
    return float((angle + np.pi) % (2 * np.pi) - np.pi)


def _plane_normal(points: np.ndarray, rng: np.random.Generator, iterations: int = 60) -> np.ndarray | None:
    """Unit normal of the dominant plane among ``points`` (a small RANSAC, refined by a least-squares fit to its
    inliers), or None when no plane holds enough of them."""
    best, best_count = None, 0
    for _ in range(iterations):
        a, b, c = points[rng.choice(len(points), 3, replace=False)]
        n = np.cross(b - a, c - a)
        norm = np.linalg.norm(n)
        if norm < 1e-9:
            continue
        n /= norm
        count = int(np.sum(np.abs((points - a) @ n) < PLANE_TOLERANCE))
        if count > best_count:
            best, best_count = (a, n), count
    if best is None or best_count < MIN_SUPPORT_POINTS:
        return None
    a, n = best
    inliers = points[np.abs((points - a) @ n) < PLANE_TOLERANCE]
    _, _, vt = np.linalg.svd(inliers - inliers.mean(axis=0), full_matrices=False)
    return vt[-1]


def support_normal(depth: np.ndarray, mask: np.ndarray, intrinsics: CameraIntrinsics,
                   world_from_camera: np.ndarray) -> np.ndarray | None:
    """The unit normal (toward the camera) of the surface the part in ``mask`` is mounted on or stands on: the
    dominant plane among the depth points within :data:`SUPPORT_RADIUS` of the part's centroid that lie outside the
    mask. None when too few points are seen around the part or no plane holds enough of them."""
    part = depth_to_points(depth, intrinsics, world_from_camera, mask=mask)
    if len(part) == 0:
        return None
    centre = part.mean(axis=0)
    around = depth_to_points(depth, intrinsics, world_from_camera, mask=~mask)
    around = around[np.linalg.norm(around - centre, axis=1) < SUPPORT_RADIUS]
    if len(around) < MIN_SUPPORT_POINTS:
        return None
    normal = _plane_normal(around, np.random.default_rng(0))
    if normal is None:
        return None
    eye = np.asarray(world_from_camera, dtype=np.float64)[:3, 3]
    return -normal if np.dot(eye - centre, normal) < 0 else normal


def normal_yaw(normal: np.ndarray | None) -> float | None:
    """The yaw (rad) of a vertical surface's outward ``normal``; None for no normal or a surface that is not vertical
    (its normal's vertical component above :data:`MAX_VERTICAL_TILT`)."""
    if normal is None or abs(normal[2]) > MAX_VERTICAL_TILT:
        return None
    return float(np.arctan2(normal[1], normal[0]))


def is_horizontal(normal: np.ndarray | None, min_up: float = 0.9) -> bool:
    """Whether ``normal`` is that of a horizontal surface (a part standing on the table)."""
    return normal is not None and abs(float(normal[2])) >= min_up


def support_yaw(depth: np.ndarray, mask: np.ndarray, intrinsics: CameraIntrinsics,
                world_from_camera: np.ndarray) -> float | None:
    """The yaw (rad) of the outward normal of the vertical surface the part in ``mask`` is mounted on (a cabinet
    front behind a handle), or None (:func:`support_normal`, :func:`normal_yaw`)."""
    return normal_yaw(support_normal(depth, mask, intrinsics, world_from_camera))


def travel_yaw(start: np.ndarray, end: np.ndarray, here: np.ndarray, goal: np.ndarray,
               min_travel: float = 0.05) -> float:
    """The yaw that turns the demo's horizontal travel (``start`` to ``end``) toward the goal's direction from the
    current part (``here`` to ``goal``); 0 when either is shorter than ``min_travel`` (m)."""
    demo, want = (end - start)[:2], (goal - here)[:2]
    if np.linalg.norm(demo) < min_travel or np.linalg.norm(want) < min_travel:
        return 0.0
    return wrap(float(np.arctan2(want[1], want[0]) - np.arctan2(demo[1], demo[0])))


@dataclass(frozen=True)
class YawAlignment:
    """x -> R_z(yaw) (x - demo_centre) + here: the demo's frame-0 part centroid onto the current one, turned by
    ``yaw`` about the vertical through it."""

    yaw: float
    demo_centre: np.ndarray
    here: np.ndarray

    @property
    def matrix(self) -> np.ndarray:
        """The 4x4 world transform A (a demo's part displacement T_k becomes A T_k A^-1)."""
        r = rot_z(self.yaw)
        out = np.eye(4)
        out[:3, :3] = r
        out[:3, 3] = self.here - r @ self.demo_centre
        return out

    def apply(self, points: np.ndarray) -> np.ndarray:
        """``points`` (M, 3) moved by the alignment."""
        return (np.asarray(points, dtype=np.float64) - self.demo_centre) @ rot_z(self.yaw).T + self.here


@dataclass(frozen=True)
class Hinge:
    """A fixed rotation axis (world): unit ``axis`` through ``point``; ``angles`` (rad) per demo frame."""

    axis: np.ndarray
    point: np.ndarray
    angles: np.ndarray


def _axis_angle(rotation: np.ndarray) -> tuple[np.ndarray, float]:
    angle = float(np.arccos(np.clip((np.trace(rotation) - 1) / 2, -1.0, 1.0)))
    w = np.array([rotation[2, 1] - rotation[1, 2], rotation[0, 2] - rotation[2, 0], rotation[1, 0] - rotation[0, 1]])
    norm = np.linalg.norm(w)
    return (w / norm if norm > 1e-9 else np.array([0.0, 0.0, 1.0])), angle


def hinge_of(part_poses: np.ndarray, min_angle: float = np.radians(20.0), tolerance: float = 0.01) -> Hinge | None:
    """The fixed axis of a recorded part motion (world poses T_k, one per frame), when it is one: the final
    displacement D = T_N T_0^-1 turns by at least ``min_angle`` with (almost) no slide along its axis, and every frame's
    displacement T_k T_0^-1 moves points as that one rotation by some angle does (to within ``tolerance`` m on a 0.3 m
    probe). None for any other motion (a slide, a carry, a lift then tilt)."""
    poses = np.asarray(part_poses, dtype=np.float64)
    inv0 = np.linalg.inv(poses[0])
    final = poses[-1] @ inv0
    axis, angle = _axis_angle(final[:3, :3])
    if angle < min_angle:
        return None
    t = final[:3, 3]
    if abs(float(t @ axis)) > tolerance:
        return None
    # the point on the axis nearest the origin: (I - R) p = t restricted to the plane perpendicular to the axis
    point, *_ = np.linalg.lstsq(np.eye(3) - final[:3, :3], t - (t @ axis) * axis, rcond=None)
    probes = poses[0][:3, 3] + 0.3 * np.eye(3)
    angles = []
    for pose in poses:
        disp = pose @ inv0
        a_k, ang = _axis_angle(disp[:3, :3])
        ang = ang if float(a_k @ axis) >= 0 else -ang
        moved = (probes - point) @ _rodrigues(axis, ang).T + point
        actual = probes @ disp[:3, :3].T + disp[:3, 3]
        if np.max(np.linalg.norm(moved - actual, axis=1)) > tolerance:
            return None
        angles.append(ang)
    return Hinge(axis, point, np.asarray(angles))


def _rodrigues(axis: np.ndarray, angle: float) -> np.ndarray:
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)


def hinge_turns(hinge: Hinge) -> np.ndarray:
    """(N, 4, 4) world displacements turning about ``hinge`` by each of its frames' angles."""
    out = np.tile(np.eye(4), (len(hinge.angles), 1, 1))
    for k, angle in enumerate(hinge.angles):
        r = _rodrigues(hinge.axis, float(angle))
        out[k, :3, :3] = r
        out[k, :3, 3] = hinge.point - r @ hinge.point
    return out


def moved_hinge(hinge: Hinge, alignment: YawAlignment) -> Hinge:
    """``hinge`` carried by ``alignment`` (its axis turned, its point moved)."""
    return Hinge(rot_z(alignment.yaw) @ hinge.axis, alignment.apply(hinge.point[None])[0], hinge.angles)


def hinge_scale(hinge: Hinge, start: np.ndarray, goal: np.ndarray, limits: tuple[float, float] = (0.5, 1.5)) -> float:
    """The factor on the hinge's angles that brings the point ``start`` (on the part at frame 0) nearest ``goal``:
    the angle from ``start`` to ``goal`` about the axis (both projected onto the plane perpendicular to it), over the
    demo's final angle, clipped to ``limits``; 1 when the final angle is zero or the goal lies on the axis."""
    final = float(hinge.angles[-1])
    u = start - hinge.point
    v = goal - hinge.point
    u -= (u @ hinge.axis) * hinge.axis
    v -= (v @ hinge.axis) * hinge.axis
    if abs(final) < 1e-6 or np.linalg.norm(u) < 1e-6 or np.linalg.norm(v) < 1e-6:
        return 1.0
    want = float(np.arctan2(np.cross(u, v) @ hinge.axis, u @ v))
    if want * final < 0 and abs(want) > np.pi / 2:  # the short way round is backwards: the long way, same sense
        want += 2 * np.pi * np.sign(final)
    return float(np.clip(want / final, *limits))


def hinge_bend(points: np.ndarray, hinge: Hinge, frame: int, scale: float) -> np.ndarray:
    """The part's ``points`` (M, 3) of demo ``frame`` (already on the hinge's arc at its angle there) turned on to
    ``scale`` times that angle: each point stays at its distance from the axis."""
    extra = (scale - 1.0) * float(hinge.angles[frame])
    return (points - hinge.point) @ _rodrigues(hinge.axis, extra).T + hinge.point
