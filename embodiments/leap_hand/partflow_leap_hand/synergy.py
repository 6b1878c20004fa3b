"""The pinch synergy: the LEAP hand used as a two-finger gripper, thumb pad against index pad (as the paper used it).

One number, the opening ``width`` (metres between the two pads along the closing axis), gives all 16 joint targets.
The table behind it is solved on the hand's kinematics (:func:`partflow_leap_hand.hand_model.body_poses`):

1. the *closed* posture: index (mcp, pip, dip) and thumb (cmc, axl, mcp, ipl) such that the two fingertips touch at a
   pinch point below the palm; the *closing axis* is the line from the thumb tip to the index tip there;
2. for each opening in :data:`TABLE_WIDTHS`, the posture whose two fingertip centres sit on that axis, opened by the
   width, the index taking :data:`INDEX_SHARE` of it and the thumb the rest (so the pads close along a line, as the
   grasp detector's two-finger model assumes);
3. each posture's *gap* is measured: the distance between the two tip meshes along the closing axis. ``joints(width)``
   interpolates the postures over the measured gaps, so a commanded width is the gap the model opens to.

The middle and ring fingers stay straight, level with the palm, well above the pinch (they are part of the palm for
the grasp detector); the index's sideways joint stays at 0. Everything here is deterministic and cached.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np
from scipy.optimize import least_squares

from partflow.errors import InputError
from partflow_leap_hand.hand_model import HandModel, body_poses, load

INDEX_JOINTS = ("if_mcp", "if_pip", "if_dip")
THUMB_JOINTS = ("th_cmc", "th_axl", "th_mcp", "th_ipl")
MOVING = INDEX_JOINTS + THUMB_JOINTS
INDEX_TIP, THUMB_TIP = ("if_ds", "if_tip"), ("th_ds", "th_tip")
"""(body, geom) of the two pads."""
PINCH_POINT = (0.0, 0.01, -0.10)
"""Where (palm frame, m) the closed pads should meet: below the palm (the palm faces -z), between thumb and index."""
INDEX_SHARE = 0.35
"""Share of the opening the index takes (the thumb, the longer and freer finger, takes the rest)."""
TABLE_WIDTHS = tuple(np.round(np.linspace(-0.03, 0.10, 27), 4))
"""Openings the table is solved at (m); the largest reachable one is the hand's ``max_width``. Below 0 the pads go on
along the same line past touching (a squeeze: the grip force comes from the drives' stiffness)."""
REACH_TOLERANCE_M = 1e-3
"""A table posture whose fingertips miss their targets by more than this ends the table (the fingers ran out of
range): the hand opens no wider than its last good entry."""


@dataclass(frozen=True)
class PinchTable:
    """Postures over measured gaps, and the closing axis and pad points they were measured with."""

    gaps: np.ndarray
    """(K,) measured pad gaps (m), increasing; negative ones overlap (the squeeze past touching)."""
    postures: np.ndarray
    """(K, 16) joint positions in :attr:`HandModel.joints` order."""
    axis: np.ndarray
    """Unit closing axis in the palm frame, from the thumb pad to the index pad."""
    joint_names: tuple[str, ...]

    @property
    def max_width(self) -> float:
        return float(self.gaps[-1])

    def joints(self, width: float) -> np.ndarray:
        """The 16 joint targets opening the pads to ``width`` (m): interpolated between the table's postures (a
        negative width squeezes past touching, down to :attr:`min_width`; beyond either end the end's posture)."""
        w = float(width)
        if not np.isfinite(w):
            raise InputError(f"a pinch width must be a finite number of metres, got {width!r}")
        return np.array([np.interp(w, self.gaps, self.postures[:, j]) for j in range(self.postures.shape[1])])

    @property
    def min_width(self) -> float:
        """The deepest squeeze in the table (negative: the pads' overlap along the closing axis)."""
        return float(self.gaps[0])

    def width_of(self, posture: np.ndarray, samples: int = 400) -> float:
        """The opening whose posture lies nearest ``posture`` (16 joints; least squares over the table's range): where
        the synergy takes over from a hand held in another posture (a preshape)."""
        widths = np.linspace(self.min_width, self.max_width, samples)
        postures = np.stack([self.joints(w) for w in widths])
        return float(widths[int(np.argmin(np.sum((postures - posture) ** 2, axis=1)))])

    def as_dict(self, width: float) -> dict[str, float]:
        """:meth:`joints` by joint name."""
        return dict(zip(self.joint_names, self.joints(width).tolist(), strict=True))


def pad_points(hand: HandModel, joints: dict[str, float]) -> tuple[np.ndarray, np.ndarray]:
    """Vertices of the index and thumb tip meshes in the palm frame, hand at ``joints``."""
    out = []
    for body, geom in (INDEX_TIP, THUMB_TIP):
        pose = body_poses(hand, joints, prefix=body[:2])[body]
        pts = tip_points(hand, body, geom)
        out.append(pts @ pose[:3, :3].T + pose[:3, 3])
    return out[0], out[1]


@cache
def tip_points(hand: HandModel, body: str, geom: str) -> np.ndarray:
    """A fingertip mesh's vertices in its body's frame."""
    return next(s for s in hand.body(body).shapes if s.name == geom).points()


def gap_along(index_pts: np.ndarray, thumb_pts: np.ndarray, axis: np.ndarray) -> float:
    """The pads' separation along ``axis`` (thumb -> index): negative when they overlap along it."""
    return float(np.min(index_pts @ axis) - np.max(thumb_pts @ axis))


def _centres(hand: HandModel, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    index_pts, thumb_pts = pad_points(hand, dict(zip(MOVING, x, strict=True)))
    return index_pts.mean(axis=0), thumb_pts.mean(axis=0), index_pts, thumb_pts


def _bounds(hand: HandModel) -> tuple[np.ndarray, np.ndarray]:
    limits = {b.joint: b.limits for b in hand.bodies if b.joint}
    return np.array([limits[j][0] for j in MOVING]), np.array([limits[j][1] for j in MOVING])


def _closed(hand: HandModel) -> np.ndarray:
    """Index and thumb joints whose tips touch (gap 0 along their centre line) around :data:`PINCH_POINT`."""
    lo, hi = _bounds(hand)
    target = np.asarray(PINCH_POINT)

    def residual(x: np.ndarray) -> np.ndarray:
        ci, ct, ip, tp = _centres(hand, x)
        axis = (ci - ct) / max(np.linalg.norm(ci - ct), 1e-9)
        # touching, across the approach (the palm normal is the palm frame's z) and in the plane the index curls
        # in (its sideways joint stays at 0: the palm frame's x-z plane), near the pinch point
        return np.concatenate([[10.0 * gap_along(ip, tp, axis), axis[1], axis[2]], 0.3 * ((ci + ct) / 2 - target),
                               1e-3 * (x - (lo + hi) / 2)])

    x0 = np.array([1.0, 0.8, 0.4, 1.4, 0.3, 0.4, 0.2])
    return least_squares(residual, x0, bounds=(lo, hi), xtol=1e-12, ftol=1e-12).x


def _open_to(hand: HandModel, start: np.ndarray, index_target: np.ndarray, thumb_target: np.ndarray,
             reference: np.ndarray) -> tuple[np.ndarray, float]:
    """Joints putting the two tip centres on their targets (from ``start``), and the worse miss (m)."""
    lo, hi = _bounds(hand)

    def residual(x: np.ndarray) -> np.ndarray:
        ci, ct, _, _ = _centres(hand, x)
        return np.concatenate([ci - index_target, ct - thumb_target, 1e-3 * (x - reference)])

    x = least_squares(residual, np.clip(start, lo, hi), bounds=(lo, hi), xtol=1e-12, ftol=1e-12).x
    ci, ct, _, _ = _centres(hand, x)
    return x, float(max(np.linalg.norm(ci - index_target), np.linalg.norm(ct - thumb_target)))


@cache
def table() -> PinchTable:
    """The pinch table of the installed LEAP hand model (solved once per process, ~1 s)."""
    hand = load()
    closed = _closed(hand)
    ci0, ct0, _, _ = _centres(hand, closed)
    axis = (ci0 - ct0) / np.linalg.norm(ci0 - ct0)
    rows: dict[float, np.ndarray] = {0.0: closed}
    for sign in (1.0, -1.0):  # open from the closed posture, then squeeze from it, each warm-started on the last
        x = closed
        for w in sorted((w for w in TABLE_WIDTHS if sign * w > 0), key=abs):
            x, miss = _open_to(hand, x, ci0 + axis * w * INDEX_SHARE, ct0 - axis * w * (1 - INDEX_SHARE), closed)
            if miss > REACH_TOLERANCE_M:
                break
            rows[w] = x
    postures, gaps = [], []
    for w in sorted(rows):
        _, _, ip, tp = _centres(hand, rows[w])
        q = dict(zip(MOVING, rows[w], strict=True))
        gaps.append(gap_along(ip, tp, axis))
        postures.append([q.get(j, 0.0) for j in hand.joints])
    gaps_arr = np.asarray(gaps)
    if len(gaps_arr) < 3 or np.any(np.diff(gaps_arr) <= 0):
        raise RuntimeError(f"the LEAP pinch table is not monotone in its gaps: {np.round(gaps_arr, 4).tolist()}")
    return PinchTable(gaps_arr, np.asarray(postures), axis, hand.joints)
