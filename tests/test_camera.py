"""Back-projection and projection are inverses; depth edges and nearest-pixel sampling behave."""

from __future__ import annotations

import numpy as np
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
