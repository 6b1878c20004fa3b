"""The planner end to end on real renders of the MuJoCo test scene, against the scene's ground-truth motion.

Acceptance of the core issue: hinge 60 deg, slide 15 cm, lift 10 cm + 45 deg turn, 8 frames. With Lucas-Kanade tracks
the part pose at the last frame is within 5 mm and 2 deg of the truth.
"""

from __future__ import annotations

from pathlib import Path

import mujoco  # noqa: F401
import numpy as np
import pytest

from partflow.config import load_config  # noqa: E402
from partflow.end_effector import EndEffectorFacts  # noqa: E402
from partflow.errors import PartLeftFrameError, PlanningError, UnreachableError  # noqa: E402
from partflow.geometry.rigid import pose_error  # noqa: E402
from partflow.interfaces import Embodiment, GripperModel  # noqa: E402
from partflow.planner import Planner, PlannerOptions  # noqa: E402
from partflow.session import build_backends, open_scene, plan_on_scene  # noqa: E402
from partflow.types import RGBDVideo, Tracks  # noqa: E402

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "testscene.toml"


def _plan(registry, *overrides):
    cfg = load_config(EXAMPLE, registry, list(overrides))
    backends = build_backends(cfg, registry)
    scene = open_scene(backends, cfg)
    plan, _ = plan_on_scene(backends, cfg, scene)
    return plan, scene, backends, cfg


def _last_frame_error(plan, scene):
    truth = scene.ground_truth_motion(plan.video.num_frames - 1)
    centre = np.median(plan.scene_flow.points[0][plan.scene_flow.valid[0]], axis=0)
    return pose_error(plan.part_poses[-1], truth[-1], reference_point=centre)


@pytest.mark.parametrize("task", ["hinge", "slide", "lift"])
@pytest.mark.parametrize("seed", [0, 1])
def test_lucas_kanade_recovers_the_last_pose_within_5mm_and_2deg(registry, task, seed):
    plan, scene, _, _ = _plan(registry, f"run.task={task}", f"run.seed={seed}")
    try:
        dt, dr = _last_frame_error(plan, scene)
        truth_angle = np.rad2deg(np.arccos(np.clip((np.trace(scene.ground_truth_motion(8)[-1][:3, :3]) - 1) / 2, -1, 1)))
    finally:
        scene.close()
    assert plan.reliable, plan.warnings
    assert plan.video.num_frames == 9 and plan.tracks.source == "lucas-kanade"
    assert dt < 0.005, f"{task}: {1000 * dt:.2f} mm"
    assert dr < 2.0, f"{task}: {dr:.2f} deg"
    # the motion really is the one named (so a no-motion answer could not pass)
    assert {"hinge": 60, "slide": 0, "lift": 45}[task] == pytest.approx(truth_angle, abs=1.0)
    assert set(plan.timings) >= {"segment", "generate", "track", "lift", "fit", "grasp"}
    assert all(c > 100 for c in plan.evidence.lifted_per_frame)


def test_no_motion_would_fail_the_same_check(registry):
    """Guard on the test itself: the identity motion is far outside the tolerance for every task."""
    for task in ("hinge", "slide", "lift"):
        plan, scene, _, _ = _plan(registry, f"run.task={task}")
        truth = scene.ground_truth_motion(8)[-1]
        centre = np.median(plan.scene_flow.points[0][plan.scene_flow.valid[0]], axis=0)
        scene.close()
        assert pose_error(np.eye(4), truth, centre)[0] > 0.05


def test_oracle_tracks_are_near_exact(registry):
    plan, scene, _, _ = _plan(registry, "run.task=lift", "tracker.name=oracle")
    dt, dr = _last_frame_error(plan, scene)
    scene.close()
    assert dt < 0.001 and dr < 0.3


def test_a_plan_on_too_few_points_is_flagged_unreliable(registry):
    plan, scene, _, _ = _plan(registry, "run.task=slide", "planner.num_queries=8", "planner.min_points=12")
    scene.close()
    assert not plan.reliable
    assert any("rests on" in w for w in plan.warnings)


class _FreezeTracker:
    """Loses every point after frame 1 at the image border, as when the part leaves the frame."""

    def __init__(self, inner, border: bool):
        self.inner, self.border = inner, border

    def track(self, video: RGBDVideo, queries, mask) -> Tracks:
        tracks = self.inner.track(video, queries, mask)
        vis = tracks.visible.copy()
        vis[2:] = False
        pts = tracks.points.copy()
        if self.border:
            pts[1, :, 0] = 0.5
        return Tracks(pts, vis, source="frozen")


@pytest.mark.parametrize(("border", "error"), [(True, PartLeftFrameError), (False, PlanningError)])
def test_lost_tracks_raise_a_named_error(registry, border, error):
    plan, scene, backends, cfg = _plan(registry)
    planner = Planner(backends.segmenter, backends.video_generator, _FreezeTracker(backends.tracker, border),
                      options=PlannerOptions(lost_tracks="cut"))
    with pytest.raises(error, match="frame 2"):
        planner.plan(scene.observe("front"), scene.task)
    scene.close()


def test_lost_tracks_fall_back_to_the_video_mask_translation(registry):
    """With tracks lost after frame 1, a video that carries part masks still gives a whole plan: the slide's
    translation is followed by the mask's centroid (the panel slides without turning)."""
    plan, scene, backends, cfg = _plan(registry, "run.task=slide")
    planner = Planner(backends.segmenter, backends.video_generator, _FreezeTracker(backends.tracker, False),
                      options=PlannerOptions())
    try:
        fallback = planner.plan(scene.observe("front"), scene.task)
        truth = scene.ground_truth_motion(fallback.video.num_frames - 1)
    finally:
        scene.close()
    assert fallback.evidence.frames_planned == fallback.video.num_frames - 1
    assert any("mask centroid" in n for n in fallback.evidence.notes)
    travel = np.linalg.norm(truth[-1][:3, 3])
    error = np.linalg.norm(fallback.part_poses[-1][:3, 3] - truth[-1][:3, 3])
    assert travel > 0.1 and error < 0.1 * travel, f"{1000 * error:.1f} mm off a {1000 * travel:.0f} mm slide"


class _ShortReach(Embodiment):
    """A floating gripper that follows a grasp only ``radius`` metres from where it took it (joints = the grasp's
    start and the current position), so every candidate's trajectory leaves its reach part of the way."""

    def __init__(self, radius: float):
        super().__init__(None)
        self.radius = radius

    def end_effector(self) -> EndEffectorFacts:
        return EndEffectorFacts(approach_distance_m=0.0)  # no stand-off: the reach is measured from the grasp

    def gripper_model(self) -> GripperModel:
        return GripperModel(max_width=0.08, finger_depth=0.04, finger_boxes=(((-0.045, 0, -0.02), (0.005, 0.01, 0.02)),
                                                                             ((0.045, 0, -0.02), (0.005, 0.01, 0.02))))

    def flange_from_gripper(self) -> np.ndarray:
        return np.eye(4)

    def solve_ik(self, flange_pose, initial=None):
        origin = flange_pose[:3, 3] if initial is None else initial[:3]
        if np.linalg.norm(flange_pose[:3, 3] - origin) > self.radius:
            raise UnreachableError(f"{np.linalg.norm(flange_pose[:3, 3] - origin):.3f} m from the grasp")
        return np.concatenate([origin, flange_pose[:3, 3]])

    def forward_kinematics(self, joints):
        pose = np.eye(4)
        pose[:3, 3] = joints[3:]
        return pose


def test_a_plan_stops_at_its_last_reachable_waypoint(registry):
    """The slide moves the panel 15 cm; an arm that follows 8.5 cm gets a shorter plan that says where it stops,
    not a plan with unreachable waypoints (nor none)."""
    plan, scene, backends, _ = _plan(registry, "run.task=slide", "tracker.name=oracle")
    detector = registry.get("grasp_detector", "antipodal").build()
    planner = Planner(backends.segmenter, backends.video_generator, backends.tracker, detector, _ShortReach(0.085))
    try:
        short = planner.plan(scene.observe("front"), scene.task)
    finally:
        scene.close()
    n = len(short.trajectory)
    assert PlannerOptions().min_plan_frames < n < len(plan.part_poses)
    assert short.reach.reachable_waypoints == n == len(short.part_poses) and short.reach.complete
    assert np.linalg.norm(short.trajectory[-1][:3, 3] - short.trajectory[0][:3, 3]) <= 0.085
    assert any("the plan stops at waypoint" in note for note in short.evidence.notes)


def _candidates_checked(options: PlannerOptions, candidates, steps) -> tuple[int, object]:
    """How many of ``candidates`` the reach search checks for an arm that follows 8.5 cm, and the chosen result."""
    from partflow.geometry.trajectory import apply_motion
    from partflow.reach import Reach

    arm = _ShortReach(0.085)
    planner = Planner(None, None, None, None, arm, options=options)
    checked = []
    original = planner._check_reach
    planner._check_reach = lambda trajectory, reach: checked.append(trajectory[0]) or original(trajectory, reach)
    _, _, result = planner._best_reachable(candidates, steps, apply_motion, Reach(arm))
    return len(checked), result


def test_reach_search_accepts_a_partly_reachable_grasp_and_skips_near_twins():
    """Every candidate's 4-frame, 12 cm slide leaves an 8.5 cm reach after 3 of its 5 waypoints: by default each is
    checked for a wholly reachable one; reach_accept_fraction 0.6 takes the first; skip_near_twins checks one of
    two grasps 5 mm apart with the same axes (and both of two grasps turned 90 deg apart)."""
    step = np.eye(4)
    step[0, 3] = 0.03
    steps = [step] * 4
    base = np.eye(4)
    twin = base.copy()
    twin[1, 3] = 0.005
    turned = base.copy()
    turned[:3, :3] = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    far = base.copy()
    far[2, 3] = 0.2
    candidates = [(None, base), (None, twin), (None, turned), (None, far)]
    count, result = _candidates_checked(PlannerOptions(), candidates, steps)
    assert count == 4 and result.reachable_waypoints == 3 and not result.complete
    count, result = _candidates_checked(PlannerOptions(reach_accept_fraction=0.6), candidates, steps)
    assert count == 1 and result.reachable_waypoints == 3
    count, _ = _candidates_checked(PlannerOptions(skip_near_twins=True), candidates, steps)
    assert count == 3  # the twin is skipped; the turned grasp and the far one are not


class _LowShelfArm(_ShortReach):
    """Reaches no flange pose above z = 0.1 m; counts its IK solves; keeps a 9 cm pre-grasp stand-off."""

    def __init__(self):
        super().__init__(radius=1.0)
        self.solves = 0

    def end_effector(self) -> EndEffectorFacts:
        return EndEffectorFacts(approach_distance_m=0.09)

    def solve_ik(self, flange_pose, initial=None):
        self.solves += 1
        if flange_pose[2, 3] > 0.1:
            raise UnreachableError(f"{flange_pose[2, 3]:.3f} m is above the shelf")
        return super().solve_ik(flange_pose, initial)


def test_grasp_pose_first_rejects_an_unreachable_grasp_with_one_solve_and_keeps_the_reachable_plan():
    """A grasp above the arm's reach costs one IK solve with grasp_pose_first instead of one per pre-grasp stand-off
    (4); a grasp approached from above (its stand-offs out of reach, the grasp itself reachable) and a wholly
    reachable one give the same result either way."""
    from partflow.geometry.trajectory import apply_motion
    from partflow.reach import Reach

    step = np.eye(4)
    step[0, 3] = 0.01
    steps = [step] * 4
    high, low = np.eye(4), np.eye(4)
    high[2, 3], low[2, 3] = 0.3, 0.05
    from_above = low.copy()
    from_above[2, 3] = 0.08
    from_above[:3, :3] = np.diag([1.0, -1.0, -1.0])  # approach (z axis) pointing down: stand-offs rise above 0.1 m
    results = {}
    for first in (False, True):
        for name, pose in (("high", high), ("from_above", from_above), ("low", low)):
            arm = _LowShelfArm()
            planner = Planner(None, None, None, None, arm, options=PlannerOptions(grasp_pose_first=first))
            _, _, result = planner._best_reachable([(None, pose)], steps, apply_motion, Reach(arm))
            results[first, name] = (arm.solves, result.reachable_waypoints, result.approach_distance_m,
                                    [None if j is None else j.tolist() for j in result.joints])
    assert results[False, "high"][0] == 4 and results[True, "high"][0] == 1
    assert results[False, "high"][1:] == results[True, "high"][1:]
    for name in ("from_above", "low"):
        assert results[False, name][1:] == results[True, name][1:], name
        assert results[True, name][1] == 5, name
    assert results[True, "from_above"][2] == 0.0 and results[True, "low"][2] == 0.09
