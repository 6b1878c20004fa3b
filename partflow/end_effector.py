"""End-effector facts an embodiment declares, and the grasp poses they allow.

A detector proposes one pose per grasp; an arm that cannot reach it may still realise the same grasp another way: a
parallel jaw is unchanged by a half turn about its approach axis and still holds the part a little shallower; a
fingertip contact may land a little off the face centre or come in tilted. How much of each is allowed is a fact
of the end effector, so it comes from the embodiment, never from the planner.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from partflow.errors import InputError
from partflow.types import Grasp


@dataclass(frozen=True)
class EndEffectorFacts:
    """What the planner and the execution policy need to know about an end effector.

    Angles are radians unless named ``_deg``; lengths metres."""

    approach_distance_m: float
    """Stand-off along the approach axis from which the end effector moves in to grasp or touch."""
    grasp_turns: tuple[float, ...] = (0.0,)
    """Turns about the approach axis that leave a closing grasp unchanged (a parallel jaw: 0 and pi)."""
    grasp_shallower_m: tuple[float, ...] = (0.0,)
    """How much shallower than the detector's pose a closing grasp may sit and still hold the part."""
    contact_turns: tuple[float, ...] = (0.0,)
    """Turns about the approach axis that leave a fingertip contact unchanged."""
    contact_offset_m: float = 0.0
    """How far from the chosen face point a contact may land (tried in four directions)."""
    contact_tilt_deg: float = 0.0
    """How far off the stroke a contact may come in (tried about the two axes across it); 0 tries no tilt."""

    def __post_init__(self) -> None:
        values = (self.approach_distance_m, self.contact_offset_m, self.contact_tilt_deg,
                  *self.grasp_turns, *self.grasp_shallower_m, *self.contact_turns)
        if not all(np.isfinite(v) for v in values):
            raise InputError("end-effector facts must be finite numbers")
        if self.approach_distance_m < 0 or self.contact_offset_m < 0 or not 0 <= self.contact_tilt_deg < 90:
            raise InputError("approach distance and contact offset must be >= 0 and the contact tilt in [0, 90) deg")
        if not self.grasp_turns or not self.grasp_shallower_m or not self.contact_turns:
            raise InputError("grasp_turns, grasp_shallower_m and contact_turns each need at least one value (0)")
        if any(d < 0 for d in self.grasp_shallower_m):
            raise InputError(f"grasp_shallower_m must be >= 0, got {self.grasp_shallower_m}")


def grasp_variants(grasp: Grasp, facts: EndEffectorFacts) -> list[np.ndarray]:
    """Poses that realise ``grasp`` for an end effector with ``facts``, best first (the detector's own pose first)."""
    if grasp.closes:
        offsets = [_shift(0, 0, -d) for d in facts.grasp_shallower_m]
        return [grasp.pose @ o @ _turn((0, 0, 1), a) for o in offsets for a in facts.grasp_turns]
    r = facts.contact_offset_m
    offsets = [_shift(0, 0, 0)]
    if r > 0:
        offsets += [_shift(r * np.cos(a), r * np.sin(a), 0) for a in np.arange(4) * np.pi / 2]
    poses = [grasp.pose @ o @ _turn((0, 0, 1), a) for o in offsets for a in facts.contact_turns]
    if facts.contact_tilt_deg > 0:  # a push that comes in off the stroke still presses along it
        tilt = np.deg2rad(facts.contact_tilt_deg)
        poses += [grasp.pose @ _turn(axis, tilt) for axis in ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0))]
    return poses


def _shift(x: float, y: float, z: float) -> np.ndarray:
    t = np.eye(4)
    t[:3, 3] = [x, y, z]
    return t


def _turn(axis: tuple[float, float, float], angle: float) -> np.ndarray:
    """A 4x4 rotation by ``angle`` about ``axis`` of the grasp's own frame."""
    t = np.eye(4)
    t[:3, :3] = Rotation.from_rotvec(np.asarray(axis, dtype=np.float64) * angle).as_matrix()
    return t
