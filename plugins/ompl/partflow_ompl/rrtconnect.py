"""The ``ompl-rrtconnect`` motion planner: RRTConnect in joint space, then OMPL's path simplifier.

Validity is the callable the core passes (the host's collision query, e.g. ``RobotDriver.collision_free``); motions are
checked with it every ``check_resolution_rad``. ``ompl`` is imported on the first plan, not with this module.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from partflow.interfaces import JointPath, MotionPlanner
from partflow_ompl.checks import TransitRequest, check_request
from partflow_ompl.errors import TransitError
from partflow_ompl.params import RRTConnectParams

Validity = Callable[[np.ndarray], bool]


class RRTConnectPlanner(MotionPlanner):
    """Collision-free joint-space transits with OMPL's RRTConnect (seeded), shortcut and smoothed."""

    params: RRTConnectParams

    def __init__(self, params: RRTConnectParams | None = None) -> None:
        super().__init__(params or RRTConnectParams())

    def plan_path(self, start: np.ndarray, goal: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                  is_valid: Validity) -> JointPath:
        """A path from ``start`` to ``goal`` whose states and motions (checked every ``check_resolution_rad``) pass
        ``is_valid``. InputError for malformed input; InvalidEndpointError when the start or goal is outside the limits
        or collides; TransitError when RRTConnect finds no path within ``time_limit_s``. ``planning_s`` covers it all."""
        t0 = time.perf_counter()
        request = check_request(start, goal, lower, upper, is_valid, self.params.limit_tolerance_rad)
        vertices, raw_count = _plan(request, is_valid, self.params)
        waypoints = interpolate(vertices, self.params.interpolation_rad)
        return JointPath(waypoints, time.perf_counter() - t0, raw_count)


def path_length(waypoints: np.ndarray) -> float:
    """Joint-space Euclidean length of a polyline of joint vectors."""
    return float(np.sum(np.linalg.norm(np.diff(waypoints, axis=0), axis=1)))


def interpolate(vertices: np.ndarray, resolution: float) -> np.ndarray:
    """The polyline with states inserted along each segment so consecutive ones are at most ``resolution`` apart
    (0: the vertices unchanged). The vertices are kept exactly."""
    if resolution <= 0 or len(vertices) < 2:
        return vertices.copy()
    out = [vertices[:1]]
    for a, b in zip(vertices[:-1], vertices[1:], strict=True):
        n = max(1, int(np.ceil(np.linalg.norm(b - a) / resolution)))
        out.append(a + (b - a) * (np.arange(1, n)[:, None] / n))
        out.append(b[None])
    return np.concatenate(out)


def _plan(request: TransitRequest, is_valid: Validity, p: RRTConnectParams) -> tuple[np.ndarray, int]:
    """The path's vertices (simplified when that keeps it valid and no longer) and the raw path's state count."""
    from ompl import base as ob
    from ompl import geometric as og

    _seed(p)
    space = ob.RealVectorStateSpace(request.dof)
    bounds = ob.RealVectorBounds(request.dof)
    for i in range(request.dof):
        bounds.setLow(i, float(request.lower[i]))
        bounds.setHigh(i, float(request.upper[i]))
    space.setBounds(bounds)
    setup = og.SimpleSetup(space)
    dof = request.dof
    setup.setStateValidityChecker(lambda state: bool(is_valid(_joints(state, dof))))
    info = setup.getSpaceInformation()
    info.setStateValidityCheckingResolution(min(1.0, p.check_resolution_rad / space.getMaximumExtent()))
    planner = og.RRTConnect(info)
    if p.range_rad > 0:
        planner.setRange(p.range_rad)
    setup.setPlanner(planner)
    setup.setStartAndGoalStates(_state(space, request.start), _state(space, request.goal))
    status = setup.solve(p.time_limit_s)
    if not setup.haveExactSolutionPath():
        raise TransitError(f"RRTConnect found no collision-free path within {p.time_limit_s:g} s ({status}; "
                           f"{dof} joints, motions checked every {p.check_resolution_rad:g} rad)")
    path = setup.getSolutionPath()
    raw = _matrix(path, dof)
    if not p.simplify:
        return raw, len(raw)
    return _simplified(og.PathSimplifier(info), path, raw, p.simplify_time_s), len(raw)


def _simplified(simplifier: Any, path: Any, raw: np.ndarray, max_time_s: float) -> np.ndarray:
    """OMPL's simplification of ``path`` (in place), kept only when every state and motion still checks valid and it
    is no longer than ``raw``; ``raw`` otherwise. OMPL starts no new stage (vertex reduction, shortcutting, B-spline
    smoothing) after ``max_time_s``, though one in progress finishes; 0 runs one full pass."""
    simplifier.simplify(path, max_time_s, max_time_s == 0)
    if not path.check():
        return raw
    simple = _matrix(path, raw.shape[1])
    return simple if path_length(simple) <= path_length(raw) else raw


def _seed(p: RRTConnectParams) -> None:
    """Seed OMPL's RNG (silently: OMPL logs an error when seeding after the first plan, though seeding still makes
    the following plans reproducible) and set OMPL's log level."""
    from ompl import util as ou

    ou.setLogLevel(ou.LOG_NONE)
    ou.RNG.setSeed(p.seed)
    ou.setLogLevel(getattr(ou, f"LOG_{p.log_level.upper()}"))


def _state(space: Any, q: np.ndarray) -> Any:
    state = space.allocState()
    for i, v in enumerate(q):
        state[i] = float(v)  # copyFromReals segfaults in these bindings
    return state


def _joints(state: Any, dof: int) -> np.ndarray:
    return np.array([state[i] for i in range(dof)])


def _matrix(path: Any, dof: int) -> np.ndarray:
    return np.array([_joints(s, dof) for s in path.getStates()])
