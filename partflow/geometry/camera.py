"""Pinhole camera geometry in OpenCV axes (+x right, +y down, +z forward)."""

from __future__ import annotations

import numpy as np

from partflow.errors import InputError
from partflow.types import CameraIntrinsics


def transform_points(pose: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 4x4 rigid transform to (..., 3) points."""
    return points @ pose[:3, :3].T + pose[:3, 3]


def backproject(pixels: np.ndarray, depth: np.ndarray, intrinsics: CameraIntrinsics,
                world_from_camera: np.ndarray | None = None) -> np.ndarray:
    """Lift (M, 2) pixel xy with their (M,) z-depths in metres to (M, 3) points (world frame if a pose is given)."""
    pixels = np.asarray(pixels, dtype=np.float64)
    depth = np.asarray(depth, dtype=np.float64)
    if pixels.ndim != 2 or pixels.shape[1] != 2:
        raise InputError(f"pixels must be (M, 2) xy coordinates, got shape {pixels.shape}")
    if depth.shape != pixels.shape[:1]:
        raise InputError(f"need one depth per pixel: {pixels.shape[0]} pixels, depth shape {depth.shape}")
    x = (pixels[:, 0] - intrinsics.cx) / intrinsics.fx * depth
    y = (pixels[:, 1] - intrinsics.cy) / intrinsics.fy * depth
    points = np.stack([x, y, depth], axis=1)
    return points if world_from_camera is None else transform_points(world_from_camera, points)


def project(points: np.ndarray, intrinsics: CameraIntrinsics,
            world_from_camera: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Project (M, 3) points (world frame if a pose is given) to (M, 2) pixel xy; also returns their camera z."""
    points = np.asarray(points, dtype=np.float64)
    if world_from_camera is not None:
        camera_from_world = np.linalg.inv(world_from_camera)
        points = transform_points(camera_from_world, points)
    z = points[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = intrinsics.fx * points[:, 0] / z + intrinsics.cx
        v = intrinsics.fy * points[:, 1] / z + intrinsics.cy
    return np.stack([u, v], axis=1), z


def depth_to_points(depth: np.ndarray, intrinsics: CameraIntrinsics, world_from_camera: np.ndarray | None = None,
                    mask: np.ndarray | None = None, stride: int = 1) -> np.ndarray:
    """The point cloud of all valid depth pixels (optionally inside ``mask``, every ``stride``-th pixel)."""
    h, w = depth.shape
    ys, xs = np.mgrid[0:h:stride, 0:w:stride]
    d = depth[ys, xs]
    keep = np.isfinite(d) & (d > 0)
    if mask is not None:
        keep &= mask[ys, xs]
    pixels = np.stack([xs[keep], ys[keep]], axis=1).astype(np.float64)
    return backproject(pixels, d[keep], intrinsics, world_from_camera)


def sample_depth(depth: np.ndarray, pixels: np.ndarray, surface_step_m: float = 0.01) -> np.ndarray:
    """Depth at (M, 2) subpixel xy; NaN outside the image.

    Bilinear where the four surrounding pixels hold valid depths within ``surface_step_m`` of each other (one
    surface: on a face inclined to the view, the nearest pixel's depth is off by half a pixel's slope, millimetres at a
    metre), the nearest pixel's depth otherwise: blending across a silhouette would invent points floating between the
    part and the background. ``surface_step_m=0`` always takes the nearest pixel."""
    h, w = depth.shape
    px = np.asarray(pixels, dtype=np.float64)
    xi = np.rint(px[:, 0]).astype(np.int64)
    yi = np.rint(px[:, 1]).astype(np.int64)
    inside = (xi >= 0) & (xi < w) & (yi >= 0) & (yi < h)
    out = np.full(len(px), np.nan)
    out[inside] = depth[yi[inside], xi[inside]]
    if surface_step_m <= 0 or not inside.any():
        return out
    x0 = np.floor(px[:, 0]).astype(np.int64)
    y0 = np.floor(px[:, 1]).astype(np.int64)
    ok = inside & (x0 >= 0) & (y0 >= 0) & (x0 + 1 < w) & (y0 + 1 < h)
    if not ok.any():
        return out
    x0, y0 = x0[ok], y0[ok]
    corners = np.stack([depth[y0, x0], depth[y0, x0 + 1], depth[y0 + 1, x0], depth[y0 + 1, x0 + 1]], axis=1)
    same = np.all(np.isfinite(corners) & (corners > 0), axis=1)
    same &= (np.nanmax(corners, axis=1) - np.nanmin(corners, axis=1)) <= surface_step_m
    fx = px[ok, 0] - x0
    fy = px[ok, 1] - y0
    blended = ((1 - fx) * (1 - fy) * corners[:, 0] + fx * (1 - fy) * corners[:, 1]
               + (1 - fx) * fy * corners[:, 2] + fx * fy * corners[:, 3])
    idx = np.flatnonzero(ok)[same]
    out[idx] = blended[same]
    return out


def sample_valid_depth(depth: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """:func:`sample_depth` with pixels that have no measurement (0, negative or NaN) also NaN."""
    out = sample_depth(depth, pixels)
    out[~(out > 0)] = np.nan
    return out


def depth_edges(depth: np.ndarray, threshold_m: float = 0.02) -> np.ndarray:
    """Pixels next to a depth discontinuity larger than ``threshold_m`` (or next to invalid depth).

    Lifting a track that sits on a silhouette gives a point on the part in one frame and on the background in the next.
    """
    d = np.where(np.isfinite(depth) & (depth > 0), depth, np.inf)
    pad = np.pad(d, 1, mode="edge")
    centre = pad[1:-1, 1:-1]
    edge = np.zeros(depth.shape, dtype=bool)
    for dy, dx in ((0, 1), (1, 0), (0, -1), (-1, 0)):
        nb = pad[1 + dy:1 + dy + depth.shape[0], 1 + dx:1 + dx + depth.shape[1]]
        with np.errstate(invalid="ignore"):
            diff = np.abs(nb - centre)
        edge |= ~np.isfinite(diff) | (diff > threshold_m)
    edge |= ~np.isfinite(d)
    return edge
