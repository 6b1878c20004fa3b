"""The Sawyer embodiment on the execution contract: pure IK/FK, end-effector facts, the support it declares, and its
driver's verbs on a live Meta-World scene (mocap weld lead, gripper, holding)."""

from __future__ import annotations

import metaworld  # noqa: F401
import numpy as np
import pytest

from partflow.end_effector import EndEffectorFacts
from partflow.errors import InputError, UnreachableError  # noqa: E402
from partflow.geometry.rigid import pose_error  # noqa: E402
from partflow.reach import Reach
from partflow.robots import Meeting, RobotSlot, Simulator, Support, UnsupportedPairError, check_support
from partflow.types import Grasp


@pytest.fixture(scope="module")
def sawyer(registry):
    return registry.get("embodiment", "sawyer").build()


@pytest.fixture(scope="module")
def suite(registry):
    return registry.get("suite", "metaworld").build()


def _pose(pos, quat_wxyz=(1.0, 0.0, 1.0, 0.0)) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    w, x, y, z = quat_wxyz
    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_quat([x, y, z, w]).as_matrix()
    pose[:3, 3] = pos
    return pose


# ----------------------------------------------------------------------------------------------------------------------
# kinematics: pure functions of their arguments


def test_fk_of_ik_is_within_2mm_and_1deg_over_random_reachable_poses(sawyer):
    from partflow_sawyer.kinematics import HOME_JOINTS

    kin = sawyer.kinematics
    rng = np.random.default_rng(0)
    errors = []
    for _ in range(25):
        joints = np.clip(HOME_JOINTS + rng.normal(scale=0.4, size=7), kin.lower, kin.upper)
        target = sawyer.forward_kinematics(joints)
        solution = sawyer.solve_ik(target)
        errors.append(pose_error(sawyer.forward_kinematics(solution), target))
        assert np.all(solution >= kin.lower - 1e-9) and np.all(solution <= kin.upper + 1e-9)
    errors = np.array(errors)
    assert errors[:, 0].max() < 0.002
    assert errors[:, 1].max() < 1.0


def test_ik_is_independent_of_previous_calls_and_of_the_scene_state(sawyer, suite):
    targets = [_pose([0.1, 0.7, 0.15]), _pose([-0.2, 0.55, 0.25]), _pose([0.0, 0.85, 0.08])]
    alone = [sawyer.solve_ik(t) for t in targets]
    for t, q in zip(reversed(targets), reversed(alone), strict=True):  # another order: the same answers
        np.testing.assert_array_equal(sawyer.solve_ik(t), q)
    with pytest.raises(UnreachableError):  # a failed solve leaves its last iterate behind: it must not matter
        sawyer.solve_ik(_pose([3.0, 0.0, 0.5]))
    with suite.make_scene("door-close", sawyer) as scene:  # another arm configuration, stepped away from reset
        sawyer.bind_scene(scene)
        try:
            for _ in range(20):
                scene.step_mocap(scene.mocap_pose()[0] + [0.05, -0.05, 0.05], gripper=1.0)
            for t, q in zip(targets, alone, strict=True):
                np.testing.assert_array_equal(sawyer.solve_ik(t), q)
        finally:
            sawyer.bind_scene(None)


def test_the_standalone_model_is_the_sawyer_of_every_scene(sawyer, suite):
    """Kinematics in the Meta-World world frame with an identity base: the hand at the scene's reset joints is where
    the scene shows it, in every task layout (the arm stands at the same place)."""
    for task in ("door-close", "button-press", "assembly"):
        with suite.make_scene(task, sawyer) as scene:
            driver = scene.driver
            fk = sawyer.forward_kinematics(driver.joint_state())
            np.testing.assert_allclose(fk, driver.ee_pose(), atol=1e-9)
            np.testing.assert_array_equal(driver.placement().base_pose, np.eye(4))


def test_home_is_metaworlds_reset_configuration(suite):
    from partflow_sawyer.kinematics import HOME_JOINTS

    with suite.make_scene("door-open") as scene:
        np.testing.assert_allclose(scene.data.qpos[:7], HOME_JOINTS, atol=2e-3)


def test_unreachable_pose_is_a_clear_error(sawyer):
    far = np.eye(4)
    far[:3, 3] = [3.0, 0.0, 0.5]  # 3 m from a 1 m arm
    with pytest.raises(UnreachableError, match=r"no joint solution for the hand at \[3.0, 0.0, 0.5\]"):
        sawyer.solve_ik(far)
    with pytest.raises(InputError, match="4x4"):
        sawyer.solve_ik(np.eye(3))


# ----------------------------------------------------------------------------------------------------------------------
# facts


def test_end_effector_facts_and_grasp_variants(sawyer):
    facts = sawyer.end_effector()
    assert facts == EndEffectorFacts(approach_distance_m=sawyer.params.pregrasp_distance_m,
                                     grasp_turns=(0.0, np.pi), grasp_shallower_m=(0.0, 0.005, 0.01, 0.02, 0.03),
                                     contact_turns=(0.0, np.pi / 2), contact_offset_m=0.015, contact_tilt_deg=20.0)
    pose = _pose([0.0, 0.7, 0.1])
    grasp = sawyer.grasp_variants(Grasp(pose, 0.04, 1.0, "grasp"))
    contact = sawyer.grasp_variants(Grasp(pose, 0.0, 1.0, "contact"))
    assert len(grasp) == 10 and len(contact) == 5 * 2 + 4
    np.testing.assert_array_equal(grasp[0], pose)  # the detector's own pose first
    shallow = np.linalg.inv(pose) @ grasp[-1]  # the last: 3 cm back along the approach, turned a half turn
    np.testing.assert_allclose(shallow[:3, 3], [0.0, 0.0, -0.03], atol=1e-12)
    np.testing.assert_allclose(shallow[:3, :3], np.diag([-1.0, -1.0, 1.0]), atol=1e-12)


def test_execution_profile_comes_from_the_params(registry):
    spec = registry.get("embodiment", "sawyer")
    profile = spec.build({"approach_step_m": 0.004, "stall_steps": 30, "close_steps": 9}).execution_profile()
    assert (profile.approach_step_m, profile.stall_steps, profile.close_steps) == (0.004, 30, 9)
    default = spec.build().execution_profile()
    p = spec.build().params
    assert (default.move_step_m, default.follow_step_m, default.clearance_m, default.lead_frames) == (
        p.move_step_m, p.follow_step_m, p.clearance_m, p.lead_frames)


def test_the_sawyer_adopts_metaworlds_sawyer_and_inserts_itself_only_into_mujoco(sawyer, suite):
    adopt, insert = type(sawyer).supports
    assert adopt == Support(Simulator.MUJOCO, Meeting.ADOPT, "metaworld-sawyer") == suite.robot_support()
    assert insert == Support(Simulator.MUJOCO, Meeting.INSERT)
    check_support(sawyer.label, type(sawyer).supports, suite.label, suite.robot_support())
    pybullet = Support(Simulator.PYBULLET, Meeting.INSERT)
    with pytest.raises(UnsupportedPairError, match=r"cannot run in .*pybullet \(inserted\).*adopts metaworld-sawyer"):
        check_support(sawyer.label, type(sawyer).supports, "suite 'tabletop'", pybullet)
    with suite.make_scene("door-open") as scene:
        with pytest.raises(UnsupportedPairError, match="Meta-World"):
            sawyer.connect(scene.host, RobotSlot(pybullet, mount=np.eye(4)))
        with pytest.raises(UnsupportedPairError, match="insert"):
            sawyer.insert(scene.host, RobotSlot(pybullet, mount=np.eye(4)))
        with pytest.raises(UnsupportedPairError, match="MetaWorldHost"):  # a Meta-World scene has no room for one
            sawyer.insert(scene.host, RobotSlot(insert, mount=np.eye(4)))


def test_grasp_offset_puts_the_canonical_origin_between_the_fingertips(sawyer, suite):
    """The canonical frame mapped through the offset lands on Meta-World's own TCP, approaching along the fingers."""
    with suite.make_scene("door-open", sawyer) as scene:
        canonical = scene.driver.ee_pose() @ sawyer.flange_from_gripper()
        np.testing.assert_allclose(canonical[:3, 3], scene.tcp_center(), atol=0.003)
        assert canonical[:3, 2] @ np.array([0, 0, -1.0]) > 0.99  # pointing down at reset
        model = sawyer.gripper_model()
        assert 0.08 < model.max_width < 0.095 and len(model.finger_boxes) == 2


# ----------------------------------------------------------------------------------------------------------------------
# the driver


def test_the_workspace_is_the_mocap_box_and_reach_checks_it(sawyer, suite):
    with suite.make_scene("door-open", sawyer) as scene:
        placement = scene.driver.placement()
        assert placement.workspace.low[2] == pytest.approx(scene.mocap_bounds[0][2])
        low_pose = scene.driver.ee_pose()
        low_pose[2, 3] = scene.mocap_bounds[0][2] - 0.04  # below Meta-World's mocap floor
        sawyer.solve_ik(low_pose)  # the arm itself reaches it...
        with pytest.raises(UnreachableError, match="outside the workspace"):
            Reach(sawyer, placement).solve(low_pose)  # ...but the driver could not command it


def test_the_weld_lead_brings_a_stretched_hand_onto_its_target(registry, suite):
    """Far out and low, the soft mocap weld leaves the hand ~2 cm short of a commanded pose; leading the mocap by the
    integral of the hand's error closes the gap (Meta-World's experts do the same by commanding deltas)."""
    spec = registry.get("embodiment", "sawyer")
    target = _pose([0.19, 0.83, 0.09])
    errors = {}
    for gain in (0.0, spec.build().params.weld_gain):
        with suite.make_scene("assembly", spec.build({"weld_gain": gain})) as scene:
            driver = scene.driver
            for _ in range(80):
                driver.command_pose(target)
                driver.step()
            errors[gain] = float(np.linalg.norm(driver.ee_pose()[:3, 3] - target[:3, 3]))
            assert scene.steps_taken == 80
            np.testing.assert_array_equal(driver.commanded_pose(), target)
    assert errors[0.0] > 0.01, errors
    assert errors[spec.build().params.weld_gain] < 0.005, errors


def test_before_any_command_the_driver_holds_the_mocap_target(sawyer, suite):
    with suite.make_scene("door-open", sawyer) as scene:
        driver = scene.driver
        pos, _ = scene.mocap_pose()
        np.testing.assert_allclose(driver.commanded_pose()[:3, 3], pos)
        np.testing.assert_allclose(driver.commanded_pose()[:3, :3], driver.ee_pose()[:3, :3], atol=0.1)
        driver.step()
        np.testing.assert_allclose(scene.mocap_pose()[0], pos)


def test_the_gripper_closes_holds_the_ball_and_opens(sawyer, suite):
    """Open above the ball, down around it, closed (holding), lifted, opened (no longer holding)."""
    with suite.make_scene("basketball", sawyer) as scene:
        driver = scene.driver
        pads = [scene.model.body(n).id for n in ("rightpad", "leftpad")]
        ball_id = scene.model.body("bsktball").id
        ball = scene.data.xpos[ball_id].copy()

        def gap() -> float:
            return float(np.linalg.norm(scene.data.xpos[pads[0]] - scene.data.xpos[pads[1]]))

        def go(tcp: np.ndarray, steps: int) -> None:
            hand = _pose(tcp)  # pointing down as at reset; the hand origin sits behind the fingertips' middle
            hand[:3, 3] -= hand[:3, :3] @ sawyer.flange_from_gripper()[:3, 3]
            for _ in range(steps):
                driver.command_pose(hand)
                driver.step()

        driver.command_gripper(sawyer.gripper_model().max_width)
        go(ball + [0, 0, 0.1], 40)
        go(ball, 40)
        opened = gap()
        assert not driver.is_holding()
        driver.command_gripper(0.0)
        go(ball, 15)
        assert gap() < opened - 0.01 and driver.is_holding()
        go(ball + [0, 0, 0.1], 30)
        assert scene.data.xpos[ball_id][2] > ball[2] + 0.05, "the ball was not lifted"
        driver.command_gripper(sawyer.gripper_model().max_width)
        go(ball + [0, 0, 0.1], 20)
        assert gap() > opened - 0.005 and not driver.is_holding()
        with pytest.raises(InputError, match="gripper width"):
            driver.command_gripper(-0.01)
