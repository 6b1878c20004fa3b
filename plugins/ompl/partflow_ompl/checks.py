"""Input checks of a transit request: shapes, finiteness, limits, valid endpoints (numpy only)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from partflow.errors import InputError
from partflow_ompl.errors import Endpoint, InvalidEndpointError


@dataclass(frozen=True)
class TransitRequest:
    """A checked transit: 1-D float arrays of one length, ``lower < upper``, endpoints inside the limits and valid."""

    start: np.ndarray
    goal: np.ndarray
    lower: np.ndarray
    upper: np.ndarray

    @property
    def dof(self) -> int:
        """Number of joints."""
        return len(self.start)


def _vector(name: str, value: object, dof: int | None) -> np.ndarray:
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be a 1-D array of joint values, got {type(value).__name__}: {exc}") from exc
    if array.ndim != 1 or len(array) == 0:
        raise InputError(f"{name} must be a non-empty 1-D array of joint values, got shape {array.shape}")
    if dof is not None and len(array) != dof:
        raise InputError(f"{name} has {len(array)} joint values, the start has {dof}")
    if not np.all(np.isfinite(array)):
        raise InputError(f"{name} must be finite, got {array.tolist()}")
    return array.copy()


def _inside(which: Endpoint, q: np.ndarray, lower: np.ndarray, upper: np.ndarray, tolerance: float) -> np.ndarray:
    """``q`` moved onto the limits it passes by at most ``tolerance``; an InvalidEndpointError beyond that."""
    excess = np.maximum(lower - q, q - upper)
    worst = int(np.argmax(excess))
    if excess[worst] > tolerance:
        raise InvalidEndpointError(
            which, f"is outside the joint limits: joint {worst} = {q[worst]:.4f} rad, limits [{lower[worst]:.4f}, "
                   f"{upper[worst]:.4f}] (tolerance {tolerance:g} rad)")
    return np.clip(q, lower, upper)


def check_request(start: object, goal: object, lower: object, upper: object, is_valid: Callable[[np.ndarray], bool],
                  tolerance: float) -> TransitRequest:
    """The checked request. InputError for malformed arrays or limits; InvalidEndpointError (a planning outcome) when
    the start or goal is outside the limits by more than ``tolerance`` or fails ``is_valid``."""
    if not callable(is_valid):
        raise InputError(f"is_valid must be a callable joints -> bool, got {type(is_valid).__name__}")
    q0 = _vector("start", start, None)
    q1 = _vector("goal", goal, len(q0))
    lo = _vector("lower", lower, len(q0))
    hi = _vector("upper", upper, len(q0))
    if np.any(lo >= hi):
        bad = int(np.argmax(lo >= hi))
        raise InputError(f"lower must be below upper for every joint: joint {bad} has [{lo[bad]}, {hi[bad]}]")
    q0 = _inside("start", q0, lo, hi, tolerance)
    q1 = _inside("goal", q1, lo, hi, tolerance)
    for which, q in (("start", q0), ("goal", q1)):
        if not is_valid(q.copy()):
            raise InvalidEndpointError(which, f"collides (the validity check refuses it): {np.round(q, 4).tolist()}")
    return TransitRequest(q0, q1, lo, hi)
