"""Pyramidal Lucas-Kanade point tracking (OpenCV) with a forward-backward consistency check."""

from __future__ import annotations

import cv2
import numpy as np

from partflow.interfaces import Tracker
from partflow.types import PartMask, RGBDVideo, Tracks
from partflow_opencv.params import LucasKanadeParams


class LucasKanadeTracker(Tracker):
    """Follows query pixels frame to frame with ``cv2.calcOpticalFlowPyrLK``.

    Each step is tracked forward and then backward; a point whose backward track misses its start by more than
    ``fb_threshold_px``, that OpenCV reports lost, or that leaves the image is invisible from then on.
    """

    def __init__(self, params: LucasKanadeParams | None = None) -> None:
        super().__init__(params or LucasKanadeParams())

    def track(self, video: RGBDVideo, queries: np.ndarray, mask: PartMask) -> Tracks:
        p: LucasKanadeParams = self.params
        lk = {
            "winSize": (p.window, p.window),
            "maxLevel": p.levels,
            "criteria": (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, p.max_iterations, p.epsilon),
            "minEigThreshold": p.min_eigen_threshold,
        }
        grey = [cv2.cvtColor(f, cv2.COLOR_RGB2GRAY) for f in video.rgb]
        h, w = grey[0].shape
        n, m = video.num_frames, len(queries)
        points = np.zeros((n, m, 2), dtype=np.float32)
        visible = np.zeros((n, m), dtype=bool)
        points[0] = queries
        visible[0] = True
        for i in range(1, n):
            alive = np.flatnonzero(visible[i - 1])
            if alive.size == 0:
                break
            prev = points[i - 1, alive].reshape(-1, 1, 2)
            nxt, st, _ = cv2.calcOpticalFlowPyrLK(grey[i - 1], grey[i], prev, None, **lk)
            back, st_b, _ = cv2.calcOpticalFlowPyrLK(grey[i], grey[i - 1], nxt, None, **lk)
            nxt = nxt.reshape(-1, 2)
            fb = np.linalg.norm(back.reshape(-1, 2) - prev.reshape(-1, 2), axis=1)
            ok = (st.ravel() == 1) & (st_b.ravel() == 1) & (fb < p.fb_threshold_px)
            ok &= (nxt[:, 0] >= 0) & (nxt[:, 0] <= w - 1) & (nxt[:, 1] >= 0) & (nxt[:, 1] <= h - 1)
            ok &= np.all(np.isfinite(nxt), axis=1)
            points[i, alive] = np.where(ok[:, None], nxt, 0.0)
            visible[i, alive] = ok
        return Tracks(points=points, visible=visible, source="lucas-kanade")
