"""Parameters of the floating gripper."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class FloatingGripperParams:
    max_width: float = 0.08
    """Largest finger opening, metres."""
    workspace_min: tuple[float, float, float] = (-1.0, -1.0, 0.0)
    workspace_max: tuple[float, float, float] = (1.0, 1.0, 1.5)
    """The box (world frame, metres) the flange can reach."""
    tcp_offset: float = 0.10
    """Distance from the flange to the point between the fingertips, along the approach axis."""

    def __post_init__(self) -> None:
        if not 0 < self.max_width < 0.5:
            raise ValueError(f"max_width must be in (0, 0.5) m, got {self.max_width}")
        if len(self.workspace_min) != 3 or len(self.workspace_max) != 3:
            raise ValueError("workspace_min and workspace_max need 3 values (x, y, z)")
        if any(lo >= hi for lo, hi in zip(self.workspace_min, self.workspace_max)):
            raise ValueError("workspace_min must be below workspace_max on every axis")
