"""OMPL transit through the contract: the panda embodiment inserted into a PyBullet host, its driver's
``collision_free`` as the validity query, its ``command_joints`` + ``step`` to follow the path.

The host is a bare PyBullet client (240 Hz, one simulation step per control step) holding a thin wall in front of the
Panda's base; the arm swings joint 0 from -0.8 to +0.8 rad in Franka's ready pose. Straight, the swing is refused by the
driver's query partway; planned, every waypoint passes it and the executed arm never touches the wall.
"""

from __future__ import annotations

import numpy as np
import partflow_ompl  # noqa: F401
import partflow_panda  # noqa: F401
import pybullet as pb
import pytest
from partflow_ompl.rrtconnect import interpolate

from partflow.robots import Meeting, PyBulletHost, RobotSlot, Simulator, Support

READY = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
STEP_RAD = 0.01
"""Joint-space distance commanded per control step (2.4 rad/s at 240 Hz)."""


class WallHost(PyBulletHost):
    """A PyBullet DIRECT client at 240 Hz, to which :meth:`add_wall` adds a static wall (x 0.2-0.4 m, y +-0.03 m,
    z 0.08-0.52 m)."""

    def __init__(self) -> None:
        self._client = pb.connect(pb.DIRECT)
        pb.setGravity(0, 0, -9.81, physicsClientId=self._client)
        self.wall: int | None = None

    def add_wall(self) -> None:
        shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[0.1, 0.03, 0.22], physicsClientId=self._client)
        self.wall = pb.createMultiBody(0, shape, basePosition=[0.3, 0.0, 0.3], physicsClientId=self._client)

    @property
    def client(self) -> int:
        return self._client

    @property
    def control_dt(self) -> float:
        return 1 / 240

    @property
    def physics_steps(self) -> int:
        return 1

    def step(self) -> None:
        pb.stepSimulation(physicsClientId=self._client)

    def contact_depth(self, body: int) -> float:
        """Deepest penetration of ``body`` into the wall now (0 without contact or wall)."""
        if self.wall is None:
            return 0.0
        points = pb.getClosestPoints(body, self.wall, 0.0, physicsClientId=self._client)
        return max([0.0, *(-p[8] for p in points)])


@pytest.fixture
def panda_in_host(registry):
    host = WallHost()
    slot = RobotSlot(Support(Simulator.PYBULLET, Meeting.INSERT), np.eye(4))
    embodiment = registry.get("embodiment", "panda").build()
    embodiment.insert(host, slot)
    driver = embodiment.connect(host, slot)
    body = pb.getBodyUniqueId(0, physicsClientId=host.client)  # the Panda: the only body so far
    yield host, driver, body
    pb.disconnect(host.client)


def _follow(host: WallHost, driver, body: int, waypoints: np.ndarray, settle: int = 480) -> float:
    """Command the path from the arm's current joints, then hold the last target ``settle`` steps (the driver's wrist
    loops converge slowly: 0.045 rad off after 120 steps here); the deepest penetration of the wall over every step."""
    deepest = 0.0
    targets = interpolate(np.vstack([driver.joint_state(), waypoints]), STEP_RAD)
    for q in [*targets, *[targets[-1]] * settle]:
        driver.command_joints(q)
        driver.step()
        deepest = max(deepest, host.contact_depth(body))
    return deepest


def test_the_drivers_query_refuses_the_straight_swing_and_passes_the_planned_one(registry, panda_in_host):
    host, driver, body = panda_in_host
    start, goal = READY.copy(), READY.copy()
    start[0], goal[0] = -0.8, 0.8
    _follow(host, driver, body, start[None])  # to the start (the wall would stand in the way from home)
    np.testing.assert_allclose(driver.joint_state(), start, atol=0.01)
    host.add_wall()
    assert driver.collision_free(driver.joint_state()) and driver.collision_free(goal)
    assert not all(driver.collision_free(q) for q in interpolate(np.stack([start, goal]), 0.02))

    planner = registry.get("motion_planner", "ompl-rrtconnect").build({"check_resolution_rad": 0.016})
    path = planner.plan_path(driver.joint_state(), goal, *driver.joint_limits(), driver.collision_free)
    assert all(driver.collision_free(q) for q in path.waypoints)
    assert _follow(host, driver, body, path.waypoints) == 0.0
    np.testing.assert_allclose(driver.joint_state(), goal, atol=0.01)
