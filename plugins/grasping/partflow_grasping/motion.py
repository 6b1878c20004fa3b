"""Is the part pushed or held? Motion summary, the push rule and the contact face (numpy only).

The push rule (decided from motion and geometry, never from a task name): the part is *pushed* when its predicted
displacements ``part_motion`` (N+1, 4, 4, from frame 0)

1. carry its reference point at least ``push_min_travel`` and at most ``push_max_travel`` away,
2. rotate it by at most ``push_max_rotation_deg`` in every frame,
3. along a nearly straight stroke (sideways deviation <= ``push_max_lateral`` x travel, at least 3 mm allowed), and
4. go *into* the part's visible surface: at least ``push_min_face_fraction`` of the part's points lie on faces whose
   outward normal is within ``push_face_angle_deg`` of the reversed stroke direction; or, where the camera does not
   see that face, go *into the scene*: at least ``push_sweep_fraction`` of the part's points, swept along the stroke,
   pass within ``push_sweep_radius`` of scene points that are not the part (a button sinking into its housing, seen
   from behind).

A button pressed or a handle pushed down passes all four; a lifted object fails 4 (its visible top faces the motion and
nothing is above it), an opened door fails 2, a drawer pulled out fails 4.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from partflow_grasping.params import AntipodalParams


@dataclass(frozen=True)
class MotionSummary:
    """How the part's reference point moves over the predicted frames."""

    travel: float
    """Largest distance of the reference point from its frame-0 position, metres."""
    direction: np.ndarray | None
    """Unit direction of the stroke (toward the farthest displacement), None when the part does not move."""
    max_rotation_deg: float
    """Largest rotation angle of any frame's displacement."""
    lateral: float
    """Largest distance of the reference point from the straight stroke line, metres."""


def summarize_motion(part_motion: np.ndarray, reference: np.ndarray) -> MotionSummary:
    """Travel, direction, rotation and straightness of ``reference`` (a point of the part) under ``part_motion``."""
    rotations, translations = part_motion[:, :3, :3], part_motion[:, :3, 3]
    moved = np.einsum("nij,j->ni", rotations, reference) + translations
    disp = moved - reference
    dist = np.linalg.norm(disp, axis=1)
    cos = np.clip((np.trace(rotations, axis1=1, axis2=2) - 1) / 2, -1.0, 1.0)
    max_rot = float(np.degrees(np.arccos(cos)).max())
    far = int(np.argmax(dist))
    travel = float(dist[far])
    if travel < 1e-9:
        return MotionSummary(travel, None, max_rot, 0.0)
    direction = disp[far] / travel
    along = disp @ direction
    lateral = float(np.linalg.norm(disp - along[:, None] * direction, axis=1).max())
    return MotionSummary(travel, direction, max_rot, lateral)


def facing_fraction(normals: np.ndarray, direction: np.ndarray, angle_deg: float) -> np.ndarray:
    """Boolean selection of the normals within ``angle_deg`` of ``-direction`` (faces a push along it goes into)."""
    return normals @ -direction >= np.cos(np.radians(angle_deg))


def is_push(summary: MotionSummary | None, normals: np.ndarray, params: AntipodalParams,
            points: np.ndarray | None = None, scene: np.ndarray | None = None) -> bool:
    """The push rule of this module's docstring, on the part's outward ``normals`` (and, for rule 4's second half,
    its ``points`` and the ``scene`` cloud)."""
    if summary is None or summary.direction is None:
        return False
    if not params.push_min_travel <= summary.travel <= params.push_max_travel:
        return False
    if summary.max_rotation_deg > params.push_max_rotation_deg:
        return False
    if summary.lateral > max(0.003, params.push_max_lateral * summary.travel):
        return False
    face = facing_fraction(normals, summary.direction, params.push_face_angle_deg)
    if face.mean() >= params.push_min_face_fraction:
        return True
    if points is None or scene is None or params.push_sweep_fraction <= 0:
        return False
    return sweep_fraction(points, scene, summary.direction, summary.travel, params.push_sweep_radius,
                          params.collision_voxel_size) >= params.push_sweep_fraction


def sweep_fraction(points: np.ndarray, scene: np.ndarray, direction: np.ndarray, travel: float, radius: float,
                   own_radius: float) -> float:
    """Fraction of ``points`` that, moved along ``direction`` by up to ``travel``, come within ``radius`` of a scene
    point farther than ``own_radius`` from every part point (the part's own surface does not count)."""
    own = cKDTree(points)
    others = scene[~np.isfinite(own.query(scene, distance_upper_bound=own_radius)[0])]
    if len(others) == 0:
        return 0.0
    tree = cKDTree(others)
    hit = np.zeros(len(points), dtype=bool)
    for t in np.arange(radius, travel + 1e-9, radius):
        hit |= np.isfinite(tree.query(points + t * direction, distance_upper_bound=radius)[0])
    return float(hit.mean())


def contact_frame(points: np.ndarray, normals: np.ndarray, direction: np.ndarray, *, face_angle_deg: float,
                  slab: float, footprint: float = 0.01) -> tuple[np.ndarray, int, float]:
    """Pose of a push contact on the face a push along ``direction`` goes into, the face's point count, and how far
    the face's most upstream point within ``footprint`` of the origin stands proud of it (>= 0, along -direction).

    The face is the set of points whose outward normal opposes ``direction`` (within ``face_angle_deg``) and that lie
    within ``slab`` of the leading (most upstream) level along ``direction``; if none qualifies, the leading slab of
    all points is used. The origin is the centre of the face's robust bounding box (2nd-98th percentiles along its
    in-plane principal axes), not the mean of the points, which a one-sided view biases toward the camera. Where
    fewer face points lie within ``footprint`` of that centre than 60% of those around the best-supported face point
    (a non-convex face), the origin moves to the face point with the best support less distance from the box
    centre. It sits on
    the face level under it (the median along ``direction`` of the face points within ``footprint`` of the centre).
    +z is ``direction``; x is the face's long in-plane axis.
    """
    u = direction / np.linalg.norm(direction)
    s = points @ u
    face = facing_fraction(normals, u, face_angle_deg)
    if not face.any():
        face = np.ones(len(points), dtype=bool)
    lead = np.percentile(s[face], 5)
    face &= s <= lead + slab
    if not face.any():  # degenerate percentiles on tiny clouds
        face = s <= s.min() + slab
    pts = points[face]
    flat = pts - np.outer(pts @ u, u)  # projections on the plane through the origin, normal to u
    centre0 = flat.mean(axis=0)
    x_axis = _long_axis(flat - centre0, u)
    y_axis = np.cross(u, x_axis)
    a, b = (flat - centre0) @ x_axis, (flat - centre0) @ y_axis
    mid_a = 0.5 * (np.percentile(a, 2) + np.percentile(a, 98))
    mid_b = 0.5 * (np.percentile(b, 2) + np.percentile(b, 98))
    centre = centre0 + mid_a * x_axis + mid_b * y_axis
    # on a non-convex face (a handle's bar and its standoffs) the box centre may lie off the part or on its rim:
    # then take the face point that best supports the fingertips, near the box centre
    tree = cKDTree(flat)
    support = np.asarray(tree.query_ball_point(flat, footprint, return_length=True), dtype=np.float64)
    if len(tree.query_ball_point(centre, footprint)) < 0.6 * support.max():
        radius = max(0.5 * np.hypot(np.percentile(a, 98) - np.percentile(a, 2),
                                    np.percentile(b, 98) - np.percentile(b, 2)), 1e-6)
        merit = support / support.max() - np.linalg.norm(flat - centre, axis=1) / radius
        centre = flat[int(np.argmax(merit))]
    near = np.linalg.norm(flat - centre, axis=1) <= footprint
    under = (pts[near] if near.any() else pts) @ u
    level = float(np.median(under))
    pose = np.eye(4)
    pose[:3, :3] = np.column_stack([x_axis, y_axis, u])
    pose[:3, 3] = centre + level * u
    return pose, int(face.sum()), float(level - under.min())


def _long_axis(flat: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Largest principal axis of in-plane offsets ``flat``, sign-fixed; any perpendicular of ``u`` if degenerate."""
    ref = np.eye(3)[int(np.argmin(np.abs(u)))]
    ref = ref - (ref @ u) * u
    ref /= np.linalg.norm(ref)
    if len(flat) >= 3:
        evals, evecs = np.linalg.eigh(flat.T @ flat)
        axis = evecs[:, 2] - (evecs[:, 2] @ u) * u
        if evals[2] > 1.5 * evals[1] and np.linalg.norm(axis) > 1e-6:
            axis /= np.linalg.norm(axis)
            return axis if axis @ ref >= 0 else -axis
    return ref
