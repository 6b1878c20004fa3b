"""A robot inserted into tabletop scenes through the contract: hidden from perception, shown in render_view, stepped
through the host. The robot is a test-only embodiment: a box the size of a forearm floating in the cameras' view."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

pytest.importorskip("pybullet")
pytest.importorskip("mujoco")

from partflow_tabletop.params import TabletopParams  # noqa: E402
from partflow_tabletop.suite import TabletopSuite  # noqa: E402

from partflow.errors import PlanningError, UnreachableError  # noqa: E402
from partflow.interfaces import Embodiment, GripperModel  # noqa: E402
from partflow.robots import (  # noqa: E402
    Host,
    Meeting,
    MuJoCoHost,
    PyBulletHost,
    RobotDriver,
    RobotPlacement,
    RobotSlot,
    Simulator,
    Support,
    UnsupportedPairError,
)

OFFSET = np.array([0.30, 0.0, 0.20])
"""Where the box hangs, from the mount: between the front camera and the objects."""
HALF = [0.08, 0.08, 0.08]


class BoxDriver(RobotDriver):
    """Reports the box's pose and steps the host; commands are only remembered."""

    def __init__(self, host: Host, slot: RobotSlot) -> None:
        self.host, self.slot, self.target = host, slot, None

    def placement(self) -> RobotPlacement:
        return RobotPlacement(self.slot.mount)

    def ee_pose(self) -> np.ndarray:
        out = self.slot.mount.copy()
        out[:3, 3] += OFFSET
        return out

    def command_pose(self, pose: np.ndarray) -> None:
        self.target = pose

    def command_gripper(self, width: float) -> None:
        return None

    def joint_state(self) -> np.ndarray:
        return np.zeros(0)

    def step(self) -> None:
        self.host.step()

    def is_holding(self) -> bool:
        return False


class BoxBot(Embodiment):
    """A static box inserted at the mount (test only: it cannot plan)."""

    supports = (Support(Simulator.PYBULLET, Meeting.INSERT), Support(Simulator.MUJOCO, Meeting.INSERT))

    def end_effector(self):  # noqa: ANN201
        raise NotImplementedError

    def gripper_model(self) -> GripperModel:
        raise NotImplementedError

    def flange_from_gripper(self) -> np.ndarray:
        return np.eye(4)

    def solve_ik(self, flange_pose: np.ndarray, initial: np.ndarray | None = None) -> np.ndarray:
        raise UnreachableError("a box has no joints")

    def forward_kinematics(self, joints: np.ndarray) -> np.ndarray:
        return np.eye(4)

    def insert(self, host: Host, slot: RobotSlot) -> None:
        centre = slot.mount[:3, 3] + OFFSET
        if isinstance(host, PyBulletHost):
            import pybullet as pb

            shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=HALF, physicsClientId=host.client)
            look = pb.createVisualShape(pb.GEOM_BOX, halfExtents=HALF, rgbaColor=[1, 0, 0, 1],
                                        physicsClientId=host.client)
            pb.createMultiBody(0, shape, look, list(centre), physicsClientId=host.client)
        elif isinstance(host, MuJoCoHost):
            import mujoco

            body = host.spec.worldbody.add_body(name="boxbot/base", pos=list(centre))
            body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=HALF, rgba=[1, 0, 0, 1])
        else:
            raise UnsupportedPairError(f"no box for {host.simulator}")

    def connect(self, host: Host, slot: RobotSlot) -> RobotDriver:
        return BoxDriver(host, slot)


def _bot() -> BoxBot:
    bot = BoxBot()
    bot.backend_name = "boxbot"
    return bot


@pytest.mark.parametrize("simulator", ["pybullet", "mujoco"])
def test_inserted_robot_is_hidden_from_perception_and_shown_to_people(simulator: str) -> None:
    suite = TabletopSuite(TabletopParams(simulator=simulator, max_steps=5))
    with suite.make_scene("pick-place") as bare, suite.make_scene("pick-place", _bot()) as robot:
        bare.reset(5)
        robot.reset(5)
        a, b = bare.observe("front"), robot.observe("front")
        assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.segmentation, b.segmentation)
        assert np.array_equal(a.depth, b.depth)
        red_bare = _red_pixels(bare.render_view("front"))
        red_robot = _red_pixels(robot.render_view("front"))
        assert red_robot > red_bare + 500, f"the robot is not in the picture for people ({red_robot} red pixels)"
        driver = robot.driver
        assert driver.host.control_dt == pytest.approx(0.02)
        for _ in range(5):
            driver.step()
        assert robot.steps_taken == 5
        with pytest.raises(PlanningError, match="episode is over"):
            driver.step()
        robot.reset(6)
        assert robot.steps_taken == 0 and robot.driver is not driver


def _red_pixels(rgb: np.ndarray) -> int:
    rgb = rgb.astype(int)
    return int(((rgb[..., 0] > 120) & (rgb[..., 1] < 60) & (rgb[..., 2] < 60)).sum())


def test_an_embodiment_that_does_not_support_the_simulator_is_refused() -> None:
    class PyBulletOnly(BoxBot):
        supports = (Support(Simulator.PYBULLET, Meeting.INSERT),)

    bot = PyBulletOnly()
    bot.backend_name = "pybullet-only"
    with pytest.raises(UnsupportedPairError, match="mujoco"):
        TabletopSuite(TabletopParams(simulator="mujoco")).make_scene("pour", bot)
