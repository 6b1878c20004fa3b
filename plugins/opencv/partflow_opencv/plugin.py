"""Registers the OpenCV trackers. Cheap to import: cv2 is imported by the backend modules only."""

from __future__ import annotations

from partflow.hookspecs import hookimpl
from partflow_opencv.params import DISFlowParams, LKRobustParams, LucasKanadeParams, RGBDRigidParams


@hookimpl
def partflow_register_backends(registry) -> None:
    registry.add("tracker", "lucas-kanade", "partflow_opencv.lucas_kanade:LucasKanadeTracker", params=LucasKanadeParams,
                 description="OpenCV pyramidal Lucas-Kanade, frame to frame, forward-backward checked")
    registry.add("tracker", "rgbd-rigid", "partflow_opencv.rgbd_rigid:RGBDRigidTracker", params=RGBDRigidParams,
                 description="dense RGB-D alignment of the rigid tracked region per frame, queries carried with it "
                             "(the best non-oracle tracker on the Meta-World benchmark)")
    registry.add("tracker", "lk-robust", "partflow_opencv.flow_tracks:FlowTracker", params=LKRobustParams,
                 description="Lucas-Kanade checked against depth, masks and a rigid fit; lost queries re-seeded")
    registry.add("tracker", "dis-flow", "partflow_opencv.flow_tracks:FlowTracker", params=DISFlowParams,
                 description="dense DIS optical flow at the queries, checked and re-seeded like lk-robust")
