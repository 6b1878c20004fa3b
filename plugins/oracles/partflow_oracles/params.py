"""Parameters of the oracle backends."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from partflow.params import check_fields, count, positive


@dataclass
class OracleRolloutParams:
    """Ground-truth future frames from the suite's scripted expert, run in a copy of the simulator, robot hidden."""

    num_frames: int = count(16, hi=128)
    """Future frames N (the video has N+1 frames with the current one)."""
    spacing: Literal["motion", "uniform"] = "motion"
    """'motion': from the first step the part moves to the expert's success; 'uniform': over the whole rollout."""

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass
class OracleTrackerParams:
    """Ground-truth tracks: each query pixel's 3D point carried with the part's body."""

    occlusion_tolerance_m: float = positive(0.01)
    """A projected point is visible when the rendered depth there is within this of its own depth."""

    def __post_init__(self) -> None:
        check_fields(self)
