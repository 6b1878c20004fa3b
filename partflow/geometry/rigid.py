"""Robust rigid registration of corresponding 3D points: weighted Kabsch inside RANSAC, refined by IRLS.

The rotation of the weighted Kabsch step comes from :func:`scipy.spatial.transform.Rotation.align_vectors`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from partflow.errors import InputError
from partflow.types import RigidFit


@dataclass(frozen=True)
class RigidFitOptions:
    """How outliers are found and down-weighted."""

    inlier_threshold_m: float = 0.01
    """A correspondence is an inlier when the fitted motion lands it within this distance."""
    max_iterations: int = 200
    confidence: float = 0.999
    irls_iterations: int = 10
    seed: int = 0
    rotation_evidence_m: float = 0.0
    """When > 0, a rotation is kept only if it explains the data: the translation-only fit's inlier RMSE must exceed
    the rigid fit's by at least this much, else the motion is taken as a pure translation. Small or flat parts (a
    button top) otherwise turn lifting noise into rotations that the composition P_n = T_n P_{n-1} accumulates."""
    rotation_evidence_fraction: float = 0.0
    """...and by at least this fraction of the translation-only RMSE: three more parameters always explain some of
    the noise of a few dozen points lifted through depth (15-30% of a few mm on a thin button stem), while a real
    rotation of the part explains most of the translation-only residual."""

    def __post_init__(self) -> None:
        if self.inlier_threshold_m <= 0:
            raise InputError(f"inlier_threshold_m must be positive, got {self.inlier_threshold_m}")
        if self.max_iterations < 1 or self.irls_iterations < 0:
            raise InputError("max_iterations must be >= 1 and irls_iterations >= 0")


def make_transform(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    t = np.eye(4)
    t[:3, :3] = rotation
    t[:3, 3] = translation
    return t


def weighted_kabsch(src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """The rigid transform T minimising sum_i w_i |T src_i - dst_i|^2 (no scale), as a 4x4 matrix."""
    if src.shape != dst.shape or src.ndim != 2 or src.shape[1] != 3:
        raise InputError(f"need matching (M, 3) point sets, got {src.shape} and {dst.shape}")
    w = np.ones(len(src)) if weights is None else np.asarray(weights, dtype=np.float64)
    if w.sum() <= 0:
        raise InputError("weighted Kabsch needs positive total weight")
    w = w / w.sum()
    src_c = w @ src
    dst_c = w @ dst
    if len(src) < 2:
        return make_transform(np.eye(3), dst_c - src_c)
    rot, _ = Rotation.align_vectors(dst - dst_c, src - src_c, weights=w)
    r = rot.as_matrix()
    return make_transform(r, dst_c - r @ src_c)


def residuals(transform: np.ndarray, src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    return np.linalg.norm(src @ transform[:3, :3].T + transform[:3, 3] - dst, axis=1)


def _non_degenerate(points: np.ndarray, min_area: float) -> bool:
    return np.linalg.norm(np.cross(points[1] - points[0], points[2] - points[0])) > 2 * min_area


def fit_rigid(src: np.ndarray, dst: np.ndarray, options: RigidFitOptions | None = None) -> RigidFit:
    """Robustly fit T with dst ~ T src from (M, 3) correspondences that may contain gross outliers.

    RANSAC on minimal 3-point samples finds the largest consensus set; iteratively reweighted least squares (Cauchy
    weights, scale from the inliers' spread) then refines the motion on all points, so that noise is averaged over
    every inlier while outliers get ~zero weight. Returns inlier count and inlier RMSE.
    """
    opts = options or RigidFitOptions()
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    if src.shape != dst.shape or src.ndim != 2 or src.shape[1] != 3:
        raise InputError(f"need matching (M, 3) point sets, got {src.shape} and {dst.shape}")
    if not (np.all(np.isfinite(src)) and np.all(np.isfinite(dst))):
        raise InputError("rigid fit got NaN or infinite points")
    m = len(src)
    if m < 3:
        raise InputError(f"a rigid fit needs at least 3 corresponding points, got {m}")

    rng = np.random.default_rng(opts.seed)
    thr = opts.inlier_threshold_m
    best_inliers = np.zeros(m, dtype=bool)
    best_count = 0
    needed = opts.max_iterations
    extent = float(np.ptp(src, axis=0).max()) if m else 0.0
    min_area = (0.01 * extent) ** 2
    it = 0
    while it < min(needed, opts.max_iterations):
        it += 1
        idx = rng.choice(m, 3, replace=False)
        if not _non_degenerate(src[idx], min_area):
            continue
        t = weighted_kabsch(src[idx], dst[idx])
        inl = residuals(t, src, dst) < thr
        count = int(inl.sum())
        if count > best_count:
            best_count, best_inliers = count, inl
            ratio = count / m
            if ratio >= 1.0:
                break
            # adaptive stopping: iterations needed to draw one all-inlier sample with the requested confidence
            needed = int(np.ceil(np.log(1 - opts.confidence) / np.log(max(1e-12, 1 - ratio**3))))
    if best_count < 3:
        best_inliers = np.ones(m, dtype=bool)

    t = weighted_kabsch(src[best_inliers], dst[best_inliers])
    r = residuals(t, src, dst)
    scale = max(1.4826 * float(np.median(r[best_inliers])), 1e-4)
    for _ in range(opts.irls_iterations):
        w = 1.0 / (1.0 + (r / (2.385 * scale)) ** 2)  # Cauchy weights
        w[r > 3 * thr] = 0.0
        if w.sum() < 1e-9:
            break
        t_new = weighted_kabsch(src, dst, w)
        r = residuals(t_new, src, dst)
        converged = np.allclose(t_new, t, atol=1e-9)
        t = t_new
        if converged:
            break
    inliers = r < thr
    rmse = float(np.sqrt(np.mean(r[inliers] ** 2))) if inliers.any() else float("inf")
    if opts.rotation_evidence_m > 0 and inliers.sum() >= 3:
        # the best pure translation: the median shift of the rigid inliers, refined on its own inliers
        shift = np.median(dst[inliers] - src[inliers], axis=0)
        for _ in range(3):
            r_t = residuals(make_transform(np.eye(3), shift), src, dst)
            in_t = r_t < thr
            if not in_t.any():
                break
            shift = np.median(dst[in_t] - src[in_t], axis=0)
        translation = make_transform(np.eye(3), shift)
        r_t = residuals(translation, src, dst)
        in_t = r_t < thr
        rmse_t = float(np.sqrt(np.mean(r_t[in_t] ** 2))) if in_t.any() else float("inf")
        # compared on one footing: the truncated RMSE over all points (an outlier costs the threshold)
        cost_t = float(np.sqrt(np.mean(np.minimum(r_t, thr) ** 2)))
        cost = float(np.sqrt(np.mean(np.minimum(r, thr) ** 2)))
        needed = max(opts.rotation_evidence_m, opts.rotation_evidence_fraction * cost_t)
        if cost_t - cost < needed:
            return RigidFit(transform=translation, num_points=m, num_inliers=int(in_t.sum()), rmse=rmse_t)
    return RigidFit(transform=t, num_points=m, num_inliers=int(inliers.sum()), rmse=rmse)


def rotation_angle_deg(transform: np.ndarray) -> float:
    """The angle of the rotation block of a 4x4 transform, in degrees."""
    return float(np.rad2deg(Rotation.from_matrix(transform[:3, :3]).magnitude()))


def pose_error(estimate: np.ndarray, truth: np.ndarray, reference_point: np.ndarray | None = None) -> tuple[float, float]:
    """(translation error m, rotation error deg) between two transforms; translation compared at a reference point."""
    p = np.zeros(3) if reference_point is None else np.asarray(reference_point, dtype=np.float64)
    dt = float(np.linalg.norm((estimate[:3, :3] @ p + estimate[:3, 3]) - (truth[:3, :3] @ p + truth[:3, 3])))
    dr = rotation_angle_deg(np.linalg.inv(truth) @ estimate)
    return dt, dr
