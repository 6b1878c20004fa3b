"""Tests of the ``testscene`` suite plugin (partflow-testscene): calibration, ground-truth motion, oracle futures."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from partflow.errors import ConfigError, InputError, SceneClosedError, is_planning_outcome
from partflow.plugins import load_plugins

os.environ.setdefault("MUJOCO_GL", "egl")
import mujoco
import partflow_testscene  # noqa: F401
from partflow_testscene import plugin  # noqa: E402
from partflow_testscene.mjcf import NOMINAL_PART_POS  # noqa: E402
from partflow_testscene.motion import (  # noqa: E402
    HINGE_ANGLE_DEG,
    LIFT_HEIGHT_M,
    LIFT_TURN_DEG,
    PANEL_HALF_EXTENTS,
    SLIDE_DISTANCE_M,
    TASKS,
    pose_error,
)
from partflow_testscene.params import TestSceneParams  # noqa: E402
from partflow_testscene.scene import TestScene  # noqa: E402
from partflow_testscene.suite import TestSceneSuite  # noqa: E402

CAMERAS = ("front", "side")
REPO = Path(__file__).resolve().parents[1]


# ----------------------------------------------------------------------------------------------------------------------
# helpers


def project(obs_or_video, points_world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixel xy (M, 2) and camera z (M,) of world points through the intrinsics and ``world_from_camera``."""
    k = obs_or_video.intrinsics
    camera_from_world = np.linalg.inv(obs_or_video.world_from_camera)
    pc = points_world @ camera_from_world[:3, :3].T + camera_from_world[:3, 3]
    xy = np.stack([k.fx * pc[:, 0] / pc[:, 2] + k.cx, k.fy * pc[:, 1] / pc[:, 2] + k.cy], axis=1)
    return xy, pc[:, 2]


def back_project(obs_or_video, xy: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """World points (M, 3) of pixels ``xy`` (M, 2) at z-depth ``depth`` (M,)."""
    k = obs_or_video.intrinsics
    pc = np.stack([(xy[:, 0] - k.cx) / k.fx * depth, (xy[:, 1] - k.cy) / k.fy * depth, depth], axis=1)
    t = obs_or_video.world_from_camera
    return pc @ t[:3, :3].T + t[:3, 3]


def ray_cast(scene: TestScene, origin: np.ndarray, target: np.ndarray) -> tuple[float, int]:
    """Distance from ``origin`` along the unit ray towards ``target`` to the first geom, and that geom's id."""
    direction = target - origin
    direction = direction / np.linalg.norm(direction)
    geom = np.array([-1], dtype=np.int32)
    dist = mujoco.mj_ray(scene.model, scene.data, origin, direction, None, 1, -1, geom)
    return float(dist), int(geom[0])


def apply(transform: np.ndarray, points: np.ndarray) -> np.ndarray:
    return points @ transform[:3, :3].T + transform[:3, 3]


def dilate(mask: np.ndarray, radius: int = 1) -> np.ndarray:
    """Binary dilation of ``mask`` by a (2 radius + 1)^2 square."""
    padded = np.pad(mask, radius)
    h, w = mask.shape
    out = np.zeros_like(mask)
    for dy in range(2 * radius + 1):
        for dx in range(2 * radius + 1):
            out |= padded[dy:dy + h, dx:dx + w]
    return out


def pixels_of(mask: np.ndarray) -> np.ndarray:
    ys, xs = np.nonzero(mask)
    return np.stack([xs, ys], axis=1).astype(np.float64)


@pytest.fixture(scope="module")
def scenes():
    """One scene per task (seed 0), closed at the end of the module."""
    made = {task: TestScene(task) for task in TASKS}
    yield made
    for scene in made.values():
        scene.close()


@pytest.fixture(scope="module")
def futures(scenes):
    """The oracle future of every task from every camera (default 8 future frames)."""
    return {(task, cam): scenes[task].oracle_future(cam) for task in TASKS for cam in CAMERAS}


# ----------------------------------------------------------------------------------------------------------------------
# plugin and parameters


def test_plugin_import_is_cheap():
    code = ("import sys, partflow_testscene.plugin, partflow_testscene.params; "
            "assert 'mujoco' not in sys.modules, 'plugin import pulled in mujoco'")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_entry_point_registers_the_suite():
    plugins = load_plugins(autoload=True)
    assert "testscene" in plugins.registry.names("suite")
    assert plugins.registry.get("suite", "testscene").distribution == "partflow-testscene"


def test_registry_builds_the_suite():
    plugins = load_plugins(extra=[plugin], autoload=False)
    assert not plugins.failures
    spec = plugins.registry.get("suite", "testscene")
    suite = spec.build({"width": 160, "height": 120, "num_frames": 4})
    try:
        assert isinstance(suite, TestSceneSuite)
        assert suite.tasks == ("hinge", "slide", "lift")
        scene = suite.make_scene("slide")
        obs = scene.observe("front")
        assert obs.rgb.shape == (120, 160, 3)
        assert scene.oracle_future("front").num_frames == 5
        with pytest.raises(ConfigError, match="tasks are hinge, slide, lift"):
            suite.make_scene("door")
    finally:
        suite.close()
    with pytest.raises(ConfigError, match="num_frames"):
        spec.build({"num_frames": 0})
    with pytest.raises(ConfigError, match="unknown parameter"):
        spec.build({"frames": 3})


@pytest.mark.parametrize("bad", [{"num_frames": 0}, {"num_frames": 1001}, {"num_frames": 2.0}, {"width": 8},
                                 {"width": 15}, {"width": 64.0}, {"height": 10_000}, {"height": True},
                                 {"noise_depth_m": -0.01}, {"noise_depth_m": float("nan")}, {"noise_depth_m": "0"},
                                 {"fovy_deg": 0.0}, {"fovy_deg": float("inf")}, {"fovy_deg": "45"},
                                 {"jitter_pos_m": 0.5}, {"jitter_yaw_deg": -1.0}, {"jitter_yaw_deg": 90.0},
                                 {"seed": -1}, {"seed": 2**40}, {"seed": True}])
def test_params_are_validated(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        TestSceneParams(**bad)


def test_scene_rejects_unknown_names(scenes):
    with pytest.raises(ConfigError, match="cameras are front, side"):
        scenes["hinge"].observe("top")
    with pytest.raises(ConfigError, match="tasks are"):
        TestScene("press")
    with pytest.raises(ValueError, match="num_frames"):
        scenes["hinge"].oracle_future("front", 0)


# ----------------------------------------------------------------------------------------------------------------------
# observation and calibration


@pytest.mark.parametrize("camera", CAMERAS)
@pytest.mark.parametrize("task", TASKS)
def test_observation_types_and_part_mask(scenes, task, camera):
    scene = scenes[task]
    obs = scene.observe(camera)
    assert obs.camera == camera
    assert obs.rgb.dtype == np.uint8 and obs.rgb.shape == (240, 320, 3)
    assert obs.depth.dtype == np.float32 and obs.segmentation.dtype == np.int32
    ids = scene.part_ids()
    assert ids.dtype == np.int32 and len(ids) >= 1
    mask = np.isin(obs.segmentation, ids)
    assert 500 < mask.sum() < 0.5 * mask.size
    assert np.all(obs.depth[mask] > 0.3) and np.all(obs.depth[mask] < 1.2)
    # invalid depth (sky beyond far) is exactly where no geom was hit
    assert np.array_equal(obs.depth == 0, obs.segmentation == -1)
    assert scene.task in ("open the door", "pull the drawer", "lift and turn the box")


@pytest.mark.parametrize("camera", CAMERAS)
def test_projection_of_part_points_lands_on_part_pixels(scenes, camera):
    scene = scenes["hinge"]
    obs = scene.observe(camera)
    mask = np.isin(obs.segmentation, scene.part_ids())
    hx, hy, hz = PANEL_HALF_EXTENTS
    # the front face centre and its corners pulled 1 cm inwards, in the part's body frame
    corners = [[sx * (hx - 0.01), -hy, sz * (hz - 0.01)] for sx in (-1, 1) for sz in (-1, 1)]
    local = np.array([[0.0, -hy, 0.0], *corners])
    xy, z = project(obs, apply(scene.part_pose(), local))
    assert np.all(z > 0)
    px = np.round(xy).astype(int)
    assert np.all((px >= 0) & (px < [obs.rgb.shape[1], obs.rgb.shape[0]]))
    assert mask[px[:, 1], px[:, 0]].all(), f"projected part points {xy.tolist()} miss the part mask"


@pytest.mark.parametrize("camera", CAMERAS)
def test_depth_back_projects_onto_the_true_surface(scenes, camera):
    scene = scenes["slide"]
    obs = scene.observe(camera)
    origin = obs.world_from_camera[:3, 3]
    assert np.allclose(origin, scene.data.cam_xpos[scene.model.camera(camera).id])
    rng = np.random.default_rng(0)
    part = pixels_of(np.isin(obs.segmentation, scene.part_ids()))
    part = part[rng.choice(len(part), 50, replace=False)]
    for xy in part:
        depth = obs.depth[int(xy[1]), int(xy[0])]
        point = back_project(obs, xy[None], np.array([depth]))[0]
        dist, geom = ray_cast(scene, origin, point)
        assert geom in scene.part_ids()
        assert abs(dist - np.linalg.norm(point - origin)) < 0.002


@pytest.mark.parametrize("camera", CAMERAS)
def test_principal_point_is_sub_pixel_exact(scenes, camera):
    """Depth at random pixels equals the ray-cast z through those pixels' centres: with cx = W/2 instead of (W-1)/2
    the median error on this scene is about 2 mm, with the right convention it is below a micrometre."""
    scene = scenes["lift"]
    obs = scene.observe(camera)
    k = obs.intrinsics
    assert (k.cx, k.cy) == ((320 - 1) / 2, (240 - 1) / 2)
    assert k.fx == pytest.approx(0.5 * 240 / np.tan(np.deg2rad(45.0) / 2))
    rng = np.random.default_rng(1)
    xy = np.stack([rng.integers(0, 320, 400), rng.integers(0, 240, 400)], axis=1).astype(np.float64)
    origin = obs.world_from_camera[:3, 3]
    far_points = back_project(obs, xy, np.ones(len(xy)))
    errors = []
    for p, target in zip(xy, far_points):
        depth = obs.depth[int(p[1]), int(p[0])]
        dist, _ = ray_cast(scene, origin, target)
        if depth > 0 and dist > 0:
            errors.append(depth - dist / np.linalg.norm(target - origin))  # unit ray at z = 1 has length |target - o|
    assert len(errors) > 200
    assert np.median(np.abs(errors)) < 1e-4


def test_depth_noise_is_seeded():
    params = TestSceneParams(noise_depth_m=0.004)
    with TestScene("hinge", params) as noisy, TestScene("hinge") as clean:
        a, b = noisy.observe("front"), clean.observe("front")
        valid = b.depth > 0
        assert np.array_equal(a.depth == 0, b.depth == 0)
        assert np.std(a.depth[valid] - b.depth[valid]) == pytest.approx(0.004, rel=0.1)
        noisy.reset(0)
        assert np.array_equal(noisy.observe("front").depth, a.depth)


# ----------------------------------------------------------------------------------------------------------------------
# ground truth motion and success


@pytest.mark.parametrize("task", TASKS)
def test_ground_truth_motion(scenes, task):
    scene = scenes[task]
    motion = scene.ground_truth_motion(6)
    assert motion.shape == (7, 4, 4) and motion.dtype == np.float64
    assert np.allclose(motion[0], np.eye(4))
    start = scene.start_pose
    assert np.allclose(motion[-1] @ start, scene.final_pose)
    shift, angle = pose_error(start, scene.final_pose)
    if task == "hinge":
        assert angle == pytest.approx(HINGE_ANGLE_DEG)
        hinge_line = apply(start, np.array([[-PANEL_HALF_EXTENTS[0], PANEL_HALF_EXTENTS[1], z] for z in (-0.05, 0.05)]))
        assert np.allclose(apply(motion[3], hinge_line), hinge_line)
    elif task == "slide":
        assert angle == pytest.approx(0.0, abs=1e-6)
        assert shift == pytest.approx(SLIDE_DISTANCE_M)
        outward = start[:3, :3] @ [0.0, -1.0, 0.0]
        assert np.allclose(motion[-1][:3, 3], SLIDE_DISTANCE_M * outward)
    else:
        assert angle == pytest.approx(LIFT_TURN_DEG)
        assert np.allclose(scene.final_pose[:3, 3] - start[:3, 3], [0.0, 0.0, LIFT_HEIGHT_M])
    # evenly spaced: every step has the same size
    steps = [pose_error(motion[n - 1] @ start, motion[n] @ start) for n in range(1, 7)]
    assert np.allclose(steps, steps[0], atol=1e-9)


@pytest.mark.parametrize("task", TASKS)
def test_success(task):
    with TestScene(task, seed=5) as scene:
        assert not scene.success()
        scene.set_progress(0.5)
        assert not scene.success()
        scene.set_progress(1.0)
        assert scene.success()
        near = scene.final_pose
        near[:3, 3] += [0.005, 0.0, 0.0]
        scene.set_part_pose(near)
        assert scene.success() and scene.progress is None
        with pytest.raises(InputError, match="set_part_pose") as info:  # the caller's misuse, not an outcome
            scene.oracle_future("front")
        assert not is_planning_outcome(info.value)
        near[:3, 3] += [0.01, 0.0, 0.0]
        scene.set_part_pose(near)
        assert not scene.success()
        scene.reset(5)
        assert scene.progress == 0.0 and not scene.success()


def test_seeded_reset_is_deterministic():
    with TestScene("lift", seed=3) as a, TestScene("lift") as b:
        b.reset(3)
        assert np.array_equal(a.start_pose, b.start_pose)
        assert np.array_equal(a.observe("front").rgb, b.observe("front").rgb)
        first = a.start_pose
        a.reset(4)
        assert not np.allclose(a.start_pose, first)
        a.reset(3)
        assert np.array_equal(a.start_pose, first)
    # jitter stays within its bounds: a few cm and a few degrees
    with TestScene("hinge") as scene:
        for seed in range(10):
            scene.reset(seed)
            _, angle = pose_error(scene.start_pose, np.eye(4))
            assert np.all(np.abs(scene.start_pose[:3, 3] - NOMINAL_PART_POS) <= [0.02, 0.02, 0.01])
            assert angle <= 5.0


# ----------------------------------------------------------------------------------------------------------------------
# oracle futures


@pytest.mark.parametrize("camera", CAMERAS)
@pytest.mark.parametrize("task", TASKS)
def test_oracle_future_structure(scenes, futures, task, camera):
    video = futures[task, camera]
    scene = scenes[task]
    assert video.oracle and video.source == "testscene-oracle" and video.num_frames == 9
    assert video.part_poses.shape == (9, 4, 4)
    assert np.allclose(video.part_poses[0], scene.start_pose)
    assert np.allclose(video.part_poses, scene.ground_truth_motion() @ video.part_poses[0])
    area = video.masks.sum(axis=(1, 2))
    assert np.all(area > 500) and np.all(area < 0.5 * 320 * 240)
    # the part stays well inside the image in every frame
    for mask in video.masks:
        ys, xs = np.nonzero(mask)
        assert xs.min() >= 10 and ys.min() >= 10 and xs.max() <= 320 - 11 and ys.max() <= 240 - 11
    # frame 0 is the current observation
    obs = scene.observe(camera)
    assert np.array_equal(video.rgb[0], obs.rgb) and np.array_equal(video.depth[0], obs.depth)


@pytest.mark.parametrize("camera", CAMERAS)
@pytest.mark.parametrize("task", TASKS)
def test_oracle_future_moves_by_the_ground_truth(scenes, futures, task, camera):
    """Part pixels of frame 0, lifted with the depth, moved by D_N and projected, land on the part in frame N at the
    depth rendered there, and the mask centroid moves."""
    video = futures[task, camera]
    motion = scenes[task].ground_truth_motion()
    xy0 = pixels_of(video.masks[0])
    points = back_project(video, xy0, video.depth[0][video.masks[0]].astype(np.float64))
    xy_n, z_n = project(video, apply(motion[-1], points))
    px = np.round(xy_n).astype(int)
    assert video.masks[-1][px[:, 1], px[:, 0]].mean() > 0.9  # misses are pixels a foreshortened edge drops
    assert dilate(video.masks[-1], 2)[px[:, 1], px[:, 0]].all()
    depth_n = video.depth[-1][px[:, 1], px[:, 0]].astype(np.float64)
    visible = np.abs(depth_n - z_n) < 0.002
    assert visible.mean() > 0.6  # the rest is hidden behind the part itself (handle, turned faces) or on edges
    assert np.linalg.norm(xy0.mean(axis=0) - pixels_of(video.masks[-1]).mean(axis=0)) > 10.0


def test_oracle_future_restores_the_scene():
    with TestScene("hinge") as scene:
        scene.set_progress(0.25)
        before_pose, before_rgb = scene.part_pose(), scene.observe("front").rgb
        video = scene.oracle_future("front", 3)
        assert np.allclose(video.part_poses[0], before_pose) and np.allclose(video.part_poses[-1], scene.final_pose)
        assert np.array_equal(scene.part_pose(), before_pose) and scene.progress == 0.25
        assert np.array_equal(scene.observe("front").rgb, before_rgb)
        assert np.allclose(video.part_poses, scene.ground_truth_motion(3) @ before_pose)


@pytest.mark.parametrize("task", TASKS)
def test_lucas_kanade_tracks_the_part_texture(futures, scenes, task):
    """The part's texture is trackable: pyramidal LK chained frame to frame stays within ~2 px of the ground truth."""
    import cv2
    video = futures[task, "front"]
    motion = scenes[task].ground_truth_motion()
    gray = [cv2.cvtColor(f, cv2.COLOR_RGB2GRAY) for f in video.rgb]
    inner = cv2.erode(video.masks[0].astype(np.uint8), np.ones((7, 7), np.uint8))
    corners = cv2.goodFeaturesToTrack(gray[0], 100, 0.01, 4, mask=inner)
    assert corners is not None and len(corners) >= 30
    xy = np.round(corners.reshape(-1, 2)).astype(np.float32)
    points = back_project(video, xy.astype(np.float64), video.depth[0][xy[:, 1].astype(int), xy[:, 0].astype(int)])
    current, alive = xy.copy(), np.ones(len(xy), bool)
    for n in range(1, video.num_frames):
        current, status, _ = cv2.calcOpticalFlowPyrLK(gray[n - 1], gray[n], current, None, winSize=(15, 15), maxLevel=3)
        alive &= status.ravel() == 1
    truth, _ = project(video, apply(motion[-1], points))
    error = np.linalg.norm(current - truth, axis=1)[alive]
    assert alive.mean() > 0.9
    assert np.median(error) < 2.0


def test_close_is_idempotent_and_a_closed_scene_refuses_use():
    assert "__del__" not in vars(TestScene) and "__del__" not in vars(TestSceneSuite)
    scene = TestScene("slide")
    scene.observe("front")
    renderer = scene._renderer
    scene.close()
    scene.close()
    assert renderer._gl_context is None and renderer._mjr_context is None, "the GL context was not freed"
    assert scene._renderer is None and scene._model is None and scene._data is None
    for use in (lambda: scene.observe("front"), lambda: scene.oracle_future("front"), lambda: scene.reset(1),
                lambda: scene.set_progress(0.5), lambda: scene.success(), lambda: scene.model, lambda: scene.data,
                lambda: scene.world_from_camera("front"), lambda: scene.intrinsics("front")):
        with pytest.raises(SceneClosedError, match="closed") as info:
            use()
        assert not is_planning_outcome(info.value), "using a closed scene is a fault, not a planning outcome"
    assert scene._renderer is None, "a closed scene must not make a renderer again"


def test_scenes_and_suites_are_context_managers():
    with TestSceneSuite(TestSceneParams(width=64, height=48)) as suite:
        with suite.make_scene("hinge") as scene:
            assert scene.observe("front").rgb.shape == (48, 64, 3)
        with pytest.raises(SceneClosedError):
            scene.observe("front")
        other = suite.make_scene("lift")
        other.observe("side")
    with pytest.raises(SceneClosedError):  # the suite closed the scene it made
        other.observe("side")


def test_plan_command_prints_no_traceback(tmp_path):
    """`partflow plan` on the test scene exits 0 with no traceback and no ignored exception at exit."""
    exe = os.path.join(os.path.dirname(sys.executable), "partflow")
    out = subprocess.run([exe, "plan", "--config", str(REPO / "examples" / "testscene.toml"), "--out",
                          str(tmp_path / "plan")], capture_output=True, text=True, timeout=300, cwd=REPO,
                         env={**os.environ, "MUJOCO_GL": "egl"})
    assert out.returncode == 0, out.stderr[-3000:]
    assert "Traceback" not in out.stderr and "Exception ignored" not in out.stderr, out.stderr[-3000:]
    assert (tmp_path / "plan" / "plan.json").is_file()
