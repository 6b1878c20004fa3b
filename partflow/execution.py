"""The one execution policy, written once against the driver's verbs (:class:`partflow.robots.RobotDriver`).

cross over (or a planned collision-free transit) -> stand off -> approach -> close (or keep closed to push) ->
follow the part's motion along screw segments, a little past the end -> release -> back off.

It stops on success, on the step budget, or when the hand stalls (lags its command and stops closing in). Every
number it moves by is the embodiment's :class:`ExecutionProfile`; every pose it can reach is asked of the
embodiment's IK through :class:`partflow.reach.Reach`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from enum import StrEnum
from typing import TYPE_CHECKING, Any

import numpy as np

from partflow.errors import PlanningError, UnreachableError
from partflow.geometry.trajectory import densify
from partflow.params import check_fields, count, nonnegative, positive
from partflow.robots import RobotDriver

if TYPE_CHECKING:
    from partflow.reach import Reach

MAX_PHASE_STEPS = 10_000


class ExecutionOutcome(StrEnum):
    """Why executing one plan ended."""

    SUCCESS = "success"
    PLAN_FINISHED = "plan finished"
    """The whole plan was executed and the task is not (yet) solved."""
    STALLED = "stalled"
    """The hand stopped short of its command: something the camera did not see is in the way, or the grasp slipped."""
    UNREACHABLE = "unreachable"
    """The pre-grasp or a waypoint is out of the embodiment's reach (or its transit found no path)."""
    STEP_BUDGET = "step budget"

    @property
    def grasp_failed(self) -> bool:
        """The grasp itself did not work out: a replan should try the next-ranked one."""
        return self in (ExecutionOutcome.STALLED, ExecutionOutcome.UNREACHABLE)


@dataclass(frozen=True)
class ExecutionProfile:
    """How an embodiment moves under the policy (its defaults come from the embodiment; steps are control steps)."""

    approach_step_m: float = positive(0.006)
    """Commanded motion per step on the final approach (slow, so the fingers do not knock the part away)."""
    move_step_m: float = positive(0.012)
    move_step_deg: float = positive(4.0, hi=180)
    follow_step_m: float = positive(0.008)
    """Commanded motion per step while following the part."""
    clearance_m: float = nonnegative(0.06)
    """Height above the pre-grasp (and the current hand) at which the hand crosses over the scene."""
    close_steps: int = count(12, hi=MAX_PHASE_STEPS)
    settle_steps: int = nonnegative(12, hi=MAX_PHASE_STEPS)
    arrive_steps: int = nonnegative(0, hi=MAX_PHASE_STEPS)
    """At the end of the plan, before settling, the last command is held for at most this many steps until the
    flange is within ``arrive_m`` / ``arrive_deg`` of it (an arm that lags its command would otherwise let go of a
    part short of where the video put it); 0 skips the wait."""
    arrive_m: float = positive(0.005)
    arrive_deg: float = positive(3.0, hi=180)
    release_steps: int = nonnegative(6, hi=MAX_PHASE_STEPS)
    push_lead_m: float = nonnegative(0.03)
    """For a contact, how far past the last waypoint the command leads along the push."""
    lead_frames: int = nonnegative(2, hi=MAX_PHASE_STEPS)
    """For a held part, how many times the last predicted motion step is repeated past the end of the plan."""
    stall_distance_m: float = positive(0.04)
    stall_speed_m: float = positive(0.002)
    stall_steps: int = count(25, hi=MAX_PHASE_STEPS)
    """Following stops as 'stalled' when the hand lags the command by stall_distance_m while moving less than
    stall_speed_m per step, for stall_steps steps in a row."""
    transit_joint_step_rad: float = positive(0.05)
    """Largest joint motion per step on a joint-space move to the pre-grasp (also the spacing of its collision
    checks)."""
    transit_settle_rad: float = positive(0.01)
    """After a planned transit the arm is held on its last joint target until every joint is this close to it..."""
    transit_settle_steps: int = count(200, hi=MAX_PHASE_STEPS)
    """...or for at most this many steps."""

    def __post_init__(self) -> None:
        check_fields(self)

    @classmethod
    def from_params(cls, params: Any, **overrides: Any) -> ExecutionProfile:
        """The profile an embodiment's parameters set: every field of the ``params`` dataclass named like a profile
        field (the rest keep the defaults above), then ``overrides``."""
        names = {f.name for f in fields(cls)}
        values = {f.name: getattr(params, f.name) for f in fields(params) if f.name in names}
        return cls(**{**values, **overrides})


@dataclass
class TransitRecord:
    """A joint-space transit, planned because the straight joint move to the pre-grasp collides. ``failure`` says
    why the motion planner found no path (the straight move was then taken); its planning time counts either way."""

    planning_s: float
    waypoints: int
    failure: str = ""
    steps: tuple[int, int] = (0, 0)
    """The control steps (first, last) the robot spent on the joint-space move to the pre-grasp."""


@dataclass
class ExecutionResult:
    """How executing one plan went."""

    steps: int
    """Control steps spent (they count toward the suite's episode cap)."""
    success: bool
    outcome: ExecutionOutcome
    detail: str = ""
    """For people: what was unreachable, where it stalled."""
    grasp_kind: str = ""
    held: bool | None = None
    """For a closing grasp, whether the end effector held something right after closing."""
    transit: TransitRecord | None = None

    def to_record(self) -> dict[str, Any]:
        out: dict[str, Any] = {"steps": self.steps, "outcome": self.outcome.value, "grasp_kind": self.grasp_kind}
        if self.detail:
            out["detail"] = self.detail
        if self.held is not None:
            out["held"] = self.held
        if self.transit is not None:
            out["transit"] = {"planning_s": self.transit.planning_s, "waypoints": self.transit.waypoints,
                              "steps": list(self.transit.steps),
                              **({"failure": self.transit.failure} if self.transit.failure else {})}
        return out


PathPlanner = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray, Callable[[np.ndarray], bool]], Any]


@dataclass
class _State:
    steps: int = 0
    success: bool = False
    lag_steps: int = 0
    last_hand: np.ndarray | None = None
    target: np.ndarray | None = None
    transit: TransitRecord | None = None
    held: bool | None = None
    events: list[str] = field(default_factory=list)


class _Stop(Exception):
    """Ends the sequence early with an outcome."""

    def __init__(self, outcome: ExecutionOutcome, detail: str = "") -> None:
        super().__init__(detail)
        self.outcome, self.detail = outcome, detail


class ExecutionPolicy:
    """Executes one plan with one driver. ``judge`` says whether the task is solved (checked after every step);
    ``motion_planner`` (a :class:`partflow.interfaces.MotionPlanner`) plans joint-space transits for drivers that
    offer them when the straight cross-over would collide; ``on_step`` is called after every step (pictures)."""

    def __init__(self, driver: RobotDriver, reach: Reach, profile: ExecutionProfile, max_width: float,
                 judge: Callable[[], bool], motion_planner: Any = None,
                 on_step: Callable[[int], None] | None = None) -> None:
        self.driver, self.reach, self.p = driver, reach, profile
        self.max_width = max_width
        self.judge, self.motion_planner, self.on_step = judge, motion_planner, on_step

    def execute(self, plan: Any, budget: int) -> ExecutionResult:
        """Run ``plan`` (a :class:`partflow.types.Plan` with a grasp) within ``budget`` steps."""
        if plan.grasp is None:
            raise PlanningError("execution needs a grasp (configure a [grasp_detector])")
        self.s, self.budget = _State(), budget
        kind = plan.grasp.kind
        if plan.reach is not None and not plan.reach.complete:
            return ExecutionResult(0, False, ExecutionOutcome.UNREACHABLE,
                                   f"{plan.reach.reachable_waypoints} of {len(plan.trajectory)} waypoints reachable: "
                                   f"{plan.reach.failure}", kind)
        try:
            self._sequence(plan)
            outcome, detail = ExecutionOutcome.PLAN_FINISHED, ""
        except _Stop as stop:
            outcome, detail = stop.outcome, stop.detail
        if not self.s.success and outcome is not ExecutionOutcome.STEP_BUDGET:
            # leave the scene at rest for the next observation: a part still held by the (unseen) hand would fall
            # or spring back in the next predicted future
            self._release()
        if self.s.success:
            outcome = ExecutionOutcome.SUCCESS
        return ExecutionResult(self.s.steps, self.s.success, outcome, detail, kind, self.s.held, self.s.transit)

    # one step ----------------------------------------------------------------------------------------------------------
    def _step(self, pose: np.ndarray) -> None:
        if self.s.steps >= self.budget:
            raise _Stop(ExecutionOutcome.STEP_BUDGET)
        self.s.target = pose
        self.driver.command_pose(pose)
        self._advance()

    def _advance(self) -> None:
        self.driver.step()
        self.s.steps += 1
        if self.on_step is not None:
            self.on_step(self.s.steps)
        self.s.success = self.judge() or self.s.success
        if self.s.success:
            raise _Stop(ExecutionOutcome.SUCCESS)

    def _command(self) -> np.ndarray:
        """The flange pose last commanded, or before this plan's first step the driver's :meth:`commanded_pose`."""
        return (self.s.target if self.s.target is not None else self.driver.commanded_pose()).copy()

    def _move(self, target: np.ndarray, step_m: float, check_stall: bool = False) -> None:
        """Screw-interpolate the command from where it is to ``target``."""
        for pose in densify(np.stack([self._command(), target]), step_m, self.p.move_step_deg)[1:]:
            self._step(pose)
            if check_stall and self._stalled(pose):
                raise _Stop(ExecutionOutcome.STALLED, "the hand stopped short of its command")

    def _stalled(self, command: np.ndarray) -> bool:
        """The hand lags the command by ``stall_distance_m`` and has stopped closing in on it for ``stall_steps``
        steps; a hand that lags while it still moves (a held part weighs on it) is not stalled."""
        hand = self.driver.ee_pose()[:3, 3]
        lag = float(np.linalg.norm(hand - command[:3, 3]))
        moved = np.inf if self.s.last_hand is None else float(np.linalg.norm(hand - self.s.last_hand))
        self.s.last_hand = hand
        stuck = lag > self.p.stall_distance_m and moved < self.p.stall_speed_m
        self.s.lag_steps = self.s.lag_steps + 1 if stuck else 0
        return self.s.lag_steps >= self.p.stall_steps

    def _hold(self, steps: int, pose: np.ndarray | None = None) -> None:
        pose = self._command() if pose is None else pose
        for _ in range(steps):
            self._step(pose)

    # the sequence ----------------------------------------------------------------------------------------------------
    def _sequence(self, plan: Any) -> None:
        flange = self.reach.flange_trajectory(plan.trajectory)
        approach = plan.trajectory[0][:3, 2]
        standoff = plan.reach.approach_distance_m if plan.reach is not None else self.reach.facts.approach_distance_m
        pre = flange[0].copy()
        pre[:3, 3] -= standoff * approach
        try:
            pre_joints = self.reach.solve(pre, None if plan.reach is None else plan.reach.pregrasp_joints)
        except UnreachableError as exc:
            raise _Stop(ExecutionOutcome.UNREACHABLE, f"pre-grasp: {exc}") from exc
        closes = plan.grasp.closes
        self._open(plan.grasp)
        self._transit(pre, pre_joints)
        self.s.lag_steps = 0
        self._move(flange[0], self.p.approach_step_m, check_stall=True)
        if np.linalg.norm(self.driver.ee_pose()[:3, 3] - flange[0][:3, 3]) > self.p.stall_distance_m:
            raise _Stop(ExecutionOutcome.STALLED, "the hand never got to the grasp pose")
        if closes:
            self.driver.command_gripper(0.0)
            self._hold(self.p.close_steps, flange[0])
            self.s.held = self.driver.is_holding()
        self.s.lag_steps = 0
        for pose in flange[1:]:
            self._move(pose, self.p.follow_step_m, check_stall=True)
        if len(flange) > 1:
            self._lead(flange, closes)
        self._arrive()
        self._hold(self.p.settle_steps)

    def _open(self, grasp: Any) -> None:
        """Before the transit: a contact closes the fingers; a grasp opens them into its preshape when the embodiment
        gave one, else to the widest."""
        if not grasp.closes:
            self.driver.command_gripper(0.0)
        elif grasp.preshape is not None:
            self.driver.command_preshape(grasp.preshape)
        else:
            self.driver.command_gripper(self.max_width)

    def _arrive(self) -> None:
        """Hold the last command until the flange is there (at most ``arrive_steps`` steps)."""
        target = self._command()
        for _ in range(self.p.arrive_steps):
            pose = self.driver.ee_pose()
            cos = (np.trace(pose[:3, :3].T @ target[:3, :3]) - 1) / 2
            off_deg = float(np.rad2deg(np.arccos(np.clip(cos, -1.0, 1.0))))
            if np.linalg.norm(pose[:3, 3] - target[:3, 3]) <= self.p.arrive_m and off_deg <= self.p.arrive_deg:
                return
            self._step(target)

    def _cross_over(self, pre: np.ndarray) -> list[np.ndarray]:
        """Rise, cross over above the pre-grasp, descend to it (the straight move)."""
        current = self._command()
        cross_z = max(current[2, 3], pre[2, 3]) + self.p.clearance_m
        workspace = self.reach.placement.workspace
        if workspace is not None:
            cross_z = min(cross_z, float(workspace.high[2]))
        up = current.copy()
        up[2, 3] = cross_z
        over = pre.copy()
        over[2, 3] = max(cross_z, pre[2, 3])
        return [up, over, pre]

    def _transit(self, pre: np.ndarray, pre_joints: np.ndarray) -> None:
        """To the pre-grasp. A joint-space driver moves its joints straight to the planned pre-grasp solution (the
        IK branch the plan's waypoints were solved on), through a motion planner's collision-free path when that
        straight move would collide; other drivers take the Cartesian cross-over (rise, cross, descend)."""
        if not self.driver.joint_space:
            for waypoint in self._cross_over(pre):
                self._move(waypoint, self.p.move_step_m)
            return
        start = self.driver.joint_state()
        path = np.stack([start, pre_joints])
        if self.motion_planner is not None and not self._joint_path_free(start, pre_joints):
            path = self._planned_path(start, pre_joints)
        first = self.s.steps + 1
        self._follow_joints(path)
        if self.s.transit is not None:
            self.s.transit.steps = (first, self.s.steps)
        self.s.target = pre

    def _joint_path_free(self, start: np.ndarray, goal: np.ndarray) -> bool:
        """Whether the straight joint move, checked in the host every ``transit_joint_step_rad``, touches nothing."""
        n = max(1, int(np.ceil(np.max(np.abs(goal - start)) / self.p.transit_joint_step_rad)))
        return all(self.driver.collision_free(start + (goal - start) * k / n) for k in range(1, n + 1))

    def _planned_path(self, start: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """The motion planner's collision-free path; when it finds none (the hand touches the part it just
        released, the pre-grasp sits within the collision margin) the straight move, which may still get through
        (a stall then ends the plan). The planning time is recorded either way."""
        lower, upper = self.driver.joint_limits()
        t0 = time.perf_counter()
        try:
            path = self.motion_planner.plan_path(start, goal, lower, upper, self.driver.collision_free)
        except PlanningError as exc:
            self.s.transit = TransitRecord(time.perf_counter() - t0, 0, f"{type(exc).__name__}: {exc}")
            return np.stack([start, goal])
        self.s.transit = TransitRecord(path.planning_s, len(path.waypoints))
        return np.asarray(path.waypoints, dtype=np.float64)

    def _follow_joints(self, path: np.ndarray) -> None:
        """Joint targets along ``path``, at most ``transit_joint_step_rad`` apart, then held until the arm is there."""
        previous = path[0]
        for q in path[1:]:
            n = max(1, int(np.ceil(np.max(np.abs(q - previous)) / self.p.transit_joint_step_rad)))
            for k in range(1, n + 1):
                self._joint_step(previous + (q - previous) * k / n)
            previous = q
        for _ in range(self.p.transit_settle_steps):  # the arm lags its joint targets: let it catch up
            if np.max(np.abs(self.driver.joint_state() - previous)) <= self.p.transit_settle_rad:
                break
            self._joint_step(previous)

    def _joint_step(self, joints: np.ndarray) -> None:
        if self.s.steps >= self.budget:
            raise _Stop(ExecutionOutcome.STEP_BUDGET)
        self.driver.command_joints(joints)
        self._advance()

    def _lead(self, flange: np.ndarray, closes: bool) -> None:
        """Carry on a little past the predicted end: the hand lags its command and the part lags the hand. A push
        leads along the stroke; a held part repeats the last predicted motion step (where the arm can reach)."""
        if not closes:
            push = flange[-1][:3, 3] - flange[0][:3, 3]
            if np.linalg.norm(push) < 1e-6:
                return
            lead = flange[-1].copy()
            lead[:3, 3] += self.p.push_lead_m * push / np.linalg.norm(push)
            self._move(lead, self.p.approach_step_m)
            return
        step = flange[-1] @ np.linalg.inv(flange[-2])
        pose = flange[-1]
        for _ in range(self.p.lead_frames):
            pose = step @ pose
            try:
                self.reach.solve(pose)
            except UnreachableError:
                return
            self._move(pose, self.p.follow_step_m, check_stall=True)

    def _release(self) -> None:
        try:
            self.driver.command_gripper(self.max_width)
            self._hold(self.p.release_steps)
            current = self._command()
            back = current.copy()
            back[:3, 3] -= 0.5 * self.reach.facts.approach_distance_m * (current[:3, :3]
                                                                         @ self.reach.flange_from_gripper[:3, 2])
            back[2, 3] += 0.03
            workspace = self.reach.placement.workspace
            if workspace is not None:
                back[2, 3] = min(back[2, 3], float(workspace.high[2]))
            self._move(back, self.p.move_step_m)
            self._hold(self.p.settle_steps)
        except _Stop:
            return
