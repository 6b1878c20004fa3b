"""The part's geometry, its three scripted motions and the pose helpers they use (numpy only, no simulator).

Poses are 4x4 homogeneous world-from-body transforms ``X``. A motion is a family of world-frame displacements
``D(t)``, ``t`` in [0, 1], that act on the start pose from the left: ``X(t) = D(t) @ X_0``.

The part's body frame sits at the centre of its panel: +x along the panel's width, +z up, -y out of its front face
(the face with the handle, turned towards the cameras).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TASKS: tuple[str, ...] = ("hinge", "slide", "lift")
"""Task names of the suite, one per motion."""

TASK_SENTENCES: dict[str, str] = {
    "hinge": "open the door",
    "slide": "pull the drawer",
    "lift": "lift and turn the box",
}
"""The task sentence of each task."""

PANEL_HALF_EXTENTS = np.array([0.10, 0.015, 0.075])
"""Half extents of the part's panel in its body frame (a 20 x 3 x 15 cm box)."""

HINGE_ANGLE_DEG = 60.0
"""The door turns this far about the vertical axis through its left edge; its right (handle) edge swings forwards."""
SLIDE_DISTANCE_M = 0.15
"""The drawer front moves this far along its outward normal."""
LIFT_HEIGHT_M = 0.10
"""The box rises this far ..."""
LIFT_TURN_DEG = 45.0
"""... while it turns this far clockwise (seen from above) about the vertical axis through its centre."""


def translation(v: np.ndarray) -> np.ndarray:
    """4x4 translation by ``v``."""
    out = np.eye(4)
    out[:3, 3] = v
    return out


def rot_z(angle_rad: float) -> np.ndarray:
    """4x4 rotation by ``angle_rad`` about the world +z axis through the origin."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    out = np.eye(4)
    out[:2, :2] = [[c, -s], [s, c]]
    return out


def rotation_about_vertical(angle_rad: float, point: np.ndarray) -> np.ndarray:
    """4x4 rotation by ``angle_rad`` about the vertical line through ``point``."""
    return translation(point) @ rot_z(angle_rad) @ translation(-np.asarray(point, dtype=np.float64))


def pose_error(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Distance between the origins of poses ``a`` and ``b`` (metres) and the rotation angle of ``a^-1 b`` (degrees)."""
    dist = float(np.linalg.norm(a[:3, 3] - b[:3, 3]))
    r = a[:3, :3].T @ b[:3, :3]
    cos = np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0)
    return dist, float(np.degrees(np.arccos(cos)))


@dataclass(frozen=True)
class PartMotion:
    """The scripted motion of one task, anchored at the part's start pose ``start`` (4x4 world pose)."""

    task: str
    start: np.ndarray

    def __post_init__(self) -> None:
        if self.task not in TASKS:
            raise ValueError(f"unknown testscene task {self.task!r}; tasks are {', '.join(TASKS)}")

    def displacement(self, t: float) -> np.ndarray:
        """World-frame displacement ``D(t)`` from the start pose, for progress ``t`` in [0, 1]."""
        if not (np.isfinite(t) and 0.0 <= t <= 1.0):
            raise ValueError(f"motion progress must be in [0, 1], got {t!r}")
        rot = self.start[:3, :3]
        centre = self.start[:3, 3]
        if self.task == "hinge":
            # the hinge is the vertical line along the panel's left edge, on its back face
            hinge = self.start @ np.array([-PANEL_HALF_EXTENTS[0], PANEL_HALF_EXTENTS[1], 0.0, 1.0])
            return rotation_about_vertical(-np.deg2rad(HINGE_ANGLE_DEG) * t, hinge[:3])
        if self.task == "slide":
            outward = rot @ np.array([0.0, -1.0, 0.0])
            return translation(SLIDE_DISTANCE_M * t * outward)
        # lift
        turn = rotation_about_vertical(-np.deg2rad(LIFT_TURN_DEG) * t, centre)
        return translation(np.array([0.0, 0.0, LIFT_HEIGHT_M * t])) @ turn

    def pose(self, t: float) -> np.ndarray:
        """World pose of the part's body at progress ``t``: ``D(t) @ start``."""
        return self.displacement(t) @ self.start

    @property
    def final(self) -> np.ndarray:
        """World pose of the part's body at the end of the motion."""
        return self.pose(1.0)

    def displacements(self, num_frames: int, t0: float = 0.0) -> np.ndarray:
        """``(num_frames + 1, 4, 4)`` displacements from the pose at ``t0`` to the poses at ``num_frames + 1`` evenly
        spaced progress values from ``t0`` to 1 (the first one is the identity)."""
        ts = np.linspace(t0, 1.0, num_frames + 1)
        base_inv = np.linalg.inv(self.pose(t0))
        return np.stack([self.pose(float(t)) @ base_inv for t in ts])
