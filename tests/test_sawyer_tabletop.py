"""The Sawyer inserted into the tabletop suite's MuJoCo world: Meta-World's model attached at the mount, homed, its
hand tracking commanded poses through the mocap weld; the pairing with the suite in each simulator."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from partflow_sawyer.kinematics import INSERTED_HOME_HAND, WORKSPACE_FLOOR_M  # noqa: E402
from partflow_sawyer.mujoco_model import BASE_IN_MOUNT, PREFIX  # noqa: E402
from partflow_tabletop.layout import MOUNT  # noqa: E402
from partflow_tabletop.params import TabletopParams  # noqa: E402
from partflow_tabletop.suite import TabletopSuite  # noqa: E402

from partflow.robots import Meeting, Simulator, Support, UnsupportedPairError, check_support  # noqa: E402


@pytest.fixture(scope="module")
def sawyer(registry):
    return registry.get("embodiment", "sawyer").build()


@pytest.fixture(scope="module")
def scene(sawyer):
    suite = TabletopSuite(TabletopParams(simulator="mujoco", max_steps=200))
    with suite.make_scene("pick-place", sawyer) as scene:
        scene.reset(0)
        yield scene


def test_the_sawyer_is_attached_at_the_mount_with_its_weld_and_fingers(scene) -> None:
    model = scene.world.model
    names = [model.body(b).name for b in range(model.nbody)]
    robot = [n for n in names if n.startswith(PREFIX)]
    assert len(robot) == 30 and f"{PREFIX}hand" in robot and f"{PREFIX}mocap" in robot
    assert model.nmocap == 1 and model.neq == 1 and model.nu == 2
    np.testing.assert_array_equal(model.eq_data[0, 3:10], [0, 0, 0, 1, 0, 0, 0])  # identity weld relpose
    assert model.opt.timestep == pytest.approx(scene.params.timestep)  # the host's options, not Meta-World's
    assert not any(n.startswith(PREFIX + "tablelink") or n == PREFIX + "obj" for n in names)
    base = model.body(f"{PREFIX}base").id
    np.testing.assert_allclose(scene.world.data.xpos[base], MOUNT[:3, 3], atol=1e-9)


def test_home_puts_the_hand_where_the_kinematics_say_in_front_of_the_base(scene, sawyer) -> None:
    driver = scene.driver
    placement = driver.placement()
    np.testing.assert_allclose(placement.base_pose, MOUNT @ BASE_IN_MOUNT, atol=1e-12)
    driver.home()
    hand = driver.ee_pose()
    np.testing.assert_allclose(hand, placement.base_pose @ sawyer.forward_kinematics(driver.joint_state()), atol=1e-9)
    np.testing.assert_allclose(placement.to_base(hand)[:3, 3], INSERTED_HOME_HAND, atol=0.003)
    assert hand[0, 3] > MOUNT[0, 3] + 0.3, "the base frame's forward axis is the suite's +x"
    np.testing.assert_allclose(driver.commanded_pose(), hand, atol=1e-6)  # the mocap sits on the hand
    assert placement.workspace.low[2] == pytest.approx(MOUNT[2, 3] + WORKSPACE_FLOOR_M)
    assert placement.workspace.contains(hand[:3, 3]) and placement.workspace.low[0] == pytest.approx(MOUNT[0, 3])


def test_a_commanded_pose_is_tracked_within_a_few_mm(scene, sawyer) -> None:
    driver = scene.driver
    driver.home()
    start = driver.ee_pose()
    for _ in range(20):  # at rest, the weld holds the hand where home put it
        driver.step()
    assert np.linalg.norm(driver.ee_pose()[:3, 3] - start[:3, 3]) < 0.005
    target = start.copy()
    target[:3, 3] += [0.12, 0.10, -0.15]  # forward, sideways, down toward the table
    c, s = np.cos(np.pi / 6), np.sin(np.pi / 6)  # and turned 30 deg about the vertical
    target[:3, :3] = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ start[:3, :3]
    sawyer.solve_ik(driver.placement().to_base(target))  # the arm reaches it
    for _ in range(100):
        driver.command_pose(target)
        driver.step()
    hand = driver.ee_pose()
    assert np.linalg.norm(hand[:3, 3] - target[:3, 3]) < 0.003
    # the soft weld holds the arm's weight against a rotational spring: ~2 deg left (Meta-World: 0.3-3.4 deg)
    cos = (np.trace(hand[:3, :3].T @ target[:3, :3]) - 1) / 2
    assert np.degrees(np.arccos(np.clip(cos, -1, 1))) < 3.0
    driver.command_gripper(0.0)
    for _ in range(15):
        driver.step()
    assert not driver.is_holding()  # closed on nothing


def test_the_sawyer_pairs_with_the_tabletop_in_mujoco_only(sawyer) -> None:
    supports = type(sawyer).supports
    mujoco = TabletopSuite(TabletopParams(simulator="mujoco"))
    assert check_support(sawyer.label, supports, mujoco.label, mujoco.robot_support()) == Support(
        Simulator.MUJOCO, Meeting.INSERT)
    pybullet = TabletopSuite(TabletopParams(simulator="pybullet"))
    with pytest.raises(UnsupportedPairError, match=r"pybullet \(inserted\).*mujoco \(inserted\)"):
        check_support(sawyer.label, supports, pybullet.label, pybullet.robot_support())
