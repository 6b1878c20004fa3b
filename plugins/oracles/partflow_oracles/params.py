"""Parameters of the oracle backends."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal


@dataclass
class OracleRolloutParams:
    """Ground-truth future frames from the suite's scripted expert, run in a copy of the simulator, robot hidden."""

    num_frames: int = 16
    """Future frames N (the video has N+1 frames with the current one)."""
    spacing: Literal["motion", "uniform"] = "motion"
    """'motion': from the first step the part moves to the expert's success; 'uniform': over the whole rollout."""

    def __post_init__(self) -> None:
        if not 1 <= self.num_frames <= 128:
            raise ValueError(f"num_frames must be between 1 and 128, got {self.num_frames}")


@dataclass
class OracleTrackerParams:
    """Ground-truth tracks: each query pixel's 3D point carried with the part's body."""

    occlusion_tolerance_m: float = 0.01
    """A projected point is visible when the rendered depth there is within this of its own depth."""

    def __post_init__(self) -> None:
        if self.occlusion_tolerance_m <= 0:
            raise ValueError(f"occlusion_tolerance_m must be positive, got {self.occlusion_tolerance_m}")
