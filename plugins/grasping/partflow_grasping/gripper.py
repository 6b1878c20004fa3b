"""The two-finger gripper's boxes at a given opening, and the closing region between the fingers (numpy only).

Conventions (those of :class:`partflow.interfaces.GripperModel`): the canonical gripper frame approaches along +z and
closes along x; the model's boxes are drawn with the fingers at ``max_width``. A finger box whose centre has x > 0 is
on the +x finger and moves by ``-(max_width - width) / 2`` along x at opening ``width``; one with x < 0 moves by the
opposite amount; palm boxes do not move.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from partflow.errors import InputError
from partflow.interfaces import GripperModel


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
        return cls(float(model.max_width), float(model.finger_depth), fc, fh, side, pc, ph, pad_y, pad_z)

    @property
    def tip_z(self) -> float:
        """z of the fingertip plane in the canonical frame."""
        return self.pad_z[1]

    def finger_shift(self, width: float) -> np.ndarray:
        """x offset of every finger box at opening ``width`` relative to the model (drawn at ``max_width``)."""
        return -self.finger_side * (self.max_width - width) / 2

    def boxes(self, width: float) -> tuple[np.ndarray, np.ndarray]:
        """Centres (B, 3) and half extents (B, 3) of all collision boxes, fingers at ``width``, in the gripper frame."""
        fc = self.finger_centres.copy()
        fc[:, 0] += self.finger_shift(width)
        return np.vstack([fc, self.palm_centres]), np.vstack([self.finger_halves, self.palm_halves])

    def gap(self, width: float) -> tuple[float, float]:
        """x interval between the fingers' inner faces at opening ``width``."""
        shift = self.finger_shift(width)
        plus, minus = self.finger_side > 0, self.finger_side < 0
        lo = np.max(self.finger_centres[minus, 0] + self.finger_halves[minus, 0] + shift[minus])
        hi = np.min(self.finger_centres[plus, 0] - self.finger_halves[plus, 0] + shift[plus])
        return float(lo), float(hi)

    def inscribed_balls(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Balls inside the boxes (fingers at ``max_width``): centres (B, 3), radii (B,), finger side (B,; 0: palm).

        Each box gets balls of radius = its smallest half extent, spaced by that radius along its longer axes, so
        together they fill most of it. A ball centre of the +x (-x) finger moves like that finger with the opening.
        """
        centres, radii, sides = [], [], []
        boxes = [(c, h, s) for c, h, s in zip(self.finger_centres, self.finger_halves, self.finger_side)]
        boxes += [(c, h, 0.0) for c, h in zip(self.palm_centres, self.palm_halves)]
        for c, h, s in boxes:
            r = float(h.min())
            axes = [np.arange(-(hk - r), hk - r + 1e-12, r) if hk > r else np.zeros(1) for hk in h]
            grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
            centres.append(c + grid)
            radii.append(np.full(len(grid), r))
            sides.append(np.full(len(grid), s))
        return np.vstack(centres), np.concatenate(radii), np.concatenate(sides)

    @property
    def reach(self) -> float:
        """Radius around the gripper origin that contains every box at any opening."""
        centres, halves = self.boxes(self.max_width)
        return float(np.max(np.linalg.norm(centres, axis=1) + np.linalg.norm(halves, axis=1)))
