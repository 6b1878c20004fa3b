"""Where a door's hinge stands in the current scene: the demo's hinge moved across the door by the difference of the
two doors' widths, each measured from the handle to the door's edge on the hinge side.

A retrieved door demo turns its handle about the demo's hinge; moved onto the current handle, that hinge keeps the
demo's distance from the handle, so on a door 5 cm wider the handle is swung on an arc 5 cm too short (and the robot
pulls against the real one). The door the handle is mounted on is the dominant vertical plane behind it; along that
plane, horizontally and at the handle's height, its points run from the handle to the door's edge, where they stop
(past the edge lies the cabinet's side, turned away, or the room behind). That run, measured the same way on the demo's
frame 0 and on the current observation, gives the shift (:func:`edge_distance`, :func:`scene_hinge`).
"""

from __future__ import annotations

import numpy as np

from partflow.geometry.camera import depth_to_points
from partflow.types import CameraIntrinsics
from partflow_registration.align import Hinge

STRIP_HALF_HEIGHT = 0.03
"""Door points within this height (m) of the handle's centroid make the strip that is walked to the edge."""
PLANE_TOLERANCE = 0.006
"""A point within this distance (m) of the door's plane lies on it."""
MAX_GAP = 0.015
"""A gap wider than this (m) between consecutive strip points along the door ends the door."""
MAX_RUN = 0.6
"""Strip points further than this (m) from the handle are not looked at."""
MAX_SHIFT = 0.10
"""A width difference larger than this (m) is taken for a mismeasurement (something hides the edge): no shift."""


def edge_distance(depth: np.ndarray, mask: np.ndarray, intrinsics: CameraIntrinsics, world_from_camera: np.ndarray,
                  normal: np.ndarray, toward: np.ndarray) -> float | None:
    """Distance (m) from the centroid of the part in ``mask`` to the edge of the vertical plane it is mounted on
    (unit ``normal``), walking horizontally along the plane toward ``toward`` (a world point, the hinge's side); None
    when the plane shows no run of points that way."""
    part = depth_to_points(depth, intrinsics, world_from_camera, mask=mask)
    if len(part) == 0:
        return None
    centre = part.mean(axis=0)
    u = along_door(normal, centre, toward)
    if u is None:
        return None
    around = depth_to_points(depth, intrinsics, world_from_camera, mask=~mask)
    # the plane's offset from the points just beside the handle (the handle stands proud of it)
    near = around[np.linalg.norm(around - centre, axis=1) < 0.08]
    if len(near) < 10:
        return None
    heights = near @ normal
    offset = float(np.median(heights[np.abs(heights - np.median(heights)) < 2 * PLANE_TOLERANCE]))
    strip = around[(np.abs(around @ normal - offset) < PLANE_TOLERANCE)
                   & (np.abs(around[:, 2] - centre[2]) < STRIP_HALF_HEIGHT)]
    run = np.sort((strip - centre) @ u)
    run = run[(run >= 0.0) & (run <= MAX_RUN)]
    if len(run) < 5:
        return None
    gaps = np.flatnonzero(np.diff(run) > MAX_GAP)
    return float(run[gaps[0]] if len(gaps) else run[-1])


def along_door(normal: np.ndarray, centre: np.ndarray, toward: np.ndarray) -> np.ndarray | None:
    """The unit horizontal direction in the vertical plane of unit ``normal`` that points from ``centre`` toward
    ``toward`` (None for a plane that is not vertical)."""
    u = np.cross([0.0, 0.0, 1.0], normal)
    norm = np.linalg.norm(u)
    if norm < 1e-6:
        return None
    u /= norm
    return u if np.dot(np.asarray(toward, dtype=np.float64) - centre, u) >= 0 else -u


def scene_hinge(hinge: Hinge, demo_edge: float | None, here_edge: float | None, normal: np.ndarray,
                here: np.ndarray) -> tuple[Hinge, float]:
    """``hinge`` (already moved onto the current part, whose centroid is ``here``) shifted along the current door
    (in its plane of unit ``normal``, away from the handle) by ``here_edge - demo_edge``, and that shift (m);
    unchanged (0) when either distance is unknown or they differ by more than :data:`MAX_SHIFT`."""
    u = along_door(normal, here, hinge.point)
    if u is None or demo_edge is None or here_edge is None or abs(here_edge - demo_edge) > MAX_SHIFT:
        return hinge, 0.0
    shift = here_edge - demo_edge
    return Hinge(hinge.axis, hinge.point + shift * u, hinge.angles), float(shift)
