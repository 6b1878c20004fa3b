"""Where a demo's goal lies in the current scene: the demo's surroundings of its part's final position, found again
in the current scene by a horizontal shift.

A demo whose part is carried to something (a block into a bowl, a cup over a bowl) ends near that thing; the frame-0
points of the demo's scene around the part's final position (less the surface the part stood on and the part
itself) are its picture of the target. Shifting that picture over the current scene's points (less its support
surface and part) on a horizontal grid, the shift under which most of its points land on current points says where
the same target stands now, and the demo's end moved by that shift is the goal (:func:`scene_goal`). Occupancy is
counted on a voxel grid, so the search is a few array lookups (no KD-tree).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from partflow.geometry.camera import depth_to_points
from partflow.types import CameraIntrinsics

TARGET_RADIUS = 0.10
"""Demo points within this horizontal distance (m) of the part's final position picture the target."""
ABOVE_SUPPORT = 0.01
"""Points less than this (m) above the support surface are that surface, not the target."""
VOXEL = 0.01
"""Grid cell (m) of the occupancy search."""
SEARCH = 0.40
"""Largest horizontal shift (m) searched, each way."""
REFINE_ROUNDS = 10
"""Most rounds of the centroid refinement of the grid's shift (it stops once a round moves it less than 1 mm)."""


@dataclass(frozen=True)
class SceneView:
    """One frame-0 view: its depth, part mask, camera and the height of the surface the part stands on."""

    depth: np.ndarray
    mask: np.ndarray
    intrinsics: CameraIntrinsics
    world_from_camera: np.ndarray
    support_height: float

    def points_above(self) -> np.ndarray:
        """The view's points outside the part mask and above its support surface."""
        pts = depth_to_points(self.depth, self.intrinsics, self.world_from_camera, mask=~self.mask)
        return pts[pts[:, 2] > self.support_height + ABOVE_SUPPORT]


def support_height(depth: np.ndarray, mask: np.ndarray, intrinsics: CameraIntrinsics,
                   world_from_camera: np.ndarray) -> float:
    """Height of the surface a part stands on: the median height of the lowest tenth of the part's points (its
    foot), which lies on that surface."""
    pts = depth_to_points(depth, intrinsics, world_from_camera, mask=mask)
    low = np.sort(pts[:, 2])[: max(1, len(pts) // 10)]
    # the foot is a little above the surface it stands on where the camera sees it from above: take 1 cm under it
    return float(np.median(low)) - ABOVE_SUPPORT


def _voxels(points: np.ndarray, origin: np.ndarray) -> np.ndarray:
    return np.floor((points - origin) / VOXEL).astype(np.int64)


def scene_goal(demo: SceneView, demo_end: np.ndarray, here: SceneView, refine: bool = False) -> tuple[np.ndarray, float]:
    """The demo's final part position ``demo_end`` carried into the current scene ``here`` by the horizontal shift
    that best lays the demo's target (its points within :data:`TARGET_RADIUS` of ``demo_end``) onto the current
    points, and the fraction of target points that land on one (0 when the demo shows no target). With ``refine``
    the grid's shift is refined to the move of the target's centroid (:func:`_centroid_shift`)."""
    target = demo.points_above()
    target = target[np.linalg.norm(target[:, :2] - demo_end[:2], axis=1) < TARGET_RADIUS]
    scene = here.points_above()
    if len(target) < 20 or len(scene) < 20:
        return demo_end.copy(), 0.0
    # the target's heights are taken relative to its support, so a table at another height still matches
    target = target - [0.0, 0.0, demo.support_height - here.support_height]
    origin = scene.min(axis=0) - SEARCH - 2 * VOXEL
    occupied = np.zeros(tuple(_voxels(scene.max(axis=0) + SEARCH + 2 * VOXEL, origin) + 2), dtype=bool)
    cells = _voxels(scene, origin)
    for dx in (-1, 0, 1):  # dilate by one cell: a point within about a cell of a current point counts
        for dy in (-1, 0, 1):
            for dz in (-1, 0, 1):
                occupied[cells[:, 0] + 1 + dx, cells[:, 1] + 1 + dy, cells[:, 2] + 1 + dz] = True
    base = np.unique(_voxels(target, origin) + 1, axis=0)  # one point per cell: the search costs cells, not pixels
    steps = np.arange(-int(SEARCH / VOXEL), int(SEARCH / VOXEL) + 1)
    sx, sy = np.meshgrid(steps, steps, indexing="ij")
    shifts = np.stack([sx.ravel(), sy.ravel(), np.zeros(sx.size, dtype=np.int64)], axis=1)
    idx = base[None] + shifts[:, None]                                      # (S, M, 3)
    inside = np.all((idx >= 0) & (idx < np.array(occupied.shape)), axis=2)
    idx = np.where(inside[..., None], idx, 0)
    hits = (occupied[idx[..., 0], idx[..., 1], idx[..., 2]] & inside).mean(axis=1)  # fraction of target cells
    best = int(np.argmax(hits))
    shift = shifts[best, :2] * VOXEL
    if refine:
        shift = _centroid_shift(target, scene, demo_end, shift)
    return demo_end + np.array([shift[0], shift[1], 0.0]), float(hits[best])


def _centroid_shift(target: np.ndarray, scene: np.ndarray, demo_end: np.ndarray, shift: np.ndarray) -> np.ndarray:
    """The grid's ``shift`` refined to the move of the target's centroid: the current points within
    :data:`TARGET_RADIUS` of the shifted demo end, less the demo's target points' centroid. Two rings of different
    radii (a bowl of another size) overlap about as well over a range of shifts, one wall on another; their
    centroids, seen from the same camera, still stand over their centres. The grid's shift is kept when the
    refinement moves it by more than a tenth of a metre (something else stood near the target)."""
    refined = shift
    for _ in range(REFINE_ROUNDS):  # the window follows the centroid (a mean shift), so a wider ring is taken whole
        near = scene[np.linalg.norm(scene[:, :2] - (demo_end[:2] + refined), axis=1) < TARGET_RADIUS]
        if len(near) < 20:
            return shift
        moved, refined = refined, near[:, :2].mean(axis=0) - target[:, :2].mean(axis=0)
        if np.linalg.norm(refined - moved) < 1e-3:
            break
    return refined if np.linalg.norm(refined - shift) < 0.1 else shift
