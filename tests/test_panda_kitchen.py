"""The Panda adopting Franka Kitchen's resident Franka: IK on the kitchen model, the driver on a real kitchen world
(gymnasium-robotics 1.4.2's kitchen_env_model.xml, compiled here into a small MuJoCoHost of our own)."""

from __future__ import annotations

import os
from functools import cache

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")
gymnasium_robotics = pytest.importorskip("gymnasium_robotics")

from partflow_panda import hand  # noqa: E402
from partflow_panda import kitchen_model as km  # noqa: E402
from partflow_panda.embodiment import KITCHEN_FRANKA, PandaEmbodiment  # noqa: E402
from partflow_panda.kinematics import pose_error  # noqa: E402
from partflow_panda.params import PandaParams  # noqa: E402

from partflow.errors import ConfigError, UnreachableError  # noqa: E402
from partflow.robots import Meeting, MuJoCoHost, RobotSlot, Simulator, Support  # noqa: E402

SLOT = RobotSlot(KITCHEN_FRANKA)
BOX_CENTRE = np.array([-0.44, 0.24, 2.02])
"""A fixed 3 cm box 12 cm ahead of the hand at the keyframe pose (world frame), for the grasp test."""


def kitchen_xml() -> str:
    root = os.path.dirname(gymnasium_robotics.__file__)
    return os.path.join(root, "envs/assets/kitchen_franka/kitchen_assets/kitchen_env_model.xml")


class KitchenHost(MuJoCoHost):
    """The kitchen world, optionally with a fixed box, stepped 40 physics steps per control step (as
    FrankaKitchen-v1)."""

    def __init__(self, box: bool = False, frame_skip: int = 40) -> None:
        self._spec = mujoco.MjSpec.from_file(kitchen_xml())
        if box:
            body = self._spec.worldbody.add_body(name="test_box", pos=BOX_CENTRE.tolist())
            body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.015, 0.015, 0.015], rgba=[1, 0, 0, 1])
        self._model = self._spec.compile()
        self._data = mujoco.MjData(self._model)
        self._data.qpos[:] = self._model.key_qpos[0]
        mujoco.mj_forward(self._model, self._data)
        self.frame_skip, self.steps = frame_skip, 0

    spec = property(lambda self: self._spec)
    model = property(lambda self: self._model)
    data = property(lambda self: self._data)

    @property
    def control_dt(self) -> float:
        return self.frame_skip * float(self._model.opt.timestep)

    def step(self) -> None:
        mujoco.mj_step(self._model, self._data, nstep=self.frame_skip)
        self.steps += 1


@cache
def kitchen_model():
    return mujoco.MjModel.from_xml_path(kitchen_xml())


def kitchen_panda() -> PandaEmbodiment:
    return PandaEmbodiment(PandaParams(arm_model="kitchen-franka"))


@pytest.fixture
def adopted():
    panda = kitchen_panda()
    host = KitchenHost()
    driver = panda.connect(host, SLOT)
    yield panda, host, driver
    panda.close()


def test_supports_adopting_the_kitchen_franka():
    assert Support(Simulator.MUJOCO, Meeting.ADOPT, km.ROBOT) in PandaEmbodiment.supports
    with pytest.raises(ConfigError, match="adopts metaworld-sawyer"):
        kitchen_panda().connect(KitchenHost(), RobotSlot(Support(Simulator.MUJOCO, Meeting.ADOPT, "metaworld-sawyer")))


def test_flange_on_the_kitchen_hand(adopted):
    """The flange is the URDF's grasp target on the kitchen hand: 0.212 m along link 7, turned -45 deg, 2 mm past
    the model's end_effector site along the same axis."""
    panda, host, driver = adopted
    m, d = host.model, host.data
    flange = driver.ee_pose()
    site = m.site("end_effector").id
    along = flange[:3, 2]
    offset = flange[:3, 3] - d.site_xpos[site]
    assert np.allclose(offset, 0.002 * along, atol=1e-6)
    assert np.allclose(d.site_xmat[site].reshape(3, 3), flange[:3, :3], atol=1e-5)
    wrist = d.xpos[m.body(km.WRIST_BODY).id]
    assert np.linalg.norm(flange[:3, 3] - wrist) == pytest.approx(0.212, abs=1e-6)
    # the grasp offset is the Panda package's own, shared
    assert np.allclose(panda.flange_from_gripper(), hand.measure().flange_from_gripper)


def test_placement_is_the_model_base_and_joints_map_by_name(adopted):
    panda, host, driver = adopted
    m, d = host.model, host.data
    base = m.body(km.BASE_BODY).id
    assert np.allclose(driver.placement().base_pose[:3, 3], d.xpos[base])
    assert np.allclose(driver.placement().base_pose[:3, :3], d.xmat[base].reshape(3, 3))
    for i, name in enumerate(km.ARM_JOINTS):
        assert driver.joint_state()[i] == pytest.approx(d.qpos[m.joint(name).qposadr[0]])
    assert np.allclose(driver.joint_state(), km.HOME)
    low, high = driver.joint_limits()
    assert high[3] == pytest.approx(-0.4) and low[5] == pytest.approx(-1.6573)  # the kitchen's own ranges
    # FK of the embodiment (base frame) agrees with the live model, placed at the base
    world = driver.placement().to_world(panda.forward_kinematics(driver.joint_state()))
    assert np.allclose(world, driver.ee_pose(), atol=1e-9)


def test_ik_round_trip_on_the_kitchen_model(adopted):
    panda, _, driver = adopted
    low, high = driver.joint_limits()
    rng = np.random.default_rng(3)
    worst = (0.0, 0.0)
    for _ in range(20):
        q = rng.uniform(low + 0.2 * (high - low), high - 0.2 * (high - low))
        target = panda.forward_kinematics(q)  # reachable by construction
        solution = panda.solve_ik(target)
        assert np.all(solution >= low - 1e-9) and np.all(solution <= high + 1e-9)
        dp, dr = pose_error(panda.forward_kinematics(solution), target)
        worst = (max(worst[0], dp), max(worst[1], dr))
    assert worst[0] <= 0.002 and worst[1] <= 1.0
    # deterministic: the same call gives the same joints
    assert np.array_equal(panda.solve_ik(target), panda.solve_ik(target))


def test_unreachable_pose_is_a_named_error(adopted):
    panda, _, _ = adopted
    far = np.eye(4)
    far[:3, 3] = [1.5, 0.0, 0.5]
    with pytest.raises(UnreachableError, match=r"kitchen Franka IK: .* mm / .* deg off"):
        panda.solve_ik(far)


def test_driver_moves_the_flange_to_a_commanded_pose(adopted):
    _, host, driver = adopted
    target = driver.ee_pose()
    target[:3, 3] += [0.05, -0.08, -0.1]
    driver.command_pose(target)
    for _ in range(40):
        driver.step()
    dp, dr = pose_error(driver.ee_pose(), target)
    assert dp < 0.001 and dr < 0.2, (dp, dr)


def test_driver_holds_the_arm_against_gravity(adopted):
    """With no command the arm stays where the reset put it (a bare position target sags 11 mm in 30 steps)."""
    _, _, driver = adopted
    start = driver.ee_pose()
    for _ in range(30):
        driver.step()
    dp, dr = pose_error(driver.ee_pose(), start)
    assert dp < 0.0005 and dr < 0.1, (dp, dr)


def grasp_flange(panda: PandaEmbodiment, centre: np.ndarray, standoff: float) -> np.ndarray:
    """The flange pose that puts the gripper frame ``standoff`` short of ``centre``, approaching along world +y,
    closing along world x."""
    gripper = np.eye(4)
    gripper[:3, :3] = np.column_stack([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])
    gripper[:3, 3] = centre - standoff * gripper[:3, 2]
    return gripper @ np.linalg.inv(panda.flange_from_gripper())


def test_driver_closes_on_a_box_and_holds_it():
    panda = kitchen_panda()
    host = KitchenHost(box=True)
    driver = panda.connect(host, SLOT)
    try:
        for standoff, steps in ((0.1, 80), (0.0, 40)):
            driver.command_pose(grasp_flange(panda, BOX_CENTRE, standoff))
            for _ in range(steps):
                driver.step()
        assert not driver.is_holding()  # open: the fingers straddle the box without touching it
        driver.command_gripper(0.0)
        for _ in range(20):
            driver.step()
        assert driver.is_holding()
        assert driver.finger_opening() == pytest.approx(0.03, abs=0.004)
    finally:
        panda.close()


def test_collision_query_sees_the_box_and_leaves_the_live_data():
    panda = kitchen_panda()
    host = KitchenHost(box=True)
    driver = panda.connect(host, SLOT)
    try:
        assert driver.collision_free(driver.joint_state())
        inside = panda.solve_ik(driver.placement().to_base(grasp_flange(panda, BOX_CENTRE, -0.06)))
        before = host.data.qpos.copy()
        assert not driver.collision_free(inside)  # the hand in the box
        assert np.array_equal(host.data.qpos, before)
    finally:
        panda.close()


class EmptyWorld(MuJoCoHost):
    """A floor, for a Panda inserted after the kitchen one was adopted."""

    def __init__(self) -> None:
        self._spec = mujoco.MjSpec()
        self._spec.compiler.degree = False
        self._spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[2, 2, 0.1])
        self._model = self._data = None

    def compile(self) -> None:
        self._model = self._spec.compile()
        self._data = mujoco.MjData(self._model)

    spec = property(lambda self: self._spec)
    model = property(lambda self: self._model)
    data = property(lambda self: self._data)
    control_dt = property(lambda self: 0.02)

    def step(self) -> None:
        mujoco.mj_step(self._model, self._data, nstep=10)


def test_arm_model_picks_the_kinematics_and_refuses_the_other_robots_slot(adopted):
    """IK and FK are the arm_model's, a pure choice of the parameters: the kitchen Franka's agree with the adopted
    robot; the URDF's (the default) disagree there by more than 10 degrees; each refuses the other robot's slot."""
    panda, host, driver = adopted
    home = np.asarray(km.HOME)
    assert np.allclose(panda.forward_kinematics(home), driver.placement().to_base(driver.ee_pose()), atol=1e-9)
    urdf = PandaEmbodiment()
    try:
        assert pose_error(urdf.forward_kinematics(home), driver.placement().to_base(driver.ee_pose()))[1] > 10
        with pytest.raises(ConfigError, match="arm_model=kitchen-franka"):
            urdf.connect(KitchenHost(), SLOT)
        world = EmptyWorld()
        slot = RobotSlot(Support(Simulator.MUJOCO, Meeting.INSERT), np.eye(4))
        with pytest.raises(ConfigError, match="arm_model=urdf"):
            panda.insert(world, slot)
        urdf.insert(world, slot)
        world.compile()
        inserted = urdf.connect(world, slot)
        assert np.allclose(urdf.forward_kinematics(inserted.joint_state()), inserted.ee_pose(), atol=1e-5)
    finally:
        urdf.close()


HANDLES = {"slide_site": 0.0, "light_site": 0.0, "hinge_site2": 0.0, "knob2_site": 0.0, "microhandle_site": 0.3}
"""Handle sites the default base reaches head-on (the approach horizontal into the handle's face, turned by the
part's yaw: the microwave stands turned 0.3 rad), jaw closing horizontally."""


def head_on(host: KitchenHost, site: str, yaw: float) -> np.ndarray:
    gripper = np.eye(4)
    c, s = np.cos(yaw), np.sin(yaw)
    gripper[:3, :3] = np.column_stack([[c, s, 0.0], [0.0, 0.0, -1.0], [-s, c, 0.0]])
    gripper[:3, 3] = host.data.site_xpos[host.model.site(site).id]
    return gripper


def test_handles_reachable_from_the_default_base(adopted):
    """The base is not moved: every task handle is reached head-on, but the left hinge door's (hinge_site1, 1.01 m
    from the shoulder) is not."""
    panda, host, driver = adopted
    to_flange = np.linalg.inv(panda.flange_from_gripper())
    for site, yaw in HANDLES.items():
        target = driver.placement().to_base(head_on(host, site, yaw) @ to_flange)
        dp, dr = pose_error(panda.forward_kinematics(panda.solve_ik(target)), target)
        assert dp <= 0.002 and dr <= 1.0, site
    with pytest.raises(UnreachableError, match="mm / "):
        panda.solve_ik(driver.placement().to_base(head_on(host, "hinge_site1", 0.0) @ to_flange))


def test_batched_chain_matches_mujoco_fk(adopted):
    """The IK's arm-only chain is the kitchen model's kinematics: its FK agrees with MuJoCo's FK of the whole kitchen
    model, and its Jacobian with finite differences of that FK."""
    panda, _, driver = adopted
    kinematics = panda.kitchen_kinematics
    low, high = driver.joint_limits()
    joints = np.random.default_rng(7).uniform(low, high, size=(10, 7))
    flanges, jacobians = kinematics.chain.forward(joints)
    for q, flange, jac in zip(joints, flanges, jacobians, strict=True):
        assert np.allclose(flange, panda.forward_kinematics(q), atol=1e-9)
        for k in range(7):
            dq = np.zeros(7)
            dq[k] = 1e-6
            moved = panda.forward_kinematics(q + dq)
            velocity = (moved[:3, 3] - flange[:3, 3]) / 1e-6
            assert np.allclose(jac[:3, k], velocity, atol=1e-4), k


def test_ik_step_frees_the_redundant_joints_from_a_limit(adopted):
    """At a joint limit the DLS step leaves that joint out and solves with the other six, so one linearised step
    achieves more of the wanted motion than the plain step clipped at the limit (which assumed the stuck joint moves),
    and the stuck joint does not move past its limit."""
    panda, _, driver = adopted
    kinematics = panda.kitchen_kinematics
    low, high = driver.joint_limits()
    rng = np.random.default_rng(11)
    gains = []
    for _ in range(10):
        q = rng.uniform(low + 0.2 * (high - low), high - 0.2 * (high - low))
        k = int(rng.integers(0, 7))
        q[k] = high[k]
        _, jac = kinematics.chain.forward(q[None])
        wanted = 0.02 * jac[0, :, k] / np.linalg.norm(jac[0, :3, k])  # a motion the stuck joint alone would give
        limited = kinematics._limited_step(q[None], jac, wanted[None])[0]
        plain = np.linalg.lstsq(jac[0], wanted, rcond=None)[0]
        clipped = np.clip(q + plain, low, high) - q
        assert limited[k] == 0.0
        gains.append(np.linalg.norm(jac[0] @ clipped - wanted) - np.linalg.norm(jac[0] @ limited - wanted))
    assert np.median(gains) > 0, gains
