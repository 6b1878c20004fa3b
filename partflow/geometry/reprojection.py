"""A part's rigid motion from 2D tracks alone (no future depth): the paper's "w/o scene flow" ablation.

The paper's ablation replaces the 3D scene flow by optical flow, as AVDC (Ko et al. 2023) plans from it: the part's
points are lifted once, from the first frame's depth, and the motion to frame n is the rigid transform that best
reprojects those 3D points onto where the 2D tracks put them in frame n (a perspective-n-point problem). Nothing about
the future's depth is used, so motion along the camera's viewing direction is seen only through perspective scale.

:func:`fit_rigid_2d` solves it with scipy's robust nonlinear least squares (a soft-L1 loss on the pixel residuals), refitted
on its inliers, the motion parameterised as a rotation vector about the points' centroid plus a translation.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from partflow.errors import InputError
from partflow.geometry.camera import project
from partflow.types import CameraIntrinsics, RigidFit

MIN_POINTS = 6
"""Fewer correspondences than this do not determine a rigid motion from pixels robustly."""
REFITS = 2
"""Refits on the previous fit's inliers after the first robust fit."""


def _transform(params: np.ndarray, centre: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = Rotation.from_rotvec(params[:3]).as_matrix()
    out[:3, 3] = centre + params[3:] - out[:3, :3] @ centre
    return out


def fit_rigid_2d(points: np.ndarray, pixels: np.ndarray, intrinsics: CameraIntrinsics, world_from_camera: np.ndarray,
                 initial: np.ndarray | None = None, inlier_threshold_px: float = 3.0) -> RigidFit:
    """The world displacement T that best projects the world ``points`` (M, 3; the part at frame 0) onto ``pixels``
    (M, 2; where the tracks are in frame n), starting from ``initial`` (4x4; identity by default). The fit's RMSE is
    reported in metres at the points' median depth (pixel RMSE of the inliers x depth / fx), its inliers those within
    ``inlier_threshold_px``."""
    points = np.asarray(points, dtype=np.float64)
    pixels = np.asarray(pixels, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or pixels.shape != (len(points), 2):
        raise InputError(f"fit_rigid_2d needs (M, 3) points and (M, 2) pixels, got {points.shape} and {pixels.shape}")
    if len(points) < MIN_POINTS:
        raise InputError(f"fit_rigid_2d needs at least {MIN_POINTS} correspondences, got {len(points)}")
    centre = points.mean(axis=0)
    start = np.zeros(6)
    if initial is not None:
        init = np.asarray(initial, dtype=np.float64)
        start[:3] = Rotation.from_matrix(init[:3, :3]).as_rotvec()
        start[3:] = init[:3, :3] @ centre + init[:3, 3] - centre

    def residual(params: np.ndarray, keep: np.ndarray) -> np.ndarray:
        t = _transform(params, centre)
        uv, z = project(points[keep] @ t[:3, :3].T + t[:3, 3], intrinsics, world_from_camera)
        out = uv - pixels[keep]
        out[~(z > 1e-6)] = 1e3  # behind the camera: a large, finite penalty
        return out.ravel()

    keep = np.ones(len(points), dtype=bool)
    params = start
    for _ in range(REFITS + 1):  # a robust fit, then refits on its inliers (the soft-L1 loss still leans on outliers)
        params = least_squares(residual, params, args=(keep,), loss="soft_l1", f_scale=inlier_threshold_px,
                               max_nfev=200).x
        errors = np.linalg.norm(residual(params, np.ones(len(points), dtype=bool)).reshape(-1, 2), axis=1)
        inliers = errors < inlier_threshold_px
        if inliers.sum() < MIN_POINTS or np.array_equal(inliers, keep):
            break
        keep = inliers
    transform = _transform(params, centre)
    _, depth = project(points, intrinsics, world_from_camera)
    metres_per_px = float(np.median(depth)) / intrinsics.fx
    rmse_px = float(np.sqrt(np.mean(errors[inliers] ** 2))) if inliers.any() else float(np.sqrt(np.mean(errors ** 2)))
    return RigidFit(transform, len(points), int(inliers.sum()), rmse_px * metres_per_px)
