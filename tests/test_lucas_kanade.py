"""The OpenCV trackers (partflow-opencv) on synthetic RGBD videos with known motion and on the rendered test scene.

Synthetic videos: a textured wall at constant depth, translated parallel to the image plane by a known sub-pixel shift
per frame (a pure image translation), optionally with an occluder pasted in front of it or moving out of the image.
The test scene: the planner with the scene's oracle future video, as in ``test_planner_testscene.py``, with the
``rgbd-rigid`` tracker instead of ``lucas-kanade``.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import partflow_opencv  # noqa: F401
import pytest

from partflow.types import CameraIntrinsics, PartMask, RGBDVideo, Tracks

H, W = 240, 320
DEPTH_M = 1.0
SHIFT_PX = np.array([1.7, -0.9])
"""Image motion of the wall per frame (x, y pixels)."""
TRACKERS = ("lucas-kanade", "lk-robust", "dis-flow", "rgbd-rigid")
EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "testscene.toml"


# ----------------------------------------------------------------------------------------------------------------------
# synthetic videos


def _texture(seed: int, h: int = H + 200, w: int = W + 200) -> np.ndarray:
    """Smooth random texture (blurred noise, full contrast), larger than a frame so shifted crops stay textured."""
    noise = np.random.default_rng(seed).random((h, w)).astype(np.float32)
    smooth = cv2.GaussianBlur(noise, (0, 0), 2.0)
    smooth = (smooth - smooth.min()) / np.ptp(smooth)
    return (255 * smooth).astype(np.uint8)


def _shifted(texture: np.ndarray, shift: np.ndarray) -> np.ndarray:
    """The frame that shows ``texture`` moved by ``shift`` pixels (bilinear), cropped to W x H."""
    m = np.array([[1.0, 0.0, shift[0] - 100.0], [0.0, 1.0, shift[1] - 100.0]])
    return cv2.warpAffine(texture, m, (W, H), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)


def _video(greys: list[np.ndarray], depths: list[np.ndarray] | None = None) -> RGBDVideo:
    rgb = np.stack([np.repeat(g[:, :, None], 3, axis=2) for g in greys])
    depth = np.stack(depths) if depths is not None else np.full((len(greys), H, W), DEPTH_M, dtype=np.float32)
    return RGBDVideo(rgb=rgb, depth=depth.astype(np.float32), intrinsics=CameraIntrinsics.from_fovy(45.0, W, H),
                     world_from_camera=np.eye(4), source="synthetic")


def _region(x0: int, y0: int, x1: int, y1: int) -> tuple[PartMask, np.ndarray]:
    """A rectangular tracked region and a grid of query pixels well inside it."""
    mask = np.zeros((H, W), dtype=bool)
    mask[y0:y1, x0:x1] = True
    xs, ys = np.meshgrid(np.arange(x0 + 6, x1 - 6, 6), np.arange(y0 + 6, y1 - 6, 6))
    return PartMask(mask=mask, source="synthetic"), np.stack([xs.ravel(), ys.ravel()], axis=1).astype(np.float32)


def _track(registry, name: str, video: RGBDVideo, queries: np.ndarray, mask: PartMask) -> Tracks:
    tracks = registry.get("tracker", name).build().track(video, queries, mask)
    assert tracks.points.shape == (video.num_frames, len(queries), 2)
    assert tracks.visible[0].all()
    return tracks


@pytest.mark.parametrize("name", TRACKERS)
def test_a_known_image_translation_is_tracked_within_0_2_px(registry, name):
    texture = _texture(0)
    frames = 8
    video = _video([_shifted(texture, n * SHIFT_PX) for n in range(frames)])
    mask, queries = _region(100, 70, 220, 170)
    tracks = _track(registry, name, video, queries, mask)
    truth = queries[None] + np.arange(frames)[:, None, None] * SHIFT_PX[None, None]
    assert tracks.visible.mean() > 0.95, tracks.visible.sum(axis=1)
    error = np.linalg.norm(tracks.points - truth, axis=2)[tracks.visible]
    assert np.median(error) < 0.1, f"{name}: median error {np.median(error):.3f} px"
    # dense DIS flow, chained by sampling it at the points, drifts more than the others (~0.05 px a frame at worst)
    assert error.max() < (0.4 if name == "dis-flow" else 0.2), f"{name}: max error {error.max():.3f} px"


# Fraction of the hidden points each tracker must mark invisible: the forward-backward check alone (lucas-kanade) lets
# a few through, a match on the occluder's own texture that happens to track back; the trackers that check depth see
# that the occluder is nearer; DIS flow smooths across the occluder's edge, which moves a point or two next to it.
HIDDEN_CAUGHT = {"lucas-kanade": 0.85, "lk-robust": 1.0, "dis-flow": 0.95, "rgbd-rigid": 1.0}


@pytest.mark.parametrize("name", TRACKERS)
def test_occluded_points_become_invisible(registry, name):
    """From frame 3 a differently textured box hides the left part of the region (and is nearer, in the depth)."""
    texture, occluder = _texture(0), _texture(7)
    box = (slice(60, 180), slice(90, 150))  # rows, columns of the occluder
    greys, depths = [], []
    for n in range(6):
        g = _shifted(texture, n * SHIFT_PX)
        d = np.full((H, W), DEPTH_M, dtype=np.float32)
        if n >= 3:
            g[box] = occluder[box]
            d[box] = 0.5 * DEPTH_M
        greys.append(g)
        depths.append(d)
    video = _video(greys, depths)
    mask, queries = _region(100, 70, 220, 170)
    tracks = _track(registry, name, video, queries, mask)
    truth = queries[None] + np.arange(6)[:, None, None] * SHIFT_PX[None, None]
    for n in range(3, 6):
        x, y = truth[n, :, 0], truth[n, :, 1]
        hidden = (x > box[1].start + 2) & (x < box[1].stop - 2) & (y > box[0].start + 2) & (y < box[0].stop - 2)
        clear = x > box[1].stop + 25  # away from the occluder by more than a Lucas-Kanade window on pyramid level 1
        assert hidden.sum() > 20 and clear.sum() > 20
        caught = 1.0 - tracks.visible[n, hidden].mean()
        assert caught >= HIDDEN_CAUGHT[name], f"{name}: {int(tracks.visible[n, hidden].sum())} hidden points visible"
        assert tracks.visible[n, clear].mean() > 0.9, f"{name}: frame {n}"
        err = np.linalg.norm(tracks.points[n, clear] - truth[n, clear], axis=1)[tracks.visible[n, clear]]
        assert err.max() < 0.3


@pytest.mark.parametrize("name", TRACKERS)
def test_points_leaving_the_image_become_invisible(registry, name):
    step = np.array([-6.0, 0.0])
    frames = 10
    texture = _texture(1)
    video = _video([_shifted(texture, n * step) for n in range(frames)])
    mask, queries = _region(10, 80, 110, 160)
    tracks = _track(registry, name, video, queries, mask)
    truth = queries[None] + np.arange(frames)[:, None, None] * step[None, None]
    outside = truth[..., 0] < 0
    assert outside[-1].sum() > 20
    assert not tracks.visible[outside].any()
    inside = truth[..., 0] > 15  # (the last few pixels by the border are allowed to go either way)
    assert tracks.visible[inside].mean() > 0.9
    err = np.linalg.norm(tracks.points - truth, axis=2)[inside & tracks.visible]
    assert np.percentile(err, 95) < 0.3, f"{name}: {np.percentile(err, 95):.3f} px"


def test_tracks_keep_the_interface_contract(registry):
    """Coordinates of invisible points are never NaN (the planner reads only visible ones, but Tracks checks all)."""
    texture = _texture(2)
    video = _video([_shifted(texture, n * np.array([-40.0, 0.0])) for n in range(4)])
    mask, queries = _region(20, 80, 120, 160)
    for name in TRACKERS:
        tracks = _track(registry, name, video, queries, mask)
        assert np.all(np.isfinite(tracks.points))
        assert tracks.source


# ----------------------------------------------------------------------------------------------------------------------
# the rendered test scene


@pytest.mark.parametrize("task", ["hinge", "slide", "lift"])
@pytest.mark.parametrize("seed", [0, 1])
def test_rgbd_rigid_recovers_the_testscene_motions_within_5mm_and_2deg(registry, task, seed):
    import mujoco  # noqa: F401

    from partflow.config import load_config
    from partflow.geometry.rigid import pose_error
    from partflow.session import build_backends, open_scene, plan_on_scene

    cfg = load_config(EXAMPLE, registry, [f"run.task={task}", f"run.seed={seed}", "tracker.name=rgbd-rigid"])
    backends = build_backends(cfg, registry)
    scene = open_scene(backends, cfg)
    try:
        plan, _ = plan_on_scene(backends, cfg, scene)
        truth = scene.ground_truth_motion(plan.video.num_frames - 1)
    finally:
        scene.close()
    assert plan.tracks.source == "rgbd-rigid" and plan.reliable, plan.warnings
    # the tracker's report travels in the tracks (Tracks.info) into the plan's evidence, JSON-ready
    report = json.loads(json.dumps(plan.to_dict()))["evidence"]["tracker_info"]
    assert len(report["motions_camera"]) == plan.video.num_frames and report["lost_at"] is None
    centre = np.median(plan.scene_flow.points[0][plan.scene_flow.valid[0]], axis=0)
    for n in range(1, len(truth)):
        dt, dr = pose_error(plan.part_poses[n], truth[n], reference_point=centre)
        assert dt < 0.005, f"{task} frame {n}: {1000 * dt:.2f} mm"
        assert dr < 2.0, f"{task} frame {n}: {dr:.2f} deg"
    assert all(c > 100 for c in plan.evidence.lifted_per_frame)
