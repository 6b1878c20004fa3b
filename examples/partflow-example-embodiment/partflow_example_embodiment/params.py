"""Parameters of the floating gripper."""

from __future__ import annotations

from dataclasses import dataclass

from partflow.params import check_fields, positive, ranged


@dataclass
class FloatingGripperParams:
    max_width: float = ranged(0.08, lo=0, lo_open=True, hi=0.5, hi_open=True)
    """Largest finger opening, metres."""
    workspace_min: tuple[float, float, float] = ranged((-1.0, -1.0, 0.0), lo=-100, hi=100)
    workspace_max: tuple[float, float, float] = ranged((1.0, 1.0, 1.5), lo=-100, hi=100)
    """The box (metres, in the robot's base frame: the mount pose in a scene, the world without one) the flange can
    reach."""
    tcp_offset: float = positive(0.10, hi=1.0)
    """Distance from the flange to the point between the fingertips, along the approach axis."""
    approach_distance_m: float = positive(0.06, hi=1.0)
    """Stand-off along the approach axis before moving in to grasp or touch."""
    home_position: tuple[float, float, float] = ranged((0.3, 0.0, 0.45), lo=-100, hi=100)
    """Where the flange waits after a reset (base frame), fingers pointing down."""
    grip_force_n: float = positive(40.0, hi=1000.0)
    """Force of each finger's position drive (what holds a part)."""
    drive_force_n: float = positive(300.0, hi=10000.0)
    """Strength of the constraint that moves the gripper to its commanded pose."""

    def __post_init__(self) -> None:
        check_fields(self)
        if len(self.workspace_min) != 3 or len(self.workspace_max) != 3:
            raise ValueError("workspace_min and workspace_max need 3 values (x, y, z)")
        if any(lo >= hi for lo, hi in zip(self.workspace_min, self.workspace_max)):
            raise ValueError("workspace_min must be below workspace_max on every axis")
