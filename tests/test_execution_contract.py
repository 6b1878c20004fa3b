"""The execution contract of the core (partflow.robots, partflow.end_effector, partflow.execution): named errors for
unsupported pairs and malformed slots, grasp variants from the end effector's facts, extensible grasp kinds, and the
one ExecutionPolicy driving a small kinematic robot written here (a point-mass flange that moves toward its command
by at most a speed per step and stops at obstacles), directly and through the closed loop.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from partflow.closed_loop import run_episode
from partflow.config import resolve_config
from partflow.end_effector import EndEffectorFacts, grasp_variants
from partflow.errors import InputError, UnreachableError
from partflow.execution import ExecutionOutcome, ExecutionPolicy, ExecutionProfile
from partflow.interfaces import Embodiment, GraspDetector, GripperModel, Scene, Segmenter, Suite, Tracker, VideoGenerator
from partflow.reach import Reach
from partflow.registry import BackendRegistry
from partflow.robots import (
    Meeting,
    RobotDriver,
    RobotPlacement,
    RobotSlot,
    Simulator,
    Support,
    UnsupportedPairError,
    Workspace,
    check_support,
)
from partflow.session import Backends
from partflow.types import (
    GRASP_KINDS,
    CameraIntrinsics,
    Grasp,
    GraspKind,
    Observation,
    PartMask,
    Plan,
    PlanEvidence,
    ReachResult,
    RGBDVideo,
    SceneFlow,
    Tracks,
    register_grasp_kind,
)

DOWN = np.diag([1.0, -1.0, -1.0])
"""A gripper frame whose approach (+z) points down the world z axis."""
WORKSPACE = Workspace((-0.5, -0.5, 0.0), (0.5, 0.5, 0.8))
START = (0.0, 0.0, 0.5)
GRASP_A = (-0.1, 0.0, 0.3)
"""A grasp whose approach column is blocked 6 cm above it."""
GRASP_B = (0.1, 0.0, 0.3)
"""A grasp the hand can get to."""
OBSTACLE = ((-0.13, -0.03, 0.33), (-0.07, 0.03, 0.36))


def pose(xyz: tuple[float, float, float], rotation: np.ndarray = DOWN) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = rotation, xyz
    return out


# ----------------------------------------------------------------------------------------------------------------------
# the kinematic robot


class PointDriver(RobotDriver):
    """A point-mass flange in the world frame: each step it moves toward its command by at most ``speed`` metres
    (orientation follows the command at once) and stays where it is when the move would enter an obstacle box; the
    gripper takes its commanded width on the next step. It holds ``part`` when closed within 1 cm of it."""

    def __init__(self, start: tuple[float, float, float], part: tuple[float, float, float],
                 obstacles: tuple = (), speed: float = 0.01) -> None:
        self.pose = pose(start)
        self.target = self.pose.copy()
        self.part = np.asarray(part, float)
        self.obstacles = [(np.asarray(lo, float), np.asarray(hi, float)) for lo, hi in obstacles]
        self.speed = speed
        self.width = self.width_command = 0.08
        self.steps = 0

    def placement(self) -> RobotPlacement:
        return RobotPlacement(np.eye(4), WORKSPACE)

    def ee_pose(self) -> np.ndarray:
        return self.pose.copy()

    def command_pose(self, pose: np.ndarray) -> None:
        self.target = np.array(pose, float)

    def command_gripper(self, width: float) -> None:
        self.width_command = float(width)

    def joint_state(self) -> np.ndarray:
        return self.pose[:3, :].ravel()

    def step(self) -> None:
        here, goal = self.pose[:3, 3], self.target[:3, 3]
        move = goal - here
        distance = float(np.linalg.norm(move))
        nxt = goal if distance <= self.speed else here + move * self.speed / distance
        if not any(np.all(nxt >= lo) and np.all(nxt <= hi) for lo, hi in self.obstacles):
            self.pose[:3, 3] = nxt
        self.pose[:3, :3] = self.target[:3, :3]
        self.width = self.width_command
        self.steps += 1

    def is_holding(self) -> bool:
        return self.width == 0.0 and bool(np.linalg.norm(self.pose[:3, 3] - self.part) < 0.01)


class PointArm(Embodiment):
    """The point-mass robot's kinematics: joints are the flange pose's top three rows; it reaches 1 m from its base."""

    def end_effector(self) -> EndEffectorFacts:
        return EndEffectorFacts(approach_distance_m=0.1)

    def gripper_model(self) -> GripperModel:
        return GripperModel(0.08, 0.04, (((-0.045, 0.0, -0.02), (0.005, 0.01, 0.02)),
                                         ((0.045, 0.0, -0.02), (0.005, 0.01, 0.02))))

    def flange_from_gripper(self) -> np.ndarray:
        return np.eye(4)

    def solve_ik(self, flange_pose: np.ndarray, initial: np.ndarray | None = None) -> np.ndarray:
        if np.linalg.norm(flange_pose[:3, 3]) > 1.0:
            raise UnreachableError(f"{np.linalg.norm(flange_pose[:3, 3]):.2f} m from the base (reach 1 m)")
        return np.asarray(flange_pose[:3, :], float).ravel()

    def forward_kinematics(self, joints: np.ndarray) -> np.ndarray:
        out = np.eye(4)
        out[:3, :] = np.asarray(joints, float).reshape(3, 4)
        return out


def holding_at(driver: PointDriver, where: tuple[float, float, float]):
    """A judge from the robot's state: solved once the closed hand holds the part at ``where``."""
    return lambda: driver.is_holding() and bool(np.linalg.norm(driver.pose[:3, 3] - np.asarray(where)) < 0.01)


# ----------------------------------------------------------------------------------------------------------------------
# plans built from real partflow types


def make_plan(trajectory: np.ndarray, grasp: Grasp, arm: Embodiment, placement: RobotPlacement,
              unreachable_from: int | None = None) -> Plan:
    """A plan of ``trajectory`` (n, 4, 4) with the reach the planner would record (IK of the pre-grasp and every
    waypoint; ``unreachable_from`` marks waypoints from there on as unreachable)."""
    n = len(trajectory)
    reach = Reach(arm, placement)
    flange = reach.flange_trajectory(trajectory)
    standoff = arm.end_effector().approach_distance_m
    pre = flange[0].copy()
    pre[:3, 3] -= standoff * trajectory[0][:3, 2]
    joints: list[np.ndarray | None] = [reach.solve(p) for p in flange]
    failure = ""
    if unreachable_from is not None:
        joints[unreachable_from:] = [None] * (n - unreachable_from)
        failure = f"waypoint {unreachable_from} of {n}: out of reach"
    k = CameraIntrinsics(4.0, 4.0, 2.0, 2.0, 4, 4)
    video = RGBDVideo(np.zeros((n, 4, 4, 3), np.uint8), np.ones((n, 4, 4), np.float32), k, np.eye(4))
    evidence = PlanEvidence(16, 16, 1, [1] * n, [1] * n, [1] * (n - 1), [1] * (n - 1), [0.0] * (n - 1), "test",
                            False, "test", True, n - 1)
    part_poses = np.stack([trajectory[i] @ np.linalg.inv(trajectory[0]) for i in range(n)])
    return Plan(task="test", part_poses=part_poses, trajectory=trajectory, grasp=grasp, fits=[],
                mask=PartMask(np.ones((4, 4), bool)), video=video,
                tracks=Tracks(np.zeros((n, 1, 2), np.float32), np.ones((n, 1), bool)),
                scene_flow=SceneFlow(np.zeros((n, 1, 3)), np.ones((n, 1), bool)), evidence=evidence,
                reach=ReachResult(joints, reach.solve(pre), standoff, 1, failure))


def policy(driver: PointDriver, arm: Embodiment, judge) -> ExecutionPolicy:
    return ExecutionPolicy(driver, Reach(arm, driver.placement()), ExecutionProfile(), arm.gripper_model().max_width,
                           judge=judge)


def carried(start: tuple[float, float, float], shift: tuple[float, float, float], frames: int = 6) -> np.ndarray:
    """A trajectory that carries a grasp at ``start`` by ``shift`` in ``frames - 1`` equal steps."""
    return np.stack([pose(tuple(np.asarray(start) + np.asarray(shift) * i / (frames - 1))) for i in range(frames)])


# ----------------------------------------------------------------------------------------------------------------------
# the policy against the kinematic robot


def test_a_plan_the_robot_can_follow_ends_in_success() -> None:
    arm, driver = PointArm(), PointDriver(START, GRASP_B)
    trajectory = carried(GRASP_B, (0.1, 0.0, 0.0))
    end = tuple(trajectory[-1][:3, 3])
    driver.part = np.asarray(end)  # the judge: the part held where the plan ends
    result = policy(driver, arm, lambda: driver.is_holding()).execute(
        make_plan(trajectory, Grasp(pose(GRASP_B), 0.03), arm, driver.placement()), budget=2000)
    assert result.outcome is ExecutionOutcome.SUCCESS and result.success
    assert result.steps == driver.steps and 0 < result.steps < 2000
    assert np.linalg.norm(driver.pose[:3, 3] - np.asarray(end)) < 0.01 and driver.width == 0.0
    assert result.to_record()["outcome"] == "success"


def test_a_blocked_hand_ends_stalled() -> None:
    arm, driver = PointArm(), PointDriver(START, GRASP_A, obstacles=(OBSTACLE,))
    plan = make_plan(carried(GRASP_A, (0.0, 0.0, 0.1)), Grasp(pose(GRASP_A), 0.03), arm, driver.placement())
    result = policy(driver, arm, holding_at(driver, GRASP_A)).execute(plan, budget=2000)
    assert result.outcome is ExecutionOutcome.STALLED and not result.success
    assert result.outcome.grasp_failed
    assert driver.pose[2, 3] > OBSTACLE[1][2], "the hand stayed above the obstacle"
    assert 0 < result.steps < 2000 and result.held is None, "it never closed"


def test_a_plan_with_an_incomplete_reach_ends_unreachable_without_a_step() -> None:
    arm, driver = PointArm(), PointDriver(START, GRASP_B)
    plan = make_plan(carried(GRASP_B, (0.1, 0.0, 0.0)), Grasp(pose(GRASP_B), 0.03), arm, driver.placement(),
                     unreachable_from=3)
    result = policy(driver, arm, holding_at(driver, GRASP_B)).execute(plan, budget=2000)
    assert result.outcome is ExecutionOutcome.UNREACHABLE and result.steps == 0 == driver.steps
    assert "3 of 6 waypoints reachable" in result.detail and result.outcome.grasp_failed


def test_the_step_budget_ends_execution() -> None:
    arm, driver = PointArm(), PointDriver(START, GRASP_B)
    plan = make_plan(carried(GRASP_B, (0.1, 0.0, 0.0)), Grasp(pose(GRASP_B), 0.03), arm, driver.placement())
    result = policy(driver, arm, holding_at(driver, GRASP_B)).execute(plan, budget=7)
    assert result.outcome is ExecutionOutcome.STEP_BUDGET and result.steps == 7 == driver.steps
    assert not result.outcome.grasp_failed


def test_a_pregrasp_outside_the_workspace_is_unreachable() -> None:
    """Without a planner's reach (plan.reach None) the policy asks the reach itself: the stand-off 10 cm above a
    grasp at z = 0.75 leaves the 0.8 m high workspace."""
    arm, driver = PointArm(), PointDriver(START, (0.1, 0.0, 0.75))
    high = pose((0.1, 0.0, 0.75))
    plan = make_plan(np.stack([high, high]), Grasp(high, 0.03), arm, RobotPlacement(np.eye(4)))
    plan.reach = None
    result = policy(driver, arm, lambda: False).execute(plan, budget=100)
    assert result.outcome is ExecutionOutcome.UNREACHABLE and not result.success
    assert result.detail.startswith("pre-grasp:") and "outside the workspace" in result.detail


# ----------------------------------------------------------------------------------------------------------------------
# the closed loop: a stalled grasp makes the replan try the next-ranked one


class _PartSegmenter(Segmenter):
    def segment(self, observation: Observation, task: str) -> PartMask:
        mask = np.zeros(observation.shape, bool)
        mask[5:11, 5:11] = True
        return PartMask(mask, source="square")


class _StillVideo(VideoGenerator):
    """A part that does not move: three copies of the observation."""

    def generate(self, observation: Observation, task: str, mask: PartMask) -> RGBDVideo:
        return RGBDVideo(np.repeat(observation.rgb[None], 3, axis=0), np.repeat(observation.depth[None], 3, axis=0),
                         observation.intrinsics, observation.world_from_camera, source="still")


class _StillTracks(Tracker):
    def track(self, video: RGBDVideo, queries: np.ndarray, mask: PartMask) -> Tracks:
        n = video.num_frames
        return Tracks(np.repeat(queries[None], n, axis=0), np.ones((n, len(queries)), bool), source="still")


class _TwoGrasps(GraspDetector):
    """Grasp A (blocked) ranked above grasp B."""

    def detect(self, part_points, scene_points, gripper, part_motion=None, viewpoint=None, body_points=None):
        return [Grasp(pose(GRASP_A), 0.03, 1.0, source="A"), Grasp(pose(GRASP_B), 0.03, 0.5, source="B")]


@dataclass
class _Box:
    """The scene's robot-facing state, rebuilt on every reset."""

    driver: PointDriver


class _PointScene(Scene):
    task = "pick the part"
    task_name = "pick"

    def __init__(self, driver_type: type[PointDriver] = PointDriver) -> None:
        self._box: _Box | None = None
        self._driver_type = driver_type

    @property
    def cameras(self) -> tuple[str, ...]:
        return ("top",)

    @property
    def max_steps(self) -> int:
        return 3000

    @property
    def driver(self) -> PointDriver:
        assert self._box is not None, "reset first"
        return self._box.driver

    def reset(self, seed: int) -> None:
        self._box = _Box(self._driver_type(START, GRASP_B, obstacles=(OBSTACLE,)))

    def observe(self, camera: str) -> Observation:
        return Observation(np.full((16, 16, 3), 90, np.uint8), np.ones((16, 16), np.float32),
                           CameraIntrinsics(16.0, 16.0, 8.0, 8.0, 16, 16), np.eye(4), camera=camera)

    def part_ids(self) -> np.ndarray:
        return np.array([1], np.int32)

    def success(self) -> bool:
        return holding_at(self.driver, GRASP_B)()


class _PointSuite(Suite):
    offers = (Support(Simulator.MUJOCO, Meeting.INSERT),)
    tasks = ("pick",)

    def make_scene(self, task: str, embodiment: Embodiment | None = None) -> Scene:
        return _PointScene()


def test_the_closed_loop_tries_the_next_grasp_after_a_stall() -> None:
    config = resolve_config({}, BackendRegistry())
    backends = Backends(_PartSegmenter(), _StillVideo(), _StillTracks(), _TwoGrasps(), PointArm(), suite=_PointSuite())
    scene = _PointScene()
    scene.reset(0)
    planned: list[str] = []
    result = run_episode(backends, config, scene, "pick", "top", 0, max_replans=2,
                         on_plan=lambda attempt, plan: planned.append(plan.grasp.source))
    assert [a.get("outcome") for a in result.attempts] == ["stalled", "success"], result.attempts
    assert planned == ["A", "B"], "the replan after the stall skips the grasp that stalled"
    assert result.status == "success" and result.success and result.replans == 1
    assert result.steps == scene.driver.steps


class _BrokenDriver(PointDriver):
    def step(self) -> None:
        raise ValueError("joint 3 has no actuator")


def test_a_driver_that_raises_while_executing_is_an_errored_episode_of_the_embodiment() -> None:
    config = resolve_config({}, BackendRegistry())
    backends = Backends(_PartSegmenter(), _StillVideo(), _StillTracks(), _TwoGrasps(), PointArm(), suite=_PointSuite())
    scene = _PointScene(_BrokenDriver)
    scene.reset(0)
    result = run_episode(backends, config, scene, "pick", "top", 0, max_replans=2)
    assert result.status == "error" and not result.success and len(result.attempts) == 1
    assert result.error["role"] == "embodiment" and result.error["type"] == "ValueError"
    assert "joint 3 has no actuator" in result.error["message"]


# ----------------------------------------------------------------------------------------------------------------------
# pairs, slots and workspaces


def test_an_unsupported_pair_names_both_sides() -> None:
    inserted, adopted = Support(Simulator.PYBULLET, Meeting.INSERT), Support(Simulator.MUJOCO, Meeting.ADOPT, "sawyer")
    assert check_support("embodiment 'arm'", (inserted, adopted), "suite 'table'", inserted) is inserted
    with pytest.raises(UnsupportedPairError) as err:
        check_support("embodiment 'arm'", (inserted,), "suite 'kitchen'", Support(Simulator.MUJOCO, Meeting.INSERT))
    message = str(err.value)
    for words in ("embodiment 'arm'", "suite 'kitchen'", "mujoco (inserted)", "pybullet (inserted)",
                  "partflow backends"):
        assert words in message, message
    with pytest.raises(UnsupportedPairError, match="nowhere .it declares no Support."):
        check_support("embodiment 'bare'", (), "suite 'metaworld'", adopted)
    with pytest.raises(UnsupportedPairError, match="mujoco .adopts sawyer."):
        check_support("embodiment 'arm'", (inserted,), "suite 'metaworld'", adopted)


def test_supports_slots_and_workspaces_are_validated() -> None:
    with pytest.raises(InputError, match="names a resident robot exactly when it adopts one"):
        Support(Simulator.MUJOCO, Meeting.ADOPT)
    with pytest.raises(InputError, match="names a resident robot exactly when it adopts one"):
        Support(Simulator.MUJOCO, Meeting.INSERT, robot="panda")
    insert = Support(Simulator.PYBULLET, Meeting.INSERT)
    with pytest.raises(InputError, match="needs its mount pose"):
        RobotSlot(insert)
    with pytest.raises(InputError, match="robot mount pose"):
        RobotSlot(insert, mount=np.full((4, 4), np.nan))
    with pytest.raises(InputError, match="has no mount pose"):
        RobotSlot(Support(Simulator.MUJOCO, Meeting.ADOPT, "sawyer"), mount=np.eye(4))
    assert np.array_equal(RobotSlot(insert, mount=pose((0.1, 0.0, 0.0))).mount[:3, 3], [0.1, 0.0, 0.0])
    with pytest.raises(InputError, match="above its high corner"):
        Workspace((0.0, 0.0, 1.0), (1.0, 1.0, 0.0))
    with pytest.raises(InputError, match="two finite xyz corners"):
        Workspace((0.0, 0.0), (1.0, 1.0))
    with pytest.raises(InputError, match="two finite xyz corners"):
        Workspace((0.0, 0.0, np.inf), (1.0, 1.0, 1.0))
    assert WORKSPACE.contains(np.array(START)) and not WORKSPACE.contains(np.array([0.0, 0.0, 0.9]))
    np.testing.assert_allclose(WORKSPACE.clip(np.array([0.9, -0.9, 0.4])), [0.5, -0.5, 0.4])
    placement = RobotPlacement(pose((1.0, 0.0, 0.0), np.eye(3)), WORKSPACE)
    np.testing.assert_allclose(placement.to_world(placement.to_base(pose(START)))[:3, 3], START)
    np.testing.assert_allclose(placement.to_base(pose(START))[:3, 3], [-1.0, 0.0, 0.5])


# ----------------------------------------------------------------------------------------------------------------------
# grasp variants and kinds


def test_grasp_variants_of_a_parallel_jaw_come_in_order() -> None:
    facts = EndEffectorFacts(0.1, grasp_turns=(0.0, np.pi), grasp_shallower_m=(0.0, 0.01, 0.02))
    grasp = Grasp(pose(GRASP_B), 0.03)
    variants = grasp_variants(grasp, facts)
    assert len(variants) == 6
    np.testing.assert_allclose(variants[0], grasp.pose)  # the detector's own pose first
    np.testing.assert_allclose(variants[1][:3, 0], -grasp.pose[:3, 0], atol=1e-12)  # then its half turn
    np.testing.assert_allclose(variants[1][:3, 2], grasp.pose[:3, 2], atol=1e-12)  # about the approach axis
    for i, depth in enumerate((0.0, 0.0, 0.01, 0.01, 0.02, 0.02)):  # then shallower, 1 cm back along the approach
        np.testing.assert_allclose(variants[i][:3, 3], grasp.pose[:3, 3] - depth * grasp.pose[:3, 2], atol=1e-12)


def test_grasp_variants_of_a_contact_offset_and_tilt() -> None:
    facts = EndEffectorFacts(0.1, contact_turns=(0.0, np.pi / 2), contact_offset_m=0.005, contact_tilt_deg=10.0)
    contact = Grasp(pose(GRASP_B), 0.0, kind="contact")
    variants = grasp_variants(contact, facts)
    assert len(variants) == (1 + 4) * 2 + 4
    np.testing.assert_allclose(variants[0], contact.pose)
    offsets = [np.linalg.norm(v[:3, 3] - contact.pose[:3, 3]) for v in variants[2:10]]
    np.testing.assert_allclose(offsets, 0.005, atol=1e-12)
    tilts = [np.degrees(np.arccos(np.clip(v[:3, 2] @ contact.pose[:3, 2], -1, 1))) for v in variants[10:]]
    np.testing.assert_allclose(tilts, 10.0, atol=1e-9)
    assert len(grasp_variants(contact, EndEffectorFacts(0.1))) == 1  # no facts, no variants: the pose itself


def test_a_registered_grasp_kind_becomes_valid_and_a_conflict_is_named() -> None:
    with pytest.raises(InputError, match="unknown grasp kind 'pinch'; known kinds: contact, grasp"):
        Grasp(np.eye(4), kind="pinch")
    pinch = GraspKind("pinch", closes=True, description="close two fingertips on a thin part")
    try:
        assert register_grasp_kind(pinch) is pinch
        assert register_grasp_kind(GraspKind("pinch", True, "close two fingertips on a thin part")) == pinch
        assert Grasp(np.eye(4), kind="pinch").closes
        with pytest.raises(InputError, match="grasp kind 'pinch' is already registered with another meaning"):
            register_grasp_kind(GraspKind("pinch", closes=False))
        with pytest.raises(InputError, match="grasp kind 'contact' is already registered"):
            register_grasp_kind(GraspKind("contact", closes=True))
    finally:
        GRASP_KINDS.pop("pinch", None)
    assert not Grasp(np.eye(4), kind="contact").closes and Grasp(np.eye(4)).closes


def test_a_profile_takes_the_fields_an_embodiments_params_name_and_the_overrides():
    import dataclasses

    from partflow.execution import ExecutionProfile

    @dataclasses.dataclass
    class Params:
        close_steps: int = 7
        stall_steps: int = 9
        grip_force_n: float = 40.0  # not a profile field

    profile = ExecutionProfile.from_params(Params(), stall_steps=3)
    assert profile.close_steps == 7 and profile.stall_steps == 3
    assert profile.approach_step_m == ExecutionProfile().approach_step_m  # unnamed fields keep the defaults


# ----------------------------------------------------------------------------------------------------------------------
# preshape: the embodiment's per-grasp hand configuration, carried by the plan's grasp to the driver


class _PreshapeDriver(PointDriver):
    """Records what the policy asked the hand to do, in order."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.hand_log: list[tuple[str, object]] = []

    def command_gripper(self, width: float) -> None:
        self.hand_log.append(("width", float(width)))
        super().command_gripper(width)

    def command_preshape(self, configuration: np.ndarray) -> None:
        self.hand_log.append(("preshape", np.asarray(configuration).tolist()))
        self.width_command = float(configuration[0])


class _PreshapingArm(PointArm):
    """Opens to the grasp's width plus 1 cm, as a one-joint 'hand configuration'."""

    def preshape(self, grasp: Grasp) -> np.ndarray | None:
        return np.array([grasp.width + 0.01])


def test_the_planner_puts_the_embodiments_preshape_on_the_chosen_grasp() -> None:
    from partflow.planner import Planner

    scene = _PointScene()
    scene.reset(0)
    observation = scene.observe("top")
    plain = Planner(_PartSegmenter(), _StillVideo(), _StillTracks(), _TwoGrasps(), PointArm()).plan(observation, "t")
    shaped = Planner(_PartSegmenter(), _StillVideo(), _StillTracks(), _TwoGrasps(), _PreshapingArm()).plan(
        observation, "t")
    assert plain.grasp.preshape is None
    np.testing.assert_allclose(shaped.grasp.preshape, [shaped.grasp.width + 0.01])
    assert shaped.grasp.to_dict()["preshape"] == pytest.approx([0.04])


def test_the_policy_opens_into_the_preshape_then_closes_from_it() -> None:
    arm, driver = _PreshapingArm(), _PreshapeDriver(START, GRASP_B)
    trajectory = carried(GRASP_B, (0.1, 0.0, 0.0))
    driver.part = trajectory[-1][:3, 3]
    grasp = Grasp(pose(GRASP_B), 0.03, preshape=arm.preshape(Grasp(pose(GRASP_B), 0.03)))
    result = policy(driver, arm, lambda: driver.is_holding()).execute(
        make_plan(trajectory, grasp, arm, driver.placement()), budget=2000)
    assert result.success
    assert driver.hand_log[:2] == [("preshape", pytest.approx([0.04])), ("width", 0.0)]
    # without a preshape the hand opens to the model's widest first
    driver = _PreshapeDriver(START, GRASP_B)
    driver.part = trajectory[-1][:3, 3]
    policy(driver, PointArm(), lambda: driver.is_holding()).execute(
        make_plan(trajectory, Grasp(pose(GRASP_B), 0.03), PointArm(), driver.placement()), budget=2000)
    assert driver.hand_log[:2] == [("width", 0.08), ("width", 0.0)]


def test_a_preshape_the_driver_cannot_take_is_a_named_error() -> None:
    from partflow.errors import ConfigError

    arm, driver = _PreshapingArm(), PointDriver(START, GRASP_B)
    grasp = Grasp(pose(GRASP_B), 0.03, preshape=np.array([0.04]))
    with pytest.raises(ConfigError, match="takes no hand preshape"):
        policy(driver, arm, lambda: False).execute(make_plan(carried(GRASP_B, (0.1, 0, 0)), grasp, arm,
                                                             driver.placement()), budget=100)


class _BadPreshapeArm(PointArm):
    def preshape(self, grasp: Grasp) -> np.ndarray | None:
        return np.array([[np.nan]])


def test_a_malformed_preshape_is_the_embodiments_error() -> None:
    from partflow.errors import PluginError
    from partflow.planner import Planner

    scene = _PointScene()
    scene.reset(0)
    with pytest.raises(PluginError, match="preshape"):
        Planner(_PartSegmenter(), _StillVideo(), _StillTracks(), _TwoGrasps(), _BadPreshapeArm()).plan(
            scene.observe("top"), "t")
