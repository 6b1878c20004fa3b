"""Parameters of the OMPL motion planner (a light module: no ompl import)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from partflow.params import SEED_MAX, check_fields, nonnegative, positive, ranged

MAX_TIME_S = 600.0
"""Longest planning or simplification time a config may ask for (a transit is one step of an episode)."""


@dataclass
class RRTConnectParams:
    """RRTConnect in joint space, then OMPL's path simplifier (shortcutting, B-spline smoothing, vertex collapsing)."""

    time_limit_s: float = positive(1.0, hi=MAX_TIME_S)
    """Wall time RRTConnect may search; no path by then is a TransitError."""
    range_rad: float = nonnegative(0.0)
    """Longest tree extension (joint-space Euclidean distance, radians); 0 lets OMPL choose (a fifth of the space's
    extent)."""
    check_resolution_rad: float = positive(0.02)
    """Motions are checked with the validity function at least every this much joint-space distance (radians). OMPL's
    default (1% of the space's extent) is ~0.13 rad for a 7-joint arm: ~10 cm at the hand, enough to pass through a thin
    obstacle."""
    simplify: bool = True
    """Shortcut and smooth the found path with OMPL's PathSimplifier (never kept when it would lengthen the path)."""
    simplify_time_s: float = nonnegative(0.2, hi=MAX_TIME_S)
    """Wall time after which the simplifier starts no new stage (vertex reduction, shortcutting, B-spline smoothing);
    a stage in progress finishes, so it may run over by one stage. 0 runs exactly one full pass."""
    interpolation_rad: float = nonnegative(0.05)
    """Consecutive returned waypoints are at most this far apart (joint-space Euclidean distance, radians); 0 returns
    the path's vertices only."""
    limit_tolerance_rad: float = nonnegative(1e-3)
    """A start or goal at most this far past a joint limit (simulators overshoot limits slightly) is moved onto the
    limit; further is an InvalidEndpointError."""
    seed: int = ranged(1, lo=1, hi=SEED_MAX)
    """OMPL's random seed, set before every plan, so a plan is reproducible (OMPL ignores 0)."""
    log_level: Literal["none", "error", "warn", "info", "debug"] = "warn"
    """OMPL's console messages at this level and above are printed (the level is process-wide in OMPL)."""

    def __post_init__(self) -> None:
        check_fields(self)
