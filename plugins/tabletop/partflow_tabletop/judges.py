"""Success from object state, computed the same way in every simulator (through :class:`ObjectState`)."""

from __future__ import annotations

import numpy as np

from partflow_tabletop.params import TabletopParams
from partflow_tabletop.state import ObjectState

UPRIGHT_COS = np.cos(np.radians(25.0))
"""A bowl counts as upright when its axis is within 25 degrees of world up."""


def tilt_deg(pose: np.ndarray) -> float:
    """Angle (degrees) between a frame's z axis and world up."""
    return float(np.degrees(np.arccos(np.clip(pose[2, 2], -1.0, 1.0))))


def in_bowl(state: ObjectState, point: np.ndarray, bowl: str = "bowl", margin: float = 0.0) -> bool:
    """Whether world ``point`` is inside the upright bowl: within its inner radius (less ``margin``), between its
    bottom and its rim."""
    b = state.link_pose(bowl, bowl)
    meta = state.layout.placed(bowl).model.meta
    local = np.linalg.inv(b) @ np.append(point, 1.0)
    upright = b[2, 2] >= UPRIGHT_COS
    return bool(upright and np.hypot(local[0], local[1]) < meta["radius"] - margin and 0.0 < local[2] < meta["height"])


def over_bowl(state: ObjectState, point: np.ndarray, bowl: str = "bowl") -> bool:
    """Whether world ``point`` is above the bowl's opening (within its inner radius, above its bottom)."""
    b = state.link_pose(bowl, bowl)
    local = np.linalg.inv(b) @ np.append(point, 1.0)
    return bool(np.hypot(local[0], local[1]) < state.layout.placed(bowl).model.meta["radius"] and local[2] > 0.0)


def success(state: ObjectState, params: TabletopParams) -> bool:
    """Whether the layout's task is done in ``state``."""
    layout = state.layout
    if layout.task == "open-drawer":
        travel = layout.placed("cabinet").model.meta["travel"]
        return state.joint_position("cabinet", "slide") >= params.drawer_fraction * travel
    if layout.task == "open-door":
        return state.joint_position("cabinet", "hinge") >= np.radians(params.door_angle_deg)
    if layout.task == "pick-place":
        half = layout.placed("block").model.meta["half"]
        centre = state.link_pose("block", "block") @ np.array([0.0, 0.0, half, 1.0])
        return in_bowl(state, centre[:3], margin=0.5 * half)
    if layout.task == "pour":
        cup = state.link_pose("cup", "cup")
        mouth = cup @ np.array([0.0, 0.0, layout.placed("cup").model.meta["height"], 1.0])
        return tilt_deg(cup) >= params.pour_angle_deg and over_bowl(state, mouth[:3])
    raise ValueError(f"no judge for task {layout.task!r}")
