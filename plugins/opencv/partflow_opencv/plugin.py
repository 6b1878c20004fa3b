"""Registers the OpenCV trackers. Cheap to import: cv2 is imported by the backend module only."""

from __future__ import annotations

from partflow.hookspecs import hookimpl
from partflow_opencv.params import LucasKanadeParams


@hookimpl
def partflow_register_backends(registry) -> None:
    registry.add("tracker", "lucas-kanade", "partflow_opencv.lucas_kanade:LucasKanadeTracker", params=LucasKanadeParams,
                 description="OpenCV pyramidal Lucas-Kanade, frame to frame, forward-backward checked")
