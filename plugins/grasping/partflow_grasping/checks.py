"""Input checks of the grasp detector: clouds and part motions (numpy only)."""

from __future__ import annotations

import numpy as np

from partflow.errors import InputError
from partflow.types import check_pose


def check_cloud(name: str, points: object) -> np.ndarray:
    """A world-frame cloud as float64 (M, 3): non-empty and finite, else :class:`InputError`."""
    try:
        arr = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be an (M, 3) array of metres: {exc}") from exc
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InputError(f"{name} must have shape (M, 3), got {arr.shape}")
    if len(arr) == 0:
        raise InputError(f"{name} is empty: no point to plan a grasp on (check the part mask and the depth)")
    bad = ~np.all(np.isfinite(arr), axis=1)
    if bad.any():
        raise InputError(f"{name} has {int(bad.sum())} of {len(arr)} points with NaN or infinite coordinates; drop "
                         "invalid depth before lifting pixels to points")
    return arr


def check_motion(part_motion: np.ndarray) -> np.ndarray:
    """Validate displacements (N+1, 4, 4): finite rigid transforms; raises :class:`InputError` otherwise."""
    motion = np.asarray(part_motion, dtype=np.float64)
    if motion.ndim != 3 or motion.shape[1:] != (4, 4) or motion.shape[0] < 1:
        raise InputError(f"part_motion must have shape (N+1, 4, 4), got {motion.shape}")
    for n, pose in enumerate(motion):
        check_pose(f"part_motion[{n}]", pose)
    return motion
