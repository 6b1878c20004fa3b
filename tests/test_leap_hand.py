"""The leap-hand embodiment: the LEAP hand as a thumb-index pinch on the Panda arm, in SAPIEN (CPU physics).

Real-simulator tests with few steps: the IK round trip checked on the live articulation, an unreachable pose, the
pinch calibration, joints mapped by name, and a box lifted and held."""

from __future__ import annotations

import numpy as np
import pytest
import sapien
from partflow_leap_hand import calibration
from partflow_leap_hand.calibration import SLOT, BareSapienHost
from partflow_leap_hand.embodiment import LeapHandEmbodiment
from partflow_leap_hand.hand_model import load
from partflow_leap_hand.synergy import table
from partflow_panda import model as panda
from partflow_panda.kinematics import pose_error
from scipy.spatial.transform import Rotation

from partflow.errors import InputError, UnreachableError
from partflow.interfaces import GripperModel

CALIBRATION_TOLERANCE_M = 1e-3
"""Commanded width vs the gap measured in SAPIEN. The error has two sources: interpolating the synergy between table
rows 5 mm apart (the gap is near linear in the joints there: 0.08 mm measured) and the drives' tracking of free
fingers with gravity compensated (0.06 mm measured). 1 mm keeps an order of magnitude of margin and is still finer
than the 2-3 mm margins the grasp detector keeps around a part."""


@pytest.fixture(scope="module")
def embodiment() -> LeapHandEmbodiment:
    return LeapHandEmbodiment()


def _driver(embodiment: LeapHandEmbodiment, host: BareSapienHost | None = None):
    host = host or BareSapienHost()
    embodiment.insert(host, SLOT)
    return host, embodiment.connect(host, SLOT)


def test_ik_round_trip_on_25_random_reachable_poses(embodiment: LeapHandEmbodiment) -> None:
    """FK of random arm joints gives reachable flange poses; IK's answer, set on the live SAPIEN articulation, puts
    the flange there within 2 mm / 1 deg."""
    host, driver = _driver(embodiment)
    kin = embodiment.kinematics
    rng = np.random.default_rng(7)
    errors = []
    for _ in range(25):
        target = embodiment.forward_kinematics(rng.uniform(kin.lower, kin.upper))
        q = embodiment.solve_ik(target)
        qpos = np.asarray(driver.robot.qpos).copy()
        qpos[kin.arm] = q
        driver.robot.set_qpos(qpos)
        errors.append(pose_error(driver.ee_pose(), target))  # the robot stands at the origin: base = world
    dp, dr = np.max(errors, axis=0)
    assert dp <= 0.002 and dr <= 1.0, (dp, dr)


def test_unreachable_pose_is_a_named_error(embodiment: LeapHandEmbodiment) -> None:
    far = np.eye(4)
    far[:3, 3] = [1.6, 0.0, 0.5]
    with pytest.raises(UnreachableError, match="no joints put the flange"):
        embodiment.solve_ik(far)


def test_pinch_calibration_commanded_width_is_the_measured_gap(embodiment: LeapHandEmbodiment) -> None:
    rows = calibration.measure(embodiment)
    assert len(rows) >= 8
    for row in rows:
        assert abs(row.model_gap_m - row.target_m) <= CALIBRATION_TOLERANCE_M, row
        assert abs(row.sapien_gap_m - row.target_m) <= CALIBRATION_TOLERANCE_M, row
    assert rows[0].target_m < 0  # closing squeezes past touching


def test_hand_joints_are_mapped_by_name(embodiment: LeapHandEmbodiment) -> None:
    """SAPIEN's breadth-first joint order is not the MJCF's; every named hand joint settles on its own synergy
    target (mapped by index, if_rot would hold mf_mcp's target and so on)."""
    host, driver = _driver(embodiment)
    sapien_order = [j.name for j in driver.robot.active_joints if j.name not in panda.ARM_JOINTS]
    assert sapien_order != list(load().joints)
    width = 0.05
    driver.command_gripper(width)
    for _ in range(40):
        driver.step()
    qpos = np.asarray(driver.robot.qpos)
    names = [j.name for j in driver.robot.active_joints]
    for name, target in table().as_dict(width).items():
        assert abs(qpos[names.index(name)] - target) < 0.01, name


def test_gripper_model_is_an_asymmetric_pinch(embodiment: LeapHandEmbodiment) -> None:
    model = embodiment.gripper_model()
    assert isinstance(model, GripperModel)
    thumb, index = model.finger_travel
    assert thumb > index > 0  # the thumb does most of the closing
    sides = [np.sign(c[0]) for c, _ in model.finger_boxes]
    assert sides.count(-1) >= 1 and sides.count(1) >= 1
    assert embodiment.end_effector().grasp_turns == (0.0,)
    approach = embodiment.flange_from_gripper()[:3, 2]
    assert approach @ np.array([0.0, 0.0, 1.0]) > 0.999  # the pinch approaches along the flange axis


def _lift_setup(embodiment: LeapHandEmbodiment):
    host = BareSapienHost()
    builder = host.scene.create_actor_builder()
    builder.add_box_collision(half_size=[0.02, 0.03, 0.05], density=400.0)  # 4 x 6 x 10 cm, 96 g
    box = builder.build(name="box")
    box.set_pose(sapien.Pose([0.5, 0.0, 0.05]))
    return host, box, _driver(embodiment, host)[1]


def _move(driver, start: np.ndarray, goal: np.ndarray, steps: int) -> None:
    for k in range(1, steps + 1):
        pose = goal.copy()
        pose[:3, 3] = start[:3, 3] + (goal[:3, 3] - start[:3, 3]) * k / steps
        driver.command_pose(pose)
        driver.step()


def test_pinch_lifts_a_box_15_cm_and_holds_it_for_1_s(embodiment: LeapHandEmbodiment) -> None:
    """A top-down pinch across the box's 4 cm side, 2 cm below its top, placed where the asymmetric closing meets
    at 4 cm (the gap centre moves toward the index as the thumb does most of the closing)."""
    host, box, driver = _lift_setup(embodiment)
    model = embodiment.gripper_model()
    grasp = np.eye(4)
    grasp[:3, :3] = np.column_stack([[1, 0, 0], [0, -1, 0], [0, 0, -1]])
    shift = (model.max_width - 0.04) * (model.finger_travel[0] - model.finger_travel[1]) / 2
    grasp[:3, 3] = [0.5 - shift, 0.0, 0.08]
    flange = grasp @ np.linalg.inv(embodiment.flange_from_gripper())
    above = flange.copy()
    above[2, 3] += 0.10
    _move(driver, driver.ee_pose(), above, 80)
    _move(driver, above, flange, 50)
    driver.command_gripper(0.0)
    for _ in range(25):
        driver.step()
    lifted = flange.copy()
    lifted[2, 3] += 0.15
    _move(driver, flange, lifted, 50)
    for _ in range(15):  # the arm trails a moving command by about a centimetre: let it arrive
        driver.command_pose(lifted)
        driver.step()
    z_lifted = box.pose.p[2]
    in_hand = np.linalg.inv(driver.ee_pose()) @ np.r_[box.pose.p, 1.0]
    for _ in range(int(round(1.0 / host.control_dt))):
        driver.command_pose(lifted)
        driver.step()
    after = np.linalg.inv(driver.ee_pose()) @ np.r_[box.pose.p, 1.0]
    assert driver.is_holding()
    # the box settles up to 1 cm in the pinch as the arm lifts (it pivots about the pads' contact line)
    assert box.pose.p[2] - 0.05 >= 0.14, box.pose.p
    assert abs(box.pose.p[2] - z_lifted) < 0.003 and np.linalg.norm(after - in_hand) < 0.003  # held still for 1 s


def test_open_hand_in_free_air_holds_nothing(embodiment: LeapHandEmbodiment) -> None:
    _, driver = _driver(embodiment)
    driver.command_gripper(0.0)
    for _ in range(25):
        driver.step()
    assert not driver.is_holding()


def test_moving_from_a_pose_a_few_nanoradians_off_stays_finite() -> None:
    """SAPIEN reports poses in float32, so a flange read back can sit a few 1e-9 rad off its command; there the screw
    interpolation's log divided 0 by 0 (1 - cos rounds to 0) and the episode's first move was NaN.
    partflow.geometry.trajectory.se3_log now takes the series of that coefficient below 1e-3 rad."""
    from partflow.geometry.trajectory import densify

    command = np.eye(4)
    command[:3, :3] = Rotation.from_rotvec([0.3, -1.2, 0.7]).as_matrix()
    command[:3, 3] = [0.4, 0.1, 0.6]
    read_back = command.copy()
    read_back[:3, :3] = Rotation.from_rotvec([5e-9, 0.0, 0.0]).as_matrix() @ command[:3, :3]
    read_back[:3, 3] += [0.02, 0.0, 0.0]
    poses = densify(np.stack([read_back, command]), 0.005, 2.0)
    assert np.all(np.isfinite(poses)) and np.abs(poses[-1] - command).max() < 1e-6


def test_collision_query_sees_the_scene_and_leaves_it_unchanged(embodiment: LeapHandEmbodiment) -> None:
    """PhysX's own query on a packed copy of the state: the ready pose is free, a pose with the index fingertip in
    the box is not, and neither the box nor the arm moved for asking."""
    host, box, driver = _lift_setup(embodiment)
    for _ in range(5):
        driver.step()
    target = np.eye(4)
    target[:3, :3] = np.column_stack([[1, 0, 0], [0, -1, 0], [0, 0, -1]])
    index_pad_x = embodiment.gripper_model().max_width / 2
    target[:3, 3] = [0.5 - index_pad_x, 0.0, 0.05]  # the open index pad at the box's centre
    inside = embodiment.solve_ik(target @ np.linalg.inv(embodiment.flange_from_gripper()))
    box_before, arm_before = box.pose.p.copy(), driver.joint_state()
    assert driver.collision_free(np.asarray(panda.READY))
    assert not driver.collision_free(inside)
    assert np.allclose(box.pose.p, box_before) and np.allclose(driver.joint_state(), arm_before)


def test_tabletop_open_drawer_episode_in_sapien() -> None:
    """The embodiment through the contract in the tabletop suite's SAPIEN world (ORACLE perception): open-drawer,
    front camera, seed 0 opens the drawer on its first plan, the hand holding the handle after closing, its transit
    planned around the table by OMPL on the driver's collision query."""
    from pathlib import Path

    from partflow.closed_loop import run_episode
    from partflow.config import load_config
    from partflow.plugins import load_plugins
    from partflow.session import build_backends, open_scene

    plugins = load_plugins()
    config = load_config(Path(__file__).resolve().parents[1] / "examples" / "tabletop-oracle.toml", plugins.registry,
                         ["embodiment.name=leap-hand", "suite.simulator=sapien", "run.task=open-drawer", "run.seed=0"])
    backends = build_backends(config, plugins.registry)
    with open_scene(backends, config) as scene:
        result = run_episode(backends, config, scene, "open-drawer", "front", 0, max_replans=0)
    assert result.success, result.attempts
    assert result.attempts[0]["held"] is True


def test_a_preshape_opens_the_pinch_to_the_grasp_and_closing_starts_there(embodiment: LeapHandEmbodiment) -> None:
    """The embodiment's preshape of a 4 cm grasp is the pinch at 6 cm (clearance 2 cm); the driver ramps the hand
    from fully open into it, and a close continues from that opening (no jump back to the widest first)."""
    from partflow.types import Grasp

    shape = embodiment.preshape(Grasp(np.eye(4), 0.04))
    np.testing.assert_allclose(shape, table().joints(0.06))
    assert LeapHandEmbodiment(type(embodiment.params)(preshape=False)).preshape(Grasp(np.eye(4), 0.04)) \
        is None
    _, driver = _driver(embodiment)
    driver.command_preshape(shape)
    for _ in range(40):
        driver.step()
    assert driver.pad_gap() == pytest.approx(0.06, abs=CALIBRATION_TOLERANCE_M)
    driver.command_gripper(0.0)
    driver.step()
    assert 0.045 < driver.pad_gap() < 0.061  # one ramp step (1 cm) closer, not back at 10 cm
    with pytest.raises(InputError, match="16 finite joint positions"):
        driver.command_preshape(np.zeros(7))
