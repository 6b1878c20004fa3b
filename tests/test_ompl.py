"""The OMPL motion planner (partflow-ompl, ``ompl-rrtconnect``) on synthetic joint spaces with walls.

The planner's validity function refuses states within ``MARGIN`` of an axis-aligned wall (a box inflated by the margin,
as a collision query with a safety distance would); the returned paths are checked against the wall itself, densely
(every ``DENSE`` rad). Because the planner checks motions at least every ``check_resolution_rad`` = 2 x MARGIN, any
segment that entered the true wall would have put a checked state inside the inflated one, so the dense check can only
fail if the planner's motion checking is wrong.
"""

from __future__ import annotations

import json
import time

import numpy as np
import partflow_ompl  # noqa: F401
import pytest
from partflow_ompl.errors import InvalidEndpointError, TransitError
from partflow_ompl.rrtconnect import interpolate, path_length

from partflow import cli
from partflow.errors import ConfigError, InputError, PlanningError

MARGIN = 0.02
DENSE = 0.001


class Wall:
    """Joint-space box obstacles ``lo <= q <= hi``; ``valid`` refuses them inflated by ``margin`` and counts calls."""

    def __init__(self, boxes: list[tuple[np.ndarray, np.ndarray]], margin: float = MARGIN) -> None:
        self.boxes = boxes
        self.margin = margin
        self.calls = 0

    def inside(self, q: np.ndarray, margin: float = 0.0) -> bool:
        return any(bool(np.all(q >= lo - margin) and np.all(q <= hi + margin)) for lo, hi in self.boxes)

    def valid(self, q: np.ndarray) -> np.bool_:
        self.calls += 1
        return np.bool_(not self.inside(q, self.margin))  # a numpy bool, as a host's query may return

    def path_clear(self, waypoints: np.ndarray) -> bool:
        return not any(self.inside(q) for q in interpolate(waypoints, DENSE))


def _wall_2d() -> tuple[Wall, np.ndarray, np.ndarray]:
    """A wall across x = 0 from y = -1 to y = 0.6 (a gap above it) between (-0.5, 0) and (0.5, 0)."""
    return Wall([(np.array([-0.05, -1.0]), np.array([0.05, 0.6]))]), np.array([-0.5, 0.0]), np.array([0.5, 0.0])


def _wall_7d() -> tuple[Wall, np.ndarray, np.ndarray]:
    """A slab across joint 0 = 0 wherever joint 1 < 1.5 (over all other joints) between q0 = -1 and q0 = +1."""
    lo = np.array([-0.1, -np.pi, *[-np.pi] * 5])
    hi = np.array([0.1, 1.5, *[np.pi] * 5])
    start = np.array([-1.0, 0.0, 0.3, -0.5, 0.2, 0.4, -0.3])
    goal = np.array([1.0, 0.0, -0.3, 0.5, -0.2, 0.1, 0.3])
    return Wall([(lo, hi)]), start, goal


WORLDS = {"2d": _wall_2d, "7d": _wall_7d}


def _limits(dof: int) -> tuple[np.ndarray, np.ndarray]:
    return np.full(dof, -np.pi), np.full(dof, np.pi)


@pytest.fixture(scope="module")
def planner_spec(registry):
    return registry.get("motion_planner", "ompl-rrtconnect")


def _planner(spec, **params):
    return spec.build({"check_resolution_rad": 2 * MARGIN, "time_limit_s": 5.0, **params})


@pytest.mark.parametrize("world", sorted(WORLDS))
def test_a_blocked_straight_move_becomes_a_clear_path_from_start_to_goal(planner_spec, world):
    wall, start, goal = WORLDS[world]()
    assert not wall.path_clear(np.stack([start, goal]))  # the straight segment crosses the wall
    path = _planner(planner_spec).plan_path(start, goal, *_limits(len(start)), wall.valid)
    assert path.waypoints.shape[1] == len(start) and len(path.waypoints) >= 3
    np.testing.assert_array_equal(path.waypoints[0], start)
    np.testing.assert_array_equal(path.waypoints[-1], goal)
    assert wall.path_clear(path.waypoints)
    assert np.max(np.linalg.norm(np.diff(path.waypoints, axis=0), axis=1)) <= 0.05 + 1e-9  # interpolation_rad
    assert 0 < path.planning_s < 5.0 and path.raw_waypoints >= 2
    assert wall.calls > 0


@pytest.mark.parametrize("world", sorted(WORLDS))
def test_simplification_keeps_the_path_clear_and_never_lengthens_it(planner_spec, world):
    wall, start, goal = WORLDS[world]()
    limits = _limits(len(start))
    raw = _planner(planner_spec, simplify=False, interpolation_rad=0.0).plan_path(start, goal, *limits, wall.valid)
    simple = _planner(planner_spec, interpolation_rad=0.0).plan_path(start, goal, *limits, wall.valid)
    assert raw.raw_waypoints == simple.raw_waypoints  # same seed: the same RRTConnect path before simplification
    assert len(raw.waypoints) == raw.raw_waypoints
    assert wall.path_clear(simple.waypoints)
    assert path_length(simple.waypoints) <= path_length(raw.waypoints) + 1e-12
    assert path_length(simple.waypoints) < path_length(raw.waypoints) or len(raw.waypoints) == 3


def test_one_seed_gives_one_path(planner_spec):
    wall, start, goal = _wall_7d()
    limits = _limits(7)
    first = _planner(planner_spec, seed=7).plan_path(start, goal, *limits, wall.valid)
    again = _planner(planner_spec, seed=7).plan_path(start, goal, *limits, wall.valid)
    np.testing.assert_array_equal(first.waypoints, again.waypoints)


@pytest.mark.parametrize("which", ["start", "goal"])
def test_an_endpoint_inside_an_obstacle_is_named(planner_spec, which):
    wall, start, goal = _wall_2d()
    inside = np.array([0.0, 0.0])
    ends = (inside, goal) if which == "start" else (start, inside)
    with pytest.raises(InvalidEndpointError, match=f"the {which} collides") as info:
        _planner(planner_spec).plan_path(*ends, *_limits(2), wall.valid)
    assert info.value.which == which and isinstance(info.value, PlanningError)


def test_an_endpoint_past_a_limit_is_named_and_a_tiny_overshoot_is_clamped(planner_spec):
    wall, start, goal = _wall_2d()
    lower, upper = np.array([-0.6, -1.0]), np.array([0.6, 1.0])
    with pytest.raises(InvalidEndpointError, match=r"the goal is outside the joint limits: joint 0 = 0.7000") as info:
        _planner(planner_spec).plan_path(start, np.array([0.7, 0.0]), lower, upper, wall.valid)
    assert info.value.which == "goal"
    path = _planner(planner_spec).plan_path(np.array([-0.6005, 0.0]), goal, lower, upper, wall.valid)
    np.testing.assert_array_equal(path.waypoints[0], [-0.6, 0.0])
    assert np.all(path.waypoints >= lower) and np.all(path.waypoints <= upper)


def test_an_enclosed_goal_ends_with_the_named_error_within_the_time_limit(planner_spec):
    ring = 0.05
    boxes = [(np.array([0.3, -0.2]), np.array([0.7, -0.2 + ring])), (np.array([0.3, 0.2 - ring]), np.array([0.7, 0.2])),
             (np.array([0.3, -0.2]), np.array([0.3 + ring, 0.2])), (np.array([0.7 - ring, -0.2]), np.array([0.7, 0.2]))]
    wall = Wall(boxes)
    limit = 0.3
    t0 = time.perf_counter()
    with pytest.raises(TransitError, match="no collision-free path within 0.3 s"):
        _planner(planner_spec, time_limit_s=limit).plan_path(np.array([-0.5, 0.0]), np.array([0.5, 0.0]),
                                                             *_limits(2), wall.valid)
    elapsed = time.perf_counter() - t0
    assert limit * 0.9 <= elapsed < limit + 1.0  # it searched for its time, and stopped then (a busy machine: + 1 s)


@pytest.mark.parametrize(("args", "message"), [
    ((np.zeros(2), np.zeros(3), -np.ones(2), np.ones(2)), "goal has 3 joint values, the start has 2"),
    ((np.zeros((2, 2)), np.zeros(2), -np.ones(2), np.ones(2)), "start must be a non-empty 1-D array"),
    ((np.zeros(2), np.array([0.0, np.nan]), -np.ones(2), np.ones(2)), "goal must be finite"),
    ((np.zeros(2), np.zeros(2), np.ones(2), -np.ones(2)), "lower must be below upper for every joint: joint 0"),
    ((np.zeros(2), np.zeros(2), -np.ones(2), np.ones(1)), "upper has 1 joint values"),
])
def test_malformed_input_is_an_input_error(planner_spec, args, message):
    with pytest.raises(InputError, match=message):
        _planner(planner_spec).plan_path(*args, lambda q: True)


def test_bad_parameters_are_named(planner_spec):
    with pytest.raises(ConfigError, match="time_limit_s"):
        planner_spec.build({"time_limit_s": 0.0})
    with pytest.raises(ConfigError, match="seed"):
        planner_spec.build({"seed": 0})
    with pytest.raises(ConfigError, match="log_level"):
        planner_spec.build({"log_level": "loud"})


def test_the_backend_is_listed_under_motion_planner(capsys):
    assert cli.main(["backends", "--json"]) == 0
    planners = {b["name"]: b for b in json.loads(capsys.readouterr().out)["roles"]["motion_planner"]}
    assert planners["ompl-rrtconnect"]["distribution"] == "partflow-ompl"
