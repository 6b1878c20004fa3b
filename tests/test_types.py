"""Data entering partflow is checked: wrong dtype/shape, NaN or zero depth, empty masks give named errors."""

from __future__ import annotations

import numpy as np
import pytest

from partflow.errors import InputError
from partflow.types import CameraIntrinsics, Grasp, Observation, PartMask, RGBDVideo, Tracks

K = CameraIntrinsics.from_fovy(45.0, 32, 24)


def _obs(**kw):
    args = {"rgb": np.zeros((24, 32, 3), np.uint8), "depth": np.ones((24, 32), np.float32), "intrinsics": K,
            "world_from_camera": np.eye(4)}
    args.update(kw)
    return Observation(**args)


def test_a_valid_observation_is_accepted():
    assert _obs().shape == (24, 32)


@pytest.mark.parametrize(("kw", "message"), [
    ({"rgb": np.zeros((24, 32, 3), np.float32)}, "dtype uint8"),
    ({"rgb": np.zeros((24, 32), np.uint8)}, "shape"),
    ({"rgb": np.zeros((20, 32, 3), np.uint8)}, "intrinsics are for 32x24"),
    ({"depth": np.ones((24, 32), np.float64)}, "dtype float32"),
    ({"depth": np.ones((24, 31), np.float32)}, "shape 24x32"),
    ({"depth": np.full((24, 32), np.nan, np.float32)}, "all NaN"),
    ({"depth": np.zeros((24, 32), np.float32)}, "no valid"),
    ({"depth": -np.ones((24, 32), np.float32)}, "negative"),
    ({"world_from_camera": np.eye(3)}, "4x4"),
    ({"world_from_camera": np.diag([2.0, 1, 1, 1])}, "proper rotation"),
    ({"segmentation": np.zeros((24, 32), np.int64)}, "int32"),
])
def test_bad_observations_are_rejected_with_a_named_error(kw, message):
    with pytest.raises(InputError, match=message):
        _obs(**kw)


def test_empty_part_mask_is_an_error():
    with pytest.raises(InputError, match="empty"):
        PartMask(np.zeros((4, 4), bool))
    with pytest.raises(InputError, match="dtype bool"):
        PartMask(np.ones((4, 4), np.uint8))
    mask = PartMask(np.eye(4, dtype=bool))
    assert mask.area == 4 and mask.tracked is mask.mask


def test_video_needs_two_frames_and_matching_arrays():
    rgb = np.zeros((3, 24, 32, 3), np.uint8)
    depth = np.ones((3, 24, 32), np.float32)
    assert RGBDVideo(rgb, depth, K, np.eye(4)).num_frames == 3
    with pytest.raises(InputError, match="at least 2 frames"):
        RGBDVideo(rgb[:1], depth[:1], K, np.eye(4))
    bad = depth.copy()
    bad[2] = np.nan
    with pytest.raises(InputError, match="frame 2 is all NaN"):
        RGBDVideo(rgb, bad, K, np.eye(4))
    with pytest.raises(InputError, match="part_poses"):
        RGBDVideo(rgb, depth, K, np.eye(4), part_poses=np.zeros((2, 4, 4)))


def test_tracks_must_be_finite_where_visible():
    pts = np.zeros((2, 5, 2), np.float32)
    vis = np.ones((2, 5), bool)
    Tracks(pts, vis)
    pts[1, 0] = np.nan
    with pytest.raises(InputError, match="NaN"):
        Tracks(pts, vis)
    vis[1, 0] = False
    Tracks(pts, vis)  # an invisible point's coordinates are not used


def test_grasp_checks_its_pose_and_kind():
    with pytest.raises(InputError, match="kind"):
        Grasp(np.eye(4), kind="pinch")
    with pytest.raises(InputError, match="NaN"):
        Grasp(np.full((4, 4), np.nan))
    with pytest.raises(InputError, match="width"):
        Grasp(np.eye(4), width=-0.01)


def test_intrinsics_reject_nonsense():
    with pytest.raises(InputError, match="positive"):
        CameraIntrinsics(0, 1, 0, 0, 10, 10)
    with pytest.raises(InputError, match="finite"):
        CameraIntrinsics(np.nan, 1, 0, 0, 10, 10)
