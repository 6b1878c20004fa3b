"""Lifting 2D tracks and a depth video to the part's 3D scene flow."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from partflow.errors import InputError
from partflow.geometry.camera import backproject, depth_edges, sample_depth
from partflow.types import RGBDVideo, SceneFlow, Tracks


@dataclass(frozen=True)
class LiftOptions:
    """Which tracked points are trusted when lifted to 3D."""

    drop_depth_edges: bool = True
    """Drop points on depth discontinuities: lifted there they jump between the part and the background."""
    edge_threshold_m: float = 0.02
    max_depth_m: float = 10.0
    """Depth beyond this is background ("sky"), not part."""


def lift_tracks(tracks: Tracks, video: RGBDVideo, options: LiftOptions | None = None) -> SceneFlow:
    """World-frame part points for every frame; a point is valid where its track is visible, inside the image and on
    valid depth (finite, > 0, below ``max_depth_m``, and off depth edges if requested)."""
    opts = options or LiftOptions()
    n, m = tracks.points.shape[:2]
    if n != video.num_frames:
        raise InputError(f"tracks have {n} frames but the video has {video.num_frames}")
    points = np.zeros((n, m, 3))
    valid = np.zeros((n, m), dtype=bool)
    for i in range(n):
        px = tracks.points[i].astype(np.float64)
        depth = video.depth[i]
        d = sample_depth(depth, np.where(tracks.visible[i][:, None], px, -1.0))
        ok = tracks.visible[i] & np.isfinite(d) & (d > 0) & (d < opts.max_depth_m)
        if opts.drop_depth_edges and ok.any():
            edges = depth_edges(depth, opts.edge_threshold_m)
            xi = np.rint(px[ok, 0]).astype(int)
            yi = np.rint(px[ok, 1]).astype(int)
            on_edge = edges[yi, xi]
            idx = np.flatnonzero(ok)
            ok[idx[on_edge]] = False
        if ok.any():
            points[i, ok] = backproject(px[ok], d[ok], video.intrinsics, video.world_from_camera)
        valid[i] = ok
    return SceneFlow(points=points, valid=valid)
