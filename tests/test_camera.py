"""Back-projection and projection are inverses; depth edges and nearest-pixel sampling behave."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from partflow.geometry.camera import backproject, depth_edges, depth_to_points, project, sample_depth
from partflow.types import CameraIntrinsics

K = CameraIntrinsics.from_fovy(45.0, 320, 240)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 1000))
def test_backproject_then_project_is_identity(seed):
    rng = np.random.default_rng(seed)
    pose = np.eye(4)
    pose[:3, :3] = Rotation.random(random_state=seed).as_matrix()
    pose[:3, 3] = rng.normal(size=3)
    px = rng.uniform([0, 0], [319, 239], size=(50, 2))
    z = rng.uniform(0.3, 3.0, size=50)
    world = backproject(px, z, K, pose)
    px2, z2 = project(world, K, pose)
    np.testing.assert_allclose(px2, px, atol=1e-8)
    np.testing.assert_allclose(z2, z, atol=1e-10)


def test_principal_point_lifts_onto_the_optical_axis():
    p = backproject(np.array([[K.cx, K.cy]]), np.array([2.0]), K)
    np.testing.assert_allclose(p, [[0, 0, 2.0]])


def test_depth_edges_mark_silhouettes_and_holes():
    depth = np.ones((10, 10), np.float32)
    depth[3:7, 3:7] = 0.5
    depth[0, 0] = 0.0
    edges = depth_edges(depth, 0.02)
    assert edges[3, 3] and edges[2, 3] and edges[0, 0] and edges[0, 1]
    assert not edges[5, 5] and not edges[8, 8]


def test_depth_to_points_skips_invalid_pixels_and_respects_mask():
    depth = np.ones((240, 320), np.float32)
    depth[:10] = 0
    depth[10:20] = np.nan
    mask = np.zeros_like(depth, bool)
    mask[100:110, 100:110] = True
    assert len(depth_to_points(depth, K)) == 220 * 320
    assert len(depth_to_points(depth, K, mask=mask)) == 100
    assert np.isnan(sample_depth(depth, np.array([[-1.0, 5.0], [400.0, 5.0]]))).all()


def test_sample_depth_interpolates_on_a_surface_and_not_across_a_silhouette():
    """On an inclined plane the subpixel depth is exact to float precision (the nearest pixel's is off by half a pixel's
    slope); at a silhouette it is one side's depth, never a point floating in between."""
    from partflow.geometry.camera import sample_depth

    ys, xs = np.mgrid[0:20, 0:30]
    plane = (1.0 + 0.004 * xs + 0.002 * ys).astype(np.float32)  # 4 mm per pixel along x
    px = np.array([[10.3, 5.7], [4.5, 12.25]])
    expected = 1.0 + 0.004 * px[:, 0] + 0.002 * px[:, 1]
    np.testing.assert_allclose(sample_depth(plane, px), expected, atol=1e-6)
    assert np.abs(sample_depth(plane, px, surface_step_m=0) - expected).max() > 0.001
    step = plane.copy()
    step[:, 15:] += 0.5  # a 50 cm silhouette between columns 14 and 15
    on_edge = sample_depth(step, np.array([[14.5, 3.0]]))[0]
    assert on_edge == pytest.approx(step[3, 14]) or on_edge == pytest.approx(step[3, 15])
