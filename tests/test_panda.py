"""The Panda embodiment in PyBullet and MuJoCo: IK round trips measured in each simulator, the unreachable error, the
hosts' collision queries, pose tracking and a grasp with each driver, and the support check.

The hosts here are small real worlds (a DIRECT PyBullet client; a MjSpec compiled with MuJoCo) with a floor, a
static box and a loose 4 cm cube, implementing the core's host ABCs as the tabletop suite's hosts do.
"""

from __future__ import annotations

import time

import mujoco
import numpy as np
import pybullet as pb
import pytest
from partflow_panda import model
from partflow_panda.embodiment import PandaEmbodiment
from partflow_panda.kinematics import pose_error
from partflow_panda.pybullet_driver import link_pose
from scipy.spatial.transform import Rotation

from partflow.errors import InputError, UnreachableError
from partflow.geometry.trajectory import densify
from partflow.robots import Meeting, MuJoCoHost, PyBulletHost, RobotSlot, Simulator, Support, UnsupportedPairError, check_support

BOX_CENTRE, BOX_HALF = (0.45, -0.35, 0.1), (0.06, 0.06, 0.1)
CUBE_CENTRE, CUBE_HALF = (0.5, 0.15, 0.02), 0.02
MOUNT = np.eye(4)
MOUNT[:3, :3] = Rotation.from_euler("z", 0.2).as_matrix()
MOUNT[:3, 3] = (-0.05, 0.03, 0.0)
DOWN = Rotation.from_euler("x", np.pi).as_matrix()
"""The flange pointing at the floor."""


class BulletWorld(PyBulletHost):
    """A DIRECT client: floor, a static box, a loose cube; 1/240 s physics, 8 steps per control step."""

    def __init__(self) -> None:
        c = self._client = pb.connect(pb.DIRECT)
        pb.setGravity(0, 0, -9.81, physicsClientId=c)
        pb.createMultiBody(0, pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=c), physicsClientId=c)
        box = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=BOX_HALF, physicsClientId=c)
        pb.createMultiBody(0, box, basePosition=BOX_CENTRE, physicsClientId=c)
        cube = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[CUBE_HALF] * 3, physicsClientId=c)
        self.cube = pb.createMultiBody(0.1, cube, basePosition=CUBE_CENTRE, physicsClientId=c)
        pb.changeDynamics(self.cube, -1, lateralFriction=1.0, physicsClientId=c)

    @property
    def client(self) -> int:
        return self._client

    @property
    def physics_steps(self) -> int:
        return 8

    @property
    def control_dt(self) -> float:
        return 8 / 240

    def step(self) -> None:
        for _ in range(self.physics_steps):
            pb.stepSimulation(physicsClientId=self._client)

    def cube_height(self) -> float:
        return pb.getBasePositionAndOrientation(self.cube, physicsClientId=self._client)[0][2]

    def close(self) -> None:
        pb.disconnect(self._client)


class MuJoCoWorld(MuJoCoHost):
    """A MjSpec world: floor, a static box, a loose cube; 2 ms physics, 16 steps per control step."""

    def __init__(self) -> None:
        self._spec = mujoco.MjSpec()
        self._spec.compiler.degree = False
        world = self._spec.worldbody
        world.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[2, 2, 0.1])
        world.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=list(BOX_HALF), pos=list(BOX_CENTRE))
        cube = world.add_body(name="cube", pos=list(CUBE_CENTRE))
        cube.add_freejoint()
        cube.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[CUBE_HALF] * 3, mass=0.1, friction=[1.0, 0.005, 0.0001])
        self._model = self._data = None

    def compile(self) -> None:
        self._model = self._spec.compile()
        self._data = mujoco.MjData(self._model)

    @property
    def spec(self):
        return self._spec

    @property
    def model(self):
        return self._model

    @property
    def data(self):
        return self._data

    @property
    def control_dt(self) -> float:
        return 16 * self._model.opt.timestep

    def step(self) -> None:
        mujoco.mj_step(self._model, self._data, nstep=16)

    def cube_height(self) -> float:
        return float(self._data.body("cube").xpos[2])

    def close(self) -> None:
        return None


WORLDS = {Simulator.PYBULLET: BulletWorld, Simulator.MUJOCO: MuJoCoWorld}


@pytest.fixture(scope="module")
def panda() -> PandaEmbodiment:
    embodiment = PandaEmbodiment()
    yield embodiment
    embodiment.close()


@pytest.fixture(params=[Simulator.PYBULLET, Simulator.MUJOCO], ids=str)
def scene(request, panda):
    """(host, driver) with the Panda inserted at MOUNT, as a suite's scene builds them."""
    host = WORLDS[request.param]()
    slot = RobotSlot(Support(request.param, Meeting.INSERT), MOUNT)
    panda.insert(host, slot)
    if isinstance(host, MuJoCoWorld):
        host.compile()
    yield host, panda.connect(host, slot)
    host.close()


def flange_in_host(host, driver, joints: np.ndarray) -> np.ndarray:
    """Set the arm joints in the host itself and read the flange link's world pose there."""
    if isinstance(host, BulletWorld):
        for j, v in zip(model.ARM_INDICES, joints, strict=True):
            pb.resetJointState(driver.body, j, float(v), physicsClientId=host.client)
        return link_pose(driver.body, model.FLANGE_INDEX, host.client)
    host.data.qpos[host.model.jnt_qposadr[[host.model.joint(f"panda/{n}").id for n in model.ARM_JOINTS]]] = joints
    mujoco.mj_kinematics(host.model, host.data)
    return driver.ee_pose()


def test_ik_round_trip_in_the_simulator(panda, scene):
    host, driver = scene
    k = panda.kinematics
    rng = np.random.default_rng(7)
    lo, hi = k.lower + 0.1 * (k.upper - k.lower), k.upper - 0.1 * (k.upper - k.lower)
    errors, times = [], []
    for _ in range(25):
        target = panda.forward_kinematics(rng.uniform(lo, hi))  # reachable by construction
        t0 = time.perf_counter()
        joints = panda.solve_ik(target)
        times.append(time.perf_counter() - t0)
        achieved = np.linalg.inv(MOUNT) @ flange_in_host(host, driver, joints)
        errors.append(pose_error(achieved, target))
    mm, deg = 1000 * np.max(errors, axis=0)[0], np.max(errors, axis=0)[1]
    assert mm <= 2.0 and deg <= 1.0, f"worst FK(IK) in {host.simulator}: {mm:.3f} mm / {deg:.3f} deg"
    assert np.median(times) < 0.05


def test_ik_is_deterministic_and_names_unreachable_poses(panda):
    target = np.eye(4)
    target[:3, :3] = DOWN
    target[:3, 3] = (0.45, 0.1, 0.2)
    first = panda.solve_ik(target)
    panda.solve_ik(panda.forward_kinematics(np.array([1.0, 0.5, -0.5, -1.5, 0.3, 2.0, 0.0])))
    np.testing.assert_array_equal(panda.solve_ik(target), first)
    far = target.copy()
    far[:3, 3] = (1.4, 0.0, 0.3)
    with pytest.raises(UnreachableError, match=r"Panda IK: no joints put the flange at \[1.4, 0.0, 0.3\].* mm /"):
        panda.solve_ik(far)
    with pytest.raises(InputError, match="finite 4x4"):
        panda.solve_ik(np.eye(3))


def test_collision_query_sees_the_box_and_restores_the_arm(panda, scene):
    host, driver = scene
    inside = np.eye(4)
    inside[:3, :3] = DOWN
    inside[:3, 3] = BOX_CENTRE
    q_inside = panda.solve_ik(np.linalg.inv(MOUNT) @ inside)
    before = driver.joint_state()
    assert not driver.collision_free(q_inside)
    assert driver.collision_free(np.asarray(model.READY))
    np.testing.assert_array_equal(driver.joint_state(), before)


def _move(driver, target: np.ndarray, settle: int = 15) -> float:
    """Screw-interpolate commands at the embodiment's own step sizes, hold, and return the final error in mm."""
    profile = driver.embodiment.execution_profile()
    for pose in densify(np.stack([driver.ee_pose(), target]), profile.move_step_m, profile.move_step_deg)[1:]:
        driver.command_pose(pose)
        driver.step()
    for _ in range(settle):
        driver.command_pose(target)
        driver.step()
    return 1000 * pose_error(driver.ee_pose(), target)[0]


def test_driver_tracks_a_commanded_pose(scene):
    host, driver = scene
    assert driver.placement().base_pose.tolist() == MOUNT.tolist()
    target = driver.ee_pose()
    target[:3, 3] += (0.1, 0.12, -0.15)
    target[:3, :3] = Rotation.from_euler("y", 0.4).as_matrix() @ target[:3, :3]
    mm = _move(driver, target)
    assert mm < 3.0, f"{host.simulator}: {mm:.2f} mm from the commanded pose"
    assert pose_error(driver.ee_pose(), target)[1] < 1.0


def test_driver_grasps_and_lifts_the_cube(panda, scene):
    host, driver = scene
    gripper = np.eye(4)
    gripper[:3, :3] = DOWN
    gripper[:3, 3] = CUBE_CENTRE
    flange = gripper @ np.linalg.inv(panda.flange_from_gripper())
    above = flange.copy()
    above[2, 3] += 0.1
    driver.command_gripper(panda.gripper_model().max_width)
    _move(driver, above)
    _move(driver, flange)
    driver.command_gripper(0.0)
    for _ in range(15):
        driver.step()
    assert driver.is_holding()
    _move(driver, above)
    assert host.cube_height() > CUBE_CENTRE[2] + 0.07
    driver.command_gripper(0.0)  # nothing between the fingers once the cube is dropped
    driver.home()
    driver.command_gripper(0.0)
    for _ in range(15):
        driver.step()
    assert not driver.is_holding()


def test_hand_facts_match_the_simulator(panda):
    """The canonical frame and finger boxes measured on the URDF's meshes agree with PyBullet's finger links."""
    host = BulletWorld()
    try:
        slot = RobotSlot(Support(Simulator.PYBULLET, Meeting.INSERT), MOUNT)
        panda.insert(host, slot)
        driver = panda.connect(host, slot)
        flange = link_pose(driver.body, model.FLANGE_INDEX, host.client)
        gripper_in_world = flange @ panda.flange_from_gripper()
        fingers = [np.linalg.inv(gripper_in_world) @ link_pose(driver.body, i, host.client)
                   for i in model.FINGER_INDICES]
    finally:
        host.close()
    width = panda.gripper_model().max_width
    # each finger link's origin sits on the closing axis, 4 cm out, the pads' inner faces width/2 from the centre
    assert fingers[0][0, 3] == pytest.approx(0.04, abs=1e-6) and fingers[1][0, 3] == pytest.approx(-0.04, abs=1e-6)
    assert 0.075 < width < 0.085
    boxes = panda.gripper_model().finger_boxes
    for side in (1, -1):  # the innermost face of each finger's boxes is its pad
        inner = min(side * c[0] - h[0] for c, h in boxes if side * c[0] > 0)
        assert inner == pytest.approx(width / 2, abs=1e-6)
    palm = panda.gripper_model().palm_boxes
    assert max(c[2] for c, _ in palm) < min(c[2] for c, _ in boxes) < 0 < max(c[2] + h[2] for c, h in boxes)


def test_support_is_declared_and_checked(registry):
    spec = registry.get("embodiment", "panda")
    embodiment = spec.build()
    assert isinstance(embodiment, PandaEmbodiment)
    for sim in (Simulator.PYBULLET, Simulator.MUJOCO):
        offered = Support(sim, Meeting.INSERT)
        assert check_support("panda", embodiment.supports, "tabletop", offered) == offered
    with pytest.raises(UnsupportedPairError, match="sapien"):
        check_support("panda", embodiment.supports, "tabletop", Support(Simulator.SAPIEN, Meeting.INSERT))
    with pytest.raises(UnsupportedPairError, match="metaworld-sawyer"):
        check_support("panda", embodiment.supports, "metaworld",
                      Support(Simulator.MUJOCO, Meeting.ADOPT, "metaworld-sawyer"))
    host = BulletWorld()
    try:
        with pytest.raises(UnsupportedPairError, match="runs on pybullet"):
            embodiment.insert(host, RobotSlot(Support(Simulator.MUJOCO, Meeting.INSERT), MOUNT))
    finally:
        host.close()
