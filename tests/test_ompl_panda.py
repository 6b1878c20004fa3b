"""OMPL transit for a Panda in PyBullet: a box between the hand and its target.

The Panda is pybullet_data's ``franka_panda/panda.urdf`` (the model the panda embodiment drives); the validity function
is the PyBullet query a joint-space driver offers as ``collision_free`` (set the arm's joints, ask for closest points to
the obstacle within a safety margin). The arm swings joint 0 from -0.8 to +0.8 rad in Franka's ready pose, through a
thin wall standing in front of the base: executed straight, the arm goes through the wall; executed along the planned
path (position control, stepped), it never comes near it and ends at the goal.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import partflow_ompl  # noqa: F401
import pybullet as pb
import pybullet_data
import pytest
from partflow_ompl.rrtconnect import interpolate

ARM = list(range(7))
READY = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
MARGIN_M = 0.01
"""The planner's query refuses states closer than this to the wall."""
STEP_RAD = 0.01
"""Joint-space distance commanded per simulation step (2.4 rad/s at 240 Hz, about the Panda's joint speed limit)."""


class PandaWithWall:
    """A fixed-base Panda and a static wall (x 0.2-0.4 m, y +-0.03 m, z 0.08-0.52 m) in a PyBullet DIRECT client."""

    def __init__(self) -> None:
        self.client = pb.connect(pb.DIRECT)
        pb.setGravity(0, 0, -9.81, physicsClientId=self.client)
        urdf = Path(pybullet_data.getDataPath()) / "franka_panda" / "panda.urdf"
        self.robot = pb.loadURDF(str(urdf), useFixedBase=True, physicsClientId=self.client)
        shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[0.1, 0.03, 0.22], physicsClientId=self.client)
        self.wall = pb.createMultiBody(0, shape, basePosition=[0.3, 0.0, 0.3], physicsClientId=self.client)
        info = [pb.getJointInfo(self.robot, j, physicsClientId=self.client) for j in ARM]
        self.lower = np.array([i[8] for i in info])
        self.upper = np.array([i[9] for i in info])

    def set_joints(self, q: np.ndarray) -> None:
        for j, v in zip(ARM, q, strict=True):
            pb.resetJointState(self.robot, j, float(v), physicsClientId=self.client)

    def joints(self) -> np.ndarray:
        return np.array([s[0] for s in pb.getJointStates(self.robot, ARM, physicsClientId=self.client)])

    def distance(self, within: float) -> float:
        """Closest robot-wall distance (negative: penetration), or ``within`` when none is closer."""
        points = pb.getClosestPoints(self.robot, self.wall, within, physicsClientId=self.client)
        return min([within, *(p[8] for p in points)])

    def collision_free(self, q: np.ndarray) -> bool:
        """The host's query: the arm at ``q`` keeps ``MARGIN_M`` from the wall (the arm is put back afterwards)."""
        before = self.joints()
        self.set_joints(q)
        free = self.distance(MARGIN_M) >= MARGIN_M
        self.set_joints(before)
        return free

    def execute(self, waypoints: np.ndarray, settle_steps: int = 120) -> tuple[float, np.ndarray]:
        """Follow the joint path under position control from its first state; the closest approach to the wall over
        every step (within 5 cm) and the joints reached."""
        self.set_joints(waypoints[0])
        closest = 0.05
        targets = interpolate(waypoints, STEP_RAD)
        for q in [*targets, *[targets[-1]] * settle_steps]:
            pb.setJointMotorControlArray(self.robot, ARM, pb.POSITION_CONTROL, targetPositions=list(q),
                                         physicsClientId=self.client)
            pb.stepSimulation(physicsClientId=self.client)
            closest = min(closest, self.distance(0.05))
        return closest, self.joints()

    def close(self) -> None:
        pb.disconnect(self.client)


@pytest.fixture
def scene():
    world = PandaWithWall()
    yield world
    world.close()


def test_the_straight_swing_hits_the_wall_and_the_planned_one_does_not(registry, scene):
    start, goal = READY.copy(), READY.copy()
    start[0], goal[0] = -0.8, 0.8
    assert scene.collision_free(start) and scene.collision_free(goal)
    straight_closest, _ = scene.execute(np.stack([start, goal]))
    assert straight_closest < 0  # the arm went into the wall

    planner = registry.get("motion_planner", "ompl-rrtconnect").build({"check_resolution_rad": 0.016})
    path = planner.plan_path(start, goal, scene.lower, scene.upper, scene.collision_free)
    assert 0 < path.planning_s < 5.0
    assert all(scene.collision_free(q) for q in path.waypoints)
    planned_closest, reached = scene.execute(path.waypoints)
    assert planned_closest > 0  # never touched the wall while it moved
    np.testing.assert_allclose(reached, goal, atol=0.01)
