"""The two-finger gripper's boxes at a given opening, and the closing region between the fingers (numpy only).

Conventions (those of :class:`partflow.interfaces.GripperModel`): the canonical gripper frame approaches along +z and
closes along x; the model's boxes are drawn with the fingers at ``max_width``. A finger box whose centre has x > 0 is
on the +x finger and moves by ``-(max_width - width) * finger_travel[1]`` along x at opening ``width``; one with x < 0
moves by ``+(max_width - width) * finger_travel[0]`` (a parallel jaw: half each; a thumb against fixed fingers:
``(1, 0)``); palm boxes do not move.

Collision checks use the boxes shrunk by the model's ``compliance_m`` on every side (fingers only: a soft finger may
press that far into the scene; the palm is rigid), so a finger collides only where it would penetrate deeper.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from partflow.errors import InputError
from partflow.interfaces import GripperModel

MIN_BALL_RADIUS = 5e-4
"""Boxes thinner than twice this get no inscribed balls (their count grows with the inverse square of the radius)."""


def _boxes(name: str, boxes: tuple) -> tuple[np.ndarray, np.ndarray]:
    try:
        arr = np.asarray(boxes, dtype=np.float64).reshape(-1, 2, 3)
    except (TypeError, ValueError) as exc:
        raise InputError(f"gripper {name} must be ((cx, cy, cz), (hx, hy, hz)) pairs: {exc}") from exc
    if not np.all(np.isfinite(arr)):
        raise InputError(f"gripper {name} contain NaN or infinite values")
    if np.any(arr[:, 1] <= 0):
        raise InputError(f"gripper {name} half extents must be positive, got {arr[:, 1].tolist()}")
    return arr[:, 0].copy(), arr[:, 1].copy()


@dataclass(frozen=True)
class GripperGeometry:
    """A validated :class:`GripperModel` as arrays, with the closing region the fingers sweep."""

    max_width: float
    finger_depth: float
    finger_centres: np.ndarray
    finger_halves: np.ndarray
    finger_side: np.ndarray
    """+1 for boxes of the +x finger, -1 for the -x finger."""
    finger_share: np.ndarray
    """Per finger box, the share of the closing its finger moves (``finger_travel`` of its side)."""
    compliance: float
    """How far a finger may press into the scene before it counts as colliding (``compliance_m``)."""
    palm_centres: np.ndarray
    palm_halves: np.ndarray
    pad_y: tuple[float, float]
    """y range covered by the fingers (the closing region's width across the closing axis)."""
    pad_z: tuple[float, float]
    """z range covered by the fingers; ``pad_z[1]`` is the fingertip plane."""

    @classmethod
    def from_model(cls, model: GripperModel) -> GripperGeometry:
        """Check ``model`` and turn it into arrays; a malformed model is an :class:`InputError`."""
        if not isinstance(model, GripperModel):
            raise InputError(f"gripper must be a partflow.interfaces.GripperModel, got {type(model).__name__}")
        if not np.isfinite(model.max_width) or model.max_width <= 0:
            raise InputError(f"gripper max_width must be a positive number of metres, got {model.max_width}")
        if not np.isfinite(model.finger_depth) or model.finger_depth <= 0:
            raise InputError(f"gripper finger_depth must be a positive number of metres, got {model.finger_depth}")
        if not model.finger_boxes:
            raise InputError("gripper has no finger_boxes")
        fc, fh = _boxes("finger_boxes", model.finger_boxes)
        side = np.sign(fc[:, 0])
        if np.any(side == 0):
            raise InputError("a gripper finger box is centred on x = 0; finger boxes must lie on the +x or -x side")
        if not (np.any(side > 0) and np.any(side < 0)):
            raise InputError("gripper finger_boxes must include boxes on both sides (x > 0 and x < 0)")
        if model.palm_boxes:
            pc, ph = _boxes("palm_boxes", model.palm_boxes)
        else:
            pc, ph = np.zeros((0, 3)), np.zeros((0, 3))
        pad_y = (float(np.min(fc[:, 1] - fh[:, 1])), float(np.max(fc[:, 1] + fh[:, 1])))
        pad_z = (float(np.min(fc[:, 2] - fh[:, 2])), float(np.max(fc[:, 2] + fh[:, 2])))
        minus_share, plus_share = (float(t) for t in model.finger_travel)
        share = np.where(side > 0, plus_share, minus_share)
        return cls(float(model.max_width), float(model.finger_depth), fc, fh, side, share, float(model.compliance_m),
                   pc, ph, pad_y, pad_z)

    @property
    def tip_z(self) -> float:
        """z of the fingertip plane in the canonical frame."""
        return self.pad_z[1]

    def finger_shift(self, width: float) -> np.ndarray:
        """x offset of every finger box at opening ``width`` relative to the model (drawn at ``max_width``)."""
        return -self.finger_side * self.finger_share * (self.max_width - width)

    @property
    def collision_finger_halves(self) -> np.ndarray:
        """Finger half extents less the compliance margin (a sliver where a finger is thinner than twice it)."""
        return np.maximum(self.finger_halves - self.compliance, 1e-6)

    def boxes(self, width: float) -> tuple[np.ndarray, np.ndarray]:
        """Centres (B, 3) and half extents (B, 3) of all boxes, fingers at ``width``, in the gripper frame."""
        fc = self.finger_centres.copy()
        fc[:, 0] += self.finger_shift(width)
        return np.vstack([fc, self.palm_centres]), np.vstack([self.finger_halves, self.palm_halves])

    def collision_boxes(self, width: float) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`boxes` with the finger boxes shrunk by the compliance margin: what the collision checks test."""
        centres, _ = self.boxes(width)
        return centres, np.vstack([self.collision_finger_halves, self.palm_halves])

    def gap(self, width: float) -> tuple[float, float]:
        """x interval between the fingers' inner faces at opening ``width``."""
        shift = self.finger_shift(width)
        plus, minus = self.finger_side > 0, self.finger_side < 0
        lo = np.max(self.finger_centres[minus, 0] + self.finger_halves[minus, 0] + shift[minus])
        hi = np.min(self.finger_centres[plus, 0] - self.finger_halves[plus, 0] + shift[plus])
        return float(lo), float(hi)

    def gap_centre(self, width: float) -> float:
        """x of the middle between the fingers' inner faces at opening ``width``: where a grasp of that width puts
        the part (it moves with the opening when the fingers close unequally)."""
        lo, hi = self.gap(width)
        return 0.5 * (lo + hi)

    def inscribed_balls(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Balls inside the collision boxes (fingers at ``max_width``): centres (B, 3), radii (B,) and the x shift per
        metre of closing (B,; ``-side * share``, 0 for the palm).

        Each box gets balls of radius = its smallest half extent, spaced by that radius along its longer axes, so
        together they fill most of it; a box thinner than ``2 * MIN_BALL_RADIUS`` (a compliant finger's sliver) gets
        none. A ball centre of a finger moves like that finger with the opening.
        """
        centres, radii, sides = [], [], []
        moves = -self.finger_side * self.finger_share
        boxes = [(c, h, s) for c, h, s in zip(self.finger_centres, self.collision_finger_halves, moves)]
        boxes += [(c, h, 0.0) for c, h in zip(self.palm_centres, self.palm_halves)]
        for c, h, s in boxes:
            r = float(h.min())
            if r < MIN_BALL_RADIUS:
                continue
            axes = [np.arange(-(hk - r), hk - r + 1e-12, r) if hk > r else np.zeros(1) for hk in h]
            grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
            centres.append(c + grid)
            radii.append(np.full(len(grid), r))
            sides.append(np.full(len(grid), s))
        if not centres:
            return np.zeros((0, 3)), np.zeros(0), np.zeros(0)
        return np.vstack(centres), np.concatenate(radii), np.concatenate(sides)

    @property
    def reach(self) -> float:
        """Radius around the gripper origin that contains every box at any opening."""
        centres, halves = self.boxes(self.max_width)
        return float(np.max(np.linalg.norm(centres, axis=1) + np.linalg.norm(halves, axis=1)))
