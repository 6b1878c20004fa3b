"""The scripted, robot-less motion of each task's part: the oracle future and the demonstrations.

The motion is kinematic (no simulator): from the current object state, the drawer slides out, the door swings, the
block is lifted, carried and lowered into the bowl, the cup is lifted, carried over the bowl and tilted. It knows
nothing of any robot."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from partflow_tabletop.objects import axis_angle_matrix
from partflow_tabletop.state import KinematicState, ObjectState

DRAWER_OUT = 0.9
"""The drawer ends out this fraction of its travel."""
DOOR_END = 1.25
"""The door ends at this angle (radians; 72 degrees, past the 60 the judge asks by default)."""
LIFT = 0.08
"""Clearance (m) above the bowl's rim while a part is carried."""
POUR_TILT = np.radians(115.0)
"""How far the cup is tilted over the bowl."""
POUR_HEIGHT = 0.10
"""Height (m) of the upright cup's bottom above the bowl's rim where the tilt starts (the hand holding the cup stays
well above the table while it turns)."""


def _segments(points: list[np.ndarray], weights: list[float] | None = None) -> Callable[[float], tuple[int, float]]:
    """s in [0, 1] -> (segment index, fraction within it), segments weighted by length (or ``weights``)."""
    lengths = np.array(weights if weights is not None else
                       [np.linalg.norm(b - a) for a, b in zip(points[:-1], points[1:], strict=True)], float)
    lengths = np.maximum(lengths, 1e-9)
    edges = np.concatenate([[0.0], np.cumsum(lengths) / lengths.sum()])

    def where(s: float) -> tuple[int, float]:
        k = int(np.clip(np.searchsorted(edges, s, side="right") - 1, 0, len(lengths) - 1))
        return k, float(np.clip((s - edges[k]) / (edges[k + 1] - edges[k]), 0.0, 1.0))
    return where


def _joint_motion(start: KinematicState, obj: str, joint: str, end: float) -> Callable[[float], KinematicState]:
    q0 = start.joint_position(obj, joint)
    end = max(end, q0)

    def at(s: float) -> KinematicState:
        out = KinematicState(start.layout, start.roots, start.joints)
        out.joints.setdefault(obj, {})[joint] = q0 + s * (end - q0)
        return out
    return at


def _carry(start: KinematicState, obj: str, goal_xyz: np.ndarray, rim_z: float) -> Callable[[float], KinematicState]:
    """Lift ``obj`` to ``rim_z + LIFT``, carry it level, lower it until its root is at ``goal_xyz``."""
    p0 = start.roots[obj]
    top = max(p0[2, 3], rim_z) + LIFT
    way = [p0[:3, 3], np.array([*p0[:2, 3], top]), np.array([*goal_xyz[:2], top]), np.asarray(goal_xyz, float)]
    where = _segments(way)

    def at(s: float) -> KinematicState:
        k, f = where(s)
        out = KinematicState(start.layout, start.roots, start.joints)
        out.roots[obj] = p0.copy()
        out.roots[obj][:3, 3] = way[k] + f * (way[k + 1] - way[k])
        return out
    return at


def _pour(start: KinematicState, bowl_pose: np.ndarray, rim_z: float, height: float) -> Callable[[float], KinematicState]:
    """Carry the cup upright until its mouth is over the bowl's centre, then tilt it about its mouth."""
    c0 = start.roots["cup"]
    mouth = np.array([*bowl_pose[:2, 3], rim_z + POUR_HEIGHT + height])
    direction = np.append(bowl_pose[:2, 3] - c0[:2, 3], 0.0)
    direction /= max(np.linalg.norm(direction), 1e-9)
    axis = np.cross([0.0, 0.0, 1.0], direction)
    top = max(c0[2, 3], rim_z) + LIFT
    way = [c0[:3, 3], np.array([*c0[:2, 3], top]), np.array([*mouth[:2], top]), mouth - [0.0, 0.0, height]]
    lengths = [float(np.linalg.norm(b - a)) for a, b in zip(way[:-1], way[1:], strict=True)] + [height * POUR_TILT]
    where = _segments(way + [way[-1]], lengths)

    def at(s: float) -> KinematicState:
        k, f = where(s)
        out = KinematicState(start.layout, start.roots, start.joints)
        cup = c0.copy()
        if k < 3:
            cup[:3, 3] = way[k] + f * (way[k + 1] - way[k])
        else:  # tilt about the mouth
            turn = np.eye(4)
            turn[:3, :3] = axis_angle_matrix(axis, f * POUR_TILT)
            turn[:3, 3] = mouth - turn[:3, :3] @ mouth
            cup[:3, 3] = way[3]
            cup = turn @ cup
        out.roots["cup"] = cup
        return out
    return at


def scripted_motion(state: ObjectState) -> Callable[[float], KinematicState]:
    """The task's part motion from ``state``: a function of progress s in [0, 1] (0 = ``state`` itself)."""
    start = KinematicState.of(state)
    layout = state.layout
    if layout.task == "open-drawer":
        return _joint_motion(start, "cabinet", "slide", DRAWER_OUT * layout.placed("cabinet").model.meta["travel"])
    if layout.task == "open-door":
        return _joint_motion(start, "cabinet", "hinge", DOOR_END)
    bowl = start.link_pose("bowl", "bowl")
    rim_z = float(bowl[2, 3] + layout.placed("bowl").model.meta["height"])
    if layout.task == "pick-place":
        return _carry(start, "block", bowl[:3, 3] + bowl[:3, 2] * 0.008, rim_z)
    if layout.task == "pour":
        return _pour(start, bowl, rim_z, layout.placed("cup").model.meta["height"])
    raise ValueError(f"no scripted motion for task {layout.task!r}")
