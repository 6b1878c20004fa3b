"""Optical-flow point tracking with depth, mask and rigid-motion checks, and re-seeding of lost queries.

One tracker, two flows: sparse pyramidal Lucas-Kanade on the query points (``lk-robust``) or dense DIS / Farneback
flow sampled at them (``dis-flow``). Every step is checked forward-backward. On top of the plain flow tracker
(:mod:`partflow_opencv.lucas_kanade`), each frame:

1. the surviving tracks are lifted with the frame's depth and a rigid motion from frame 0 is fitted to them (RANSAC,
   :func:`partflow.geometry.rigid.fit_rigid`); tracks whose lifted point is off that motion by more than
   ``depth_check_m`` (a track that slid onto the background, or whose depth jumped) are dropped;
2. where the video carries per-frame part masks, a query that started on the mask must stay on it;
3. lost queries are re-seeded where the fitted motion carries them, if the depth measured there agrees (the query keeps
   its identity: it is the same 3D point of the part), and are followed by the flow from there on;
4. with ``anchor = "first"``, Lucas-Kanade also re-tracks each point directly from frame 0, started at its chained
   position, which removes the drift of chaining where the appearance allows.
"""

from __future__ import annotations

import cv2
import numpy as np

from partflow.errors import InputError
from partflow.geometry.camera import sample_valid_depth
from partflow.geometry.rigid import RigidFitOptions, fit_rigid
from partflow.interfaces import Tracker
from partflow.types import CameraIntrinsics, PartMask, RGBDVideo, Tracks
from partflow_opencv.params import FlowTrackerParams

_DIS_PRESETS = {"ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST, "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
                "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM}


def _backproject(px: np.ndarray, d: np.ndarray, k: CameraIntrinsics) -> np.ndarray:
    return np.stack([(px[:, 0] - k.cx) / k.fx * d, (px[:, 1] - k.cy) / k.fy * d, d], axis=1).astype(np.float64)


def _project(p: np.ndarray, k: CameraIntrinsics) -> np.ndarray:
    z = np.maximum(p[:, 2], 1e-6)
    return np.stack([k.fx * p[:, 0] / z + k.cx, k.fy * p[:, 1] / z + k.cy], axis=1)


def _inside(px: np.ndarray, w: int, h: int) -> np.ndarray:
    return np.all(np.isfinite(px), axis=1) & (px[:, 0] >= 0) & (px[:, 0] <= w - 1) & (px[:, 1] >= 0) & (px[:, 1] <= h - 1)


def _sample_flow(flow: np.ndarray, px: np.ndarray) -> np.ndarray:
    """Bilinear samples of a dense (H, W, 2) flow at (M, 2) pixels."""
    m = px.astype(np.float32)
    return cv2.remap(flow, m[:, 0][None, :], m[:, 1][None, :], cv2.INTER_LINEAR,
                     borderMode=cv2.BORDER_REPLICATE)[0]


class FlowTracker(Tracker):
    """Optical-flow tracks of the queries, checked against depth, masks and the fitted rigid motion.

    The returned :attr:`Tracks.info` holds the camera-frame motions per frame (``motions_camera``) and the tracks
    ``reseeded`` and ``rejected`` per frame."""

    def __init__(self, params: FlowTrackerParams | None = None) -> None:
        super().__init__(params or FlowTrackerParams())

    # ------------------------------------------------------------------------------------------------------------------
    def track(self, video: RGBDVideo, queries: np.ndarray, mask: PartMask) -> Tracks:
        p: FlowTrackerParams = self.params
        queries = np.asarray(queries, dtype=np.float32)
        if queries.ndim != 2 or queries.shape[1] != 2:
            raise InputError(f"queries must be (M, 2) pixel xy, got shape {queries.shape}")
        k = video.intrinsics
        grey = [cv2.cvtColor(f, cv2.COLOR_RGB2GRAY) for f in video.rgb]
        n, m = video.num_frames, len(queries)
        h, w = grey[0].shape
        points = np.zeros((n, m, 2), dtype=np.float32)
        visible = np.zeros((n, m), dtype=bool)
        points[0] = queries
        d0 = sample_valid_depth(video.depth[0], queries)
        visible[0] = np.isfinite(d0)
        model = _backproject(queries, np.where(visible[0], d0, 1.0), k)  # frame-0 camera points of the queries
        masks = None
        on_mask = np.zeros(m, dtype=bool)
        if p.use_masks and video.masks is not None:
            kernel = np.ones((2 * p.mask_margin_px + 1,) * 2, np.uint8)
            masks = np.stack([cv2.dilate(f.astype(np.uint8), kernel) > 0 for f in video.masks])
            on_mask = masks[0][np.rint(queries[:, 1]).astype(int), np.rint(queries[:, 0]).astype(int)]
        dis = None
        if p.flow == "dis":
            dis = cv2.DISOpticalFlow_create(_DIS_PRESETS[p.dis_preset])
            dis.setFinestScale(p.dis_finest_scale)
        motion = np.eye(4)
        velocity = np.eye(4)
        motions = [motion]
        reseeded: list[int] = []
        rejected: list[int] = []
        for i in range(1, n):
            alive = np.flatnonzero(visible[i - 1])
            prediction = velocity @ motion
            nxt = np.full((m, 2), np.nan, dtype=np.float32)
            if alive.size:
                guess = _project(model[alive] @ prediction[:3, :3].T + prediction[:3, 3], k).astype(np.float32)
                nxt[alive] = self._step(grey[i - 1], grey[i], points[i - 1, alive], guess, dis)
            if p.anchor == "first" and p.flow == "lk":
                both = np.flatnonzero(visible[0] & np.all(np.isfinite(nxt), axis=1))
                if both.size:
                    direct = self._step(grey[0], grey[i], points[0, both], nxt[both], None)
                    good = np.all(np.isfinite(direct), axis=1)
                    nxt[both[good]] = direct[good]
            ok = _inside(nxt, w, h)
            d = sample_valid_depth(video.depth[i], np.where(ok[:, None], nxt, -1.0))
            ok &= np.isfinite(d)
            if masks is not None:
                px = np.rint(np.where(ok[:, None], nxt, 0.0)).astype(int)
                ok &= ~on_mask | masks[i][px[:, 1], px[:, 0]]
            lifted = _backproject(np.where(ok[:, None], nxt, 0.0), np.where(ok, d, 1.0), k)
            fitted = None
            if ok.sum() >= max(3, p.min_fit_points):
                fit = fit_rigid(model[ok], lifted[ok], RigidFitOptions(inlier_threshold_m=p.fit_inlier_m, seed=p.seed))
                if fit.num_inliers >= max(3, p.min_fit_points):
                    fitted = fit.transform
            if fitted is not None and p.depth_check_m > 0:
                carried = model @ fitted[:3, :3].T + fitted[:3, 3]
                off = ok & (np.linalg.norm(lifted - carried, axis=1) > p.depth_check_m)
                rejected.append(int(off.sum()))
                ok &= ~off
            if fitted is not None and p.reseed:
                carried = model @ fitted[:3, :3].T + fitted[:3, 3]
                seed_px = _project(carried, k)
                lost = visible[0] & ~ok & _inside(seed_px, w, h)
                ds = sample_valid_depth(video.depth[i], np.where(lost[:, None], seed_px, -1.0))
                agree = lost & np.isfinite(ds) & (np.abs(ds - carried[:, 2]) < p.reseed_tolerance_m)
                nxt[agree] = seed_px[agree]
                ok |= agree
                reseeded.append(int(agree.sum()))
            if fitted is not None:
                velocity = fitted @ np.linalg.inv(motion) if p.predict else np.eye(4)
                motion = fitted
            motions.append(motion)
            points[i] = np.where(ok[:, None], nxt, 0.0)
            visible[i] = ok
        info = {"motions_camera": np.stack(motions), "reseeded": reseeded, "rejected": rejected}
        return Tracks(points=points, visible=visible, source=f"flow ({p.flow})", info=info)

    # ------------------------------------------------------------------------------------------------------------------
    def _step(self, prev: np.ndarray, cur: np.ndarray, pts: np.ndarray, guess: np.ndarray,
              dis: cv2.DISOpticalFlow | None) -> np.ndarray:
        """Positions of ``pts`` (frame ``prev``) in frame ``cur``, NaN where lost or failing the forward-backward
        check; Lucas-Kanade starts from ``guess``."""
        p: FlowTrackerParams = self.params
        pts = pts.astype(np.float32)
        if p.flow == "lk":
            lk = {"winSize": (p.window, p.window), "maxLevel": p.levels,
                  "criteria": (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, p.max_iterations, 0.01),
                  "minEigThreshold": p.min_eigen_threshold}
            start = (guess if p.predict else pts).astype(np.float32).reshape(-1, 1, 2).copy()
            nxt, st, _ = cv2.calcOpticalFlowPyrLK(prev, cur, pts.reshape(-1, 1, 2), start,
                                                  flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **lk)
            back, st_b, _ = cv2.calcOpticalFlowPyrLK(cur, prev, nxt, pts.reshape(-1, 1, 2).copy(),
                                                     flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **lk)
            nxt, back = nxt.reshape(-1, 2), back.reshape(-1, 2)
            ok = (st.ravel() == 1) & (st_b.ravel() == 1)
        else:
            forward, backward = self._dense(prev, cur, dis), self._dense(cur, prev, dis)
            nxt = pts + _sample_flow(forward, pts)
            back = nxt + _sample_flow(backward, nxt)
            ok = np.ones(len(pts), dtype=bool)
        ok &= np.linalg.norm(back - pts, axis=1) < p.fb_threshold_px
        return np.where(ok[:, None], nxt, np.nan).astype(np.float32)

    def _dense(self, prev: np.ndarray, cur: np.ndarray, dis: cv2.DISOpticalFlow | None) -> np.ndarray:
        """Dense (H, W, 2) flow from ``prev`` to ``cur``: DIS, or Farneback (slower, for comparison)."""
        if dis is not None:
            return dis.calc(prev, cur, None)
        return cv2.calcOpticalFlowFarneback(prev, cur, None, 0.5, self.params.levels + 1, 15, 3, 5, 1.2, 0)
