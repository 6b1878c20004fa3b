"""The closed loop: plan -> execute -> check success; replan from the current observation when a plan ends without
success, up to ``max_replans`` times; every environment step of every plan counts toward the episode cap.

An episode ends in one of three statuses. ``success`` and ``failure`` are the robot's; ``error`` is a fault of data,
config or code (a backend raised something that is not a planning outcome, see
:func:`partflow.errors.is_planning_outcome`): the episode stops at once, names the backend, and counts as no success.
"""

from __future__ import annotations

import time
import traceback
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

from partflow.config import ResolvedConfig
from partflow.errors import BackendError, ConfigError, is_planning_outcome
from partflow.execution import ExecutionOutcome, ExecutionPolicy
from partflow.guard import running
from partflow.interfaces import Scene
from partflow.planner import PlannerOptions
from partflow.reach import Reach
from partflow.session import Backends
from partflow.types import Plan


@dataclass
class EpisodeResult:
    """One episode's record in ``results.json``."""

    task: str
    camera: str
    seed: int
    success: bool
    replans: int
    """Plans made after the first one."""
    steps: int
    timings: dict[str, float]
    """Seconds per stage, summed over the episode's plans ('segment', 'generate', 'track', 'lift', 'fit', 'grasp',
    'ik', 'execute')."""
    plan_timings: list[dict[str, float]] = field(default_factory=list)
    """Seconds per stage of each plan."""
    attempts: list[dict[str, Any]] = field(default_factory=list)
    """Per plan: how execution ended, reliability and warnings, or the planning outcome that stopped it."""
    wall_s: float = 0.0
    status: Literal["success", "failure", "error"] = "failure"
    error: dict[str, str] | None = None
    """For ``status == "error"``: the role, backend and distribution that raised, the exception type and message."""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def errored(cls, task: str, camera: str, seed: int, exc: BaseException, *, steps: int = 0,
                attempts: list[dict[str, Any]] | None = None, timings: dict[str, float] | None = None,
                plan_timings: list[dict[str, float]] | None = None, wall_s: float = 0.0) -> EpisodeResult:
        """The record of an episode that an error stopped (``attempts`` so far; the last is the one that erred)."""
        attempts = attempts or []
        return cls(task=task, camera=camera, seed=seed, success=False, replans=max(0, len(attempts) - 1), steps=steps,
                   timings=timings or {}, plan_timings=plan_timings or [], attempts=attempts, wall_s=wall_s,
                   status="error", error=describe_error(exc))


def describe_error(exc: BaseException) -> dict[str, str]:
    """What a results record keeps of an error: who raised it (when a backend did), its type, message and traceback."""
    named = isinstance(exc, BackendError)
    cause = exc.cause if named else exc
    return {"role": exc.role if named else "", "backend": exc.backend if named else "",
            "distribution": exc.distribution if named else "", "type": type(cause).__name__, "message": str(exc),
            "traceback": "".join(traceback.format_exception(cause, limit=-6))}


def run_episode(backends: Backends, config: ResolvedConfig, scene: Scene, task: str, camera: str, seed: int,
                max_replans: int = 10, max_steps: int | None = None,
                on_plan: Callable[[int, Plan], None] | None = None,
                on_step: Callable[[int], None] | None = None) -> EpisodeResult:
    """Run one closed-loop episode of ``task`` on ``scene``, already reset with ``seed`` and holding the
    embodiment's robot; ``on_plan(attempt, plan)`` is called with every plan before it is executed, ``on_step(n)``
    after every control step (for pictures)."""
    if backends.embodiment is None:
        raise ConfigError("closed-loop execution needs an [embodiment] in the config")
    cap = max_steps if max_steps is not None else scene.max_steps
    start = time.perf_counter()
    backends.bind_scene(scene)
    with running(backends.suite):
        driver = scene.driver
        placement = driver.placement()
    reach = Reach(backends.embodiment, placement)
    with running(backends.embodiment):
        profile = backends.embodiment.execution_profile()
        max_width = backends.embodiment.gripper_model().max_width
    policy = ExecutionPolicy(driver, reach, profile, max_width, judge=scene.success,
                             motion_planner=backends.motion_planner, on_step=on_step)
    steps = 0
    success = False
    totals: dict[str, float] = {}
    plan_timings: list[dict[str, float]] = []
    attempts: list[dict[str, Any]] = []
    for attempt in range(max_replans + 1):
        # a fresh seed per attempt: a replan from the same state draws other query points and RANSAC samples
        failed_grasps = sum(ExecutionOutcome(a["outcome"]).grasp_failed for a in attempts if "outcome" in a)
        timings: dict[str, float] = {}
        record: dict[str, Any] = {"attempt": attempt}
        attempts.append(record)
        plan_timings.append(timings)
        try:
            options = PlannerOptions(**{**asdict(config.planner), "seed": config.planner.seed + attempt})
            planner = backends.planner(config, options)
            with running(backends.suite):
                observation = scene.observe(camera)
            plan: Plan = planner.plan(observation, scene.task, placement=placement, grasp_rank_offset=failed_grasps)
            timings.update(plan.timings)
            if on_plan is not None:
                try:
                    on_plan(attempt, plan)
                except Exception as exc:  # noqa: BLE001 - a picture that fails must not fail the episode
                    record["on_plan_error"] = f"{type(exc).__name__}: {exc}"
            record.update(reliable=plan.reliable, warnings=plan.warnings[:5], grasp_kind=plan.grasp and plan.grasp.kind)
            t0 = time.perf_counter()
            with running(backends.embodiment):  # the embodiment's driver, under the one execution policy
                result = policy.execute(plan, cap - steps)
            timings["execute"] = time.perf_counter() - t0
            if result.transit is not None:
                timings["transit"] = result.transit.planning_s
            steps += result.steps
            record.update(result.to_record())
            with running(backends.suite):
                success = result.success or scene.success()
        except Exception as exc:  # noqa: BLE001 - sorted by type: an outcome is a failure, anything else an error
            if not is_planning_outcome(exc):
                _add(totals, timings)
                return EpisodeResult.errored(task, camera, seed, exc, steps=min(steps, cap), attempts=attempts,
                                             timings=totals, plan_timings=plan_timings,
                                             wall_s=time.perf_counter() - start)
            record.update(error=f"{type(exc).__name__}: {exc}")
            steps += 1  # a failed plan costs the loop a step, so a scene that always fails cannot loop forever
        _add(totals, timings)
        if success or steps >= cap:
            break
    return EpisodeResult(task=task, camera=camera, seed=seed, success=bool(success),
                         replans=len(attempts) - 1, steps=min(steps, cap), timings=totals, plan_timings=plan_timings,
                         attempts=attempts, wall_s=time.perf_counter() - start,
                         status="success" if success else "failure")


def _add(totals: dict[str, float], timings: dict[str, float]) -> None:
    for k, v in timings.items():
        totals[k] = totals.get(k, 0.0) + v

