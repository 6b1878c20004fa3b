"""The Panda hand measured on its collision meshes: the canonical gripper frame, the finger and palm boxes.

Everything is computed from ``panda.urdf`` and its OBJ files (:mod:`partflow_panda.model`) with the fingers at full
opening, in the hand frame first and then in the canonical gripper frame (approach +z, closing along x, origin
midway between the finger pads). A finger's *pad* is the face of its collision mesh nearest the closing plane.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np
from scipy.spatial import ConvexHull

from partflow_panda import model

PAD_FACE_TOL = 5e-4
"""Vertices this close to a finger's innermost point along its closing axis form its pad face."""
FINGER_SLABS = 3
PALM_SLABS = 3
"""Boxes per finger and for the palm, stacked along the approach axis (see :func:`slab_boxes`)."""


@dataclass(frozen=True)
class HandFacts:
    """The measured hand: where the canonical gripper frame sits and the boxes of the fingers and the palm."""

    hand_from_gripper: np.ndarray
    """The canonical gripper frame in the ``panda_hand`` frame."""
    flange_from_gripper: np.ndarray
    """The canonical gripper frame in the flange (``panda_grasptarget``) frame."""
    max_width: float
    """Distance between the two pads at full opening."""
    pad_length: float
    """Extent of a pad along the approach axis."""
    finger_length: float
    """Extent of a finger along the approach axis."""
    finger_boxes: tuple[tuple[tuple[float, float, float], tuple[float, float, float]], ...]
    palm_boxes: tuple[tuple[tuple[float, float, float], tuple[float, float, float]], ...]


def _finger_in_hand(index: int) -> tuple[np.ndarray, np.ndarray]:
    """A finger's collision vertices in the hand frame at full opening, and its opening axis there."""
    joint = model.finger_joint(model.FINGER_JOINTS[index])
    pose = joint.child_in_hand(model.FINGER_OPEN)
    v = model.collision_vertices(model.FINGER_LINKS[index])
    return v @ pose[:3, :3].T + pose[:3, 3], joint.origin[:3, :3] @ joint.axis


def _pad(vertices: np.ndarray, axis: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre of the pad face (hand frame) and its length along the hand's z axis."""
    s = vertices @ axis
    face = vertices[s <= s.min() + PAD_FACE_TOL]
    low, high = face.min(axis=0), face.max(axis=0)
    centre = (low + high) / 2
    centre -= axis * (centre @ axis - s.min())  # on the face plane itself
    return centre, float(high[2] - low[2])


def _box(points: np.ndarray) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    low, high = points.min(axis=0), points.max(axis=0)
    centre, half = (low + high) / 2, (high - low) / 2
    return tuple(float(c) for c in centre), tuple(float(h) for h in half)


def slab_boxes(points: np.ndarray, slabs: int) -> tuple[tuple[tuple[float, float, float], tuple[float, float, float]],
                                                         ...]:
    """Boxes bounding the convex hull of ``points`` (the collision shape both simulators use for a mesh) in
    ``slabs`` equal slices along z: each slice's box is exact for the hull (its vertices in the slice and the hull
    edges' crossings of the slice planes), so a tapering finger is not padded out to its widest point."""
    hull = ConvexHull(points)
    edges = {tuple(sorted((int(a), int(b)))) for simplex in hull.simplices for a, b in zip(simplex, np.roll(simplex, 1))}
    p, q = points[[e[0] for e in edges]], points[[e[1] for e in edges]]
    cuts = np.linspace(points[:, 2].min(), points[:, 2].max(), slabs + 1)
    boxes = []
    for low, high in zip(cuts[:-1], cuts[1:]):
        inside = points[(points[:, 2] >= low - 1e-12) & (points[:, 2] <= high + 1e-12)]
        crossings = [inside]
        for z in (low, high):
            t = (z - p[:, 2]) / np.where(q[:, 2] == p[:, 2], np.inf, q[:, 2] - p[:, 2])
            hit = (t > 0) & (t < 1)
            crossings.append(p[hit] + t[hit, None] * (q[hit] - p[hit]))
        boxes.append(_box(np.concatenate(crossings)))
    return tuple(boxes)


@cache
def measure() -> HandFacts:
    """Measure the hand on the model's files (cached: the files do not change while the process runs)."""
    (left, left_axis), (right, right_axis) = _finger_in_hand(0), _finger_in_hand(1)
    left_pad, pad_length = _pad(left, left_axis)
    right_pad, _ = _pad(right, right_axis)
    x = left_axis / np.linalg.norm(left_axis)  # the jaw closes along the fingers' joint axes
    if abs(float(x @ right_axis) + np.linalg.norm(right_axis)) > 1e-9:
        raise ValueError("panda.urdf's finger joints do not open along opposite directions")
    width = float((left_pad - right_pad) @ x)
    z = np.array([0.0, 0.0, 1.0])  # the fingers point along the hand's z axis (across their joint axes)
    hand_from_gripper = np.eye(4)
    hand_from_gripper[:3, :3] = np.column_stack([x, np.cross(z, x), z])
    hand_from_gripper[:3, 3] = (left_pad + right_pad) / 2
    flange_from_gripper = np.linalg.inv(model.fixed_child_in_hand(model.FLANGE_LINK)) @ hand_from_gripper
    gripper_from_hand = np.linalg.inv(hand_from_gripper)

    def in_gripper(points: np.ndarray) -> np.ndarray:
        return points @ gripper_from_hand[:3, :3].T + gripper_from_hand[:3, 3]

    left_g, right_g = in_gripper(left), in_gripper(right)
    fingers = slab_boxes(left_g, FINGER_SLABS) + slab_boxes(right_g, FINGER_SLABS)
    palm = slab_boxes(in_gripper(model.collision_vertices(model.HAND_LINK)), PALM_SLABS)
    length = float(left_g[:, 2].max() - left_g[:, 2].min())
    return HandFacts(hand_from_gripper, flange_from_gripper, width, pad_length, length, fingers, palm)
