"""The closed loop: plan -> execute -> check success; replan from the current observation when a plan ends without
success, up to ``max_replans`` times; every environment step of every plan counts toward the episode cap."""

from __future__ import annotations

import time
import traceback
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

from partflow.config import ResolvedConfig
from partflow.errors import ConfigError, PartflowError
from partflow.interfaces import Scene
from partflow.planner import PlannerOptions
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
    """Per plan: how execution ended, reliability and warnings, or the error that stopped planning."""
    wall_s: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def run_episode(backends: Backends, config: ResolvedConfig, scene: Scene, task: str, camera: str, seed: int,
                max_replans: int = 10, max_steps: int | None = None,
                on_plan: Callable[[int, Plan], None] | None = None) -> EpisodeResult:
    """Run one closed-loop episode of ``task`` on ``scene``, already reset with ``seed``; ``on_plan(attempt, plan)``
    is called with every plan before it is executed (for pictures)."""
    if backends.embodiment is None:
        raise ConfigError("closed-loop execution needs an [embodiment] in the config")
    cap = max_steps if max_steps is not None else int(getattr(scene, "max_steps", 500))
    start = time.perf_counter()
    backends.bind_scene(scene)
    steps = 0
    success = False
    totals: dict[str, float] = {}
    plan_timings: list[dict[str, float]] = []
    attempts: list[dict[str, Any]] = []
    for attempt in range(max_replans + 1):
        # a fresh seed per attempt: a replan from the same state draws other query points and RANSAC samples
        failed_grasps = sum(a.get("outcome") in ("stalled", "unreachable") for a in attempts)
        options = PlannerOptions(**{**asdict(config.planner), "seed": config.planner.seed + attempt,
                                    "grasp_rank_offset": config.planner.grasp_rank_offset + failed_grasps})
        planner = backends.planner(config, options)
        timings: dict[str, float] = {}
        record: dict[str, Any] = {"attempt": attempt}
        try:
            plan: Plan = planner.plan(scene.observe(camera), scene.task)
            timings.update(plan.timings)
            if on_plan is not None:
                try:
                    on_plan(attempt, plan)
                except Exception as exc:  # noqa: BLE001 - a picture that fails must not fail the episode
                    record["on_plan_error"] = f"{type(exc).__name__}: {exc}"
            record.update(reliable=plan.reliable, warnings=plan.warnings[:5], grasp_kind=plan.grasp and plan.grasp.kind)
            t0 = time.perf_counter()
            result = backends.embodiment.execute(scene, plan, cap - steps)
            timings["execute"] = time.perf_counter() - t0
            steps += result.steps
            record.update(steps=result.steps, outcome=result.reason, **result.details)
            success = result.success or scene.success()
        except PartflowError as exc:
            record.update(error=f"{type(exc).__name__}: {exc}")
            steps += 1  # a failed plan costs the loop a step, so a scene that always fails cannot loop forever
        except Exception as exc:  # noqa: BLE001 - a backend bug must not kill a whole benchmark run; it is recorded
            record.update(error=f"{type(exc).__name__}: {exc}", traceback=traceback.format_exc(limit=4))
            steps += 1
        for k, v in timings.items():
            totals[k] = totals.get(k, 0.0) + v
        plan_timings.append(timings)
        attempts.append(record)
        if success or steps >= cap:
            break
    return EpisodeResult(task=task, camera=camera, seed=seed, success=bool(success),
                         replans=len(attempts) - 1, steps=min(steps, cap), timings=totals, plan_timings=plan_timings,
                         attempts=attempts, wall_s=time.perf_counter() - start)

