"""The 2D-tracks motion fit of the paper's "w/o scene flow" ablation (partflow.geometry.reprojection) and the planner's
``motion_from = "optical-flow"``: points lifted from frame 0 only, each frame's motion from reprojecting them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from partflow.errors import InputError
from partflow.geometry.camera import project
from partflow.geometry.reprojection import fit_rigid_2d
from partflow.geometry.rigid import pose_error
from partflow.planner import PlannerOptions
from partflow.types import CameraIntrinsics

K = CameraIntrinsics(fx=300.0, fy=300.0, cx=160.0, cy=120.0, width=320, height=240)
WORLD_FROM_CAMERA = np.eye(4)  # the camera at the origin looking along +z: world = camera frame


def _box_surface(rng: np.random.Generator, n: int = 200) -> np.ndarray:
    """Points on three faces of a 10 x 8 x 6 cm box 0.6 m in front of the camera (a part seen as depth would be)."""
    half = np.array([0.05, 0.04, 0.03])
    pts = rng.uniform(-half, half, size=(n, 3))
    face = rng.integers(3, size=n)
    pts[np.arange(n), face] = -half[face]  # on the faces turned toward the camera
    return pts + [0.0, 0.0, 0.6]


def _motion(rotvec, translation) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    centre = np.array([0.0, 0.0, 0.6])
    out[:3, 3] = centre + np.asarray(translation) - out[:3, :3] @ centre
    return out


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(-0.3, 0.3), min_size=3, max_size=3), st.lists(st.floats(-0.06, 0.06), min_size=3, max_size=3),
       st.integers(0, 10_000))
def test_a_rigid_motion_is_recovered_from_the_pixels_of_frame_0s_points(rotvec, translation, seed):
    rng = np.random.default_rng(seed)
    points = _box_surface(rng)
    truth = _motion(rotvec, translation)
    pixels, _ = project(points @ truth[:3, :3].T + truth[:3, 3], K, WORLD_FROM_CAMERA)
    fit = fit_rigid_2d(points, pixels + rng.normal(0.0, 0.3, pixels.shape), K, WORLD_FROM_CAMERA)
    dt, dr = pose_error(fit.transform, truth, reference_point=points.mean(axis=0))
    # depth shows only through perspective scale: the translation along the view is the least certain part
    assert dt < 0.01 and dr < 1.5, (dt, dr)
    assert fit.num_inliers >= 0.95 * len(points)


def test_outlier_tracks_do_not_drag_the_fit():
    rng = np.random.default_rng(3)
    points = _box_surface(rng)
    truth = _motion([0.0, 0.2, 0.0], [0.04, -0.02, 0.03])
    pixels, _ = project(points @ truth[:3, :3].T + truth[:3, 3], K, WORLD_FROM_CAMERA)
    bad = rng.choice(len(points), 40, replace=False)
    pixels[bad] += rng.uniform(-40.0, 40.0, (40, 2))             # a fifth of the tracks jumped elsewhere
    fit = fit_rigid_2d(points, pixels, K, WORLD_FROM_CAMERA)
    dt, dr = pose_error(fit.transform, truth, reference_point=points.mean(axis=0))
    assert dt < 0.005 and dr < 1.0, (dt, dr)
    assert fit.num_inliers <= len(points) - 35


def test_bad_inputs_are_named_errors():
    with pytest.raises(InputError, match="at least 6"):
        fit_rigid_2d(np.zeros((5, 3)) + [0, 0, 1], np.zeros((5, 2)), K, WORLD_FROM_CAMERA)
    with pytest.raises(InputError, match=r"\(M, 3\) points and \(M, 2\) pixels"):
        fit_rigid_2d(np.zeros((8, 3)), np.zeros((7, 2)), K, WORLD_FROM_CAMERA)
    from partflow.config import resolve_config
    from partflow.errors import ConfigError
    from partflow.registry import BackendRegistry

    with pytest.raises(ConfigError, match=r"motion_from must be one of \['scene-flow', 'optical-flow'\]"):
        resolve_config({"planner": {"motion_from": "depth-only"}}, BackendRegistry())
    assert PlannerOptions().motion_from == "scene-flow"


EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "testscene.toml"


@pytest.mark.parametrize("task", ["slide", "hinge"])
def test_the_planner_plans_from_2d_tracks_without_future_depth(registry, task):
    """On the rendered test scene (Lucas-Kanade tracks), the optical-flow plan follows the part too, less exactly
    than the scene-flow plan; and it reads no future depth: the same plan comes back with the future depth blanked."""
    from partflow.config import load_config
    from partflow.planner import Planner
    from partflow.session import build_backends, open_scene, plan_on_scene
    from partflow.video_report import FixedSegmenter, FixedVideo

    cfg = load_config(EXAMPLE, registry, [f"run.task={task}", "planner.motion_from=optical-flow"])
    backends = build_backends(cfg, registry)
    scene = open_scene(backends, cfg)
    try:
        plan, _ = plan_on_scene(backends, cfg, scene)
        observation = scene.observe(cfg.run.camera)
        truth = scene.ground_truth_motion(plan.video.num_frames - 1)
    finally:
        scene.close()
    centre = np.median(plan.scene_flow.points[0][plan.scene_flow.valid[0]], axis=0)
    dt, dr = pose_error(plan.part_poses[-1], truth[-1], reference_point=centre)
    moved, _ = pose_error(np.eye(4), truth[-1], reference_point=centre)
    assert dt < 0.3 * moved and dr < 10.0, (dt, dr, moved)
    blank = plan.video
    blank.depth[1:] = 0.0                                        # no future depth at all
    planner = backends.planner(cfg)
    again = Planner(FixedSegmenter(plan.mask), FixedVideo(blank), planner.tracker,
                    options=planner.options).plan(observation, plan.task)
    np.testing.assert_allclose(again.part_poses[-1], plan.part_poses[-1], atol=1e-6)
