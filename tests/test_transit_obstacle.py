"""OMPL transit in an episode: an obstacle (unseen by perception, known to the simulator) sits where the Panda's
straight joint move to the pre-grasp would take its hand. The straight move collides, the motion planner's path does
not (the robot never touches the obstacle on its way to the pre-grasp), and the episode succeeds."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from partflow.closed_loop import run_episode
from partflow.config import load_config
from partflow.plugins import load_plugins
from partflow.reach import Reach
from partflow.robots import PyBulletHost
from partflow.session import build_backends, open_scene, plan_on_scene

ROOT = Path(__file__).resolve().parents[1]
OVERRIDES = ["embodiment.name=panda", "suite.simulator=pybullet", "run.task=pick-place", "run.seed=0",
             "run.camera=front", "motion_planner.name=ompl-rrtconnect"]


def _swing_aside(driver, turn: float = 1.3, steps: int = 200) -> None:
    """Turn the arm's base joint by ``turn`` through the driver's joint commands, until it is there."""
    target = driver.joint_state().copy()
    target[0] += turn
    for _ in range(steps):
        driver.command_joints(target)
        driver.step()
        if np.max(np.abs(driver.joint_state() - target)) < 0.01:
            return
    raise AssertionError(f"the arm did not reach its start configuration: {driver.joint_state()} vs {target}")


def _place_obstacle(host: PyBulletHost, driver, reach: Reach, start: np.ndarray, goal: np.ndarray) -> int:
    """A cube on the hand's straight-move path (its position part of the way along the joint interpolation), as
    large as leaves the start and the pre-grasp free: the setup the test is about, built, not assumed."""
    import pybullet as pb

    path = [start + (goal - start) * k / 40 for k in range(41)]
    hand = [reach.placement.to_world(reach.embodiment.forward_kinematics(q))[:3, 3] for q in path]
    for t in np.linspace(0.3, 0.5, 5):  # nearer the start first: clear of the table where the part is carried
        centre = hand[round(40 * t)]
        for half in (0.04, 0.03, 0.02):
            if np.linalg.norm(centre - hand[0]) < half + 0.07:
                continue  # keep it clear of the fingers, which open at the start
            shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[half] * 3, physicsClientId=host.client)
            body = pb.createMultiBody(0.0, shape, basePosition=centre.tolist(), physicsClientId=host.client)
            ends_free = driver.collision_free(start) and driver.collision_free(goal)
            if ends_free and not all(driver.collision_free(q) for q in path):
                return body
            pb.removeBody(body, physicsClientId=host.client)
    raise AssertionError("no obstacle on the straight path leaves both ends free")


def test_the_planned_transit_avoids_what_the_straight_move_hits():
    import pybullet as pb

    plugins = load_plugins()
    config = load_config(ROOT / "examples" / "tabletop-oracle.toml", plugins.registry, OVERRIDES)
    backends = build_backends(config, plugins.registry)
    with open_scene(backends, config) as scene:
        driver = scene.driver
        plan, _ = plan_on_scene(backends, config, scene)  # planning is pure: the scene is unchanged
        _swing_aside(driver)  # the hand waits off to one side: its straight move to the pre-grasp crosses the table
        start, goal = driver.joint_state(), plan.reach.pregrasp_joints
        reach = Reach(backends.embodiment, driver.placement())
        host = scene.world
        assert isinstance(host, PyBulletHost)
        wall = _place_obstacle(host, driver, reach, start, goal)  # the straight move hits it, both ends are free

        others = [pb.getBodyUniqueId(i, physicsClientId=host.client)
                  for i in range(pb.getNumBodies(physicsClientId=host.client))]
        gaps: list[float] = []  # per step: the obstacle's distance to the nearest body (the robot: it floats)

        def watch(step: int) -> None:
            near = [pt[8] for body in others if body != wall
                    for pt in pb.getClosestPoints(wall, body, 0.05, physicsClientId=host.client)]
            gaps.append(min(near, default=0.05))

        budget = scene.max_steps - scene.steps_taken  # the swing aside spent some of the episode's steps
        result = run_episode(backends, config, scene, "pick-place", "front", 0, max_replans=3, max_steps=budget,
                             on_step=watch)
    first = result.attempts[0]
    assert first["transit"]["waypoints"] > 2 and "failure" not in first["transit"], first
    assert first["transit"]["planning_s"] > 0
    assert result.timings["transit"] > 0  # OMPL time is reported on its own
    first_step, last_step = first["transit"]["steps"]
    assert last_step > first_step
    closest = min(gaps[first_step - 1:last_step])
    assert closest > 0.0, f"the transit went {-1000 * closest:.1f} mm into the obstacle"
    assert result.success, [(a.get("outcome"), a.get("detail"), a.get("error")) for a in result.attempts]
