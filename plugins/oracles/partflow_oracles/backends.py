"""Oracle segmenter, video generator and tracker, generic over any suite's :class:`~partflow.interfaces.Scene`."""

from __future__ import annotations

import numpy as np

from partflow.errors import ConfigError, InputError, PlanningError
from partflow.geometry.camera import backproject, project, sample_depth, transform_points
from partflow.interfaces import Segmenter, Tracker, VideoGenerator
from partflow.types import Observation, PartMask, RGBDVideo, Tracks
from partflow_oracles.params import OracleRolloutParams, OracleTrackerParams


class SimMaskSegmenter(Segmenter):
    """ORACLE: the pixels whose simulator segmentation id belongs to the scene's target part."""

    oracle = True

    def segment(self, observation: Observation, task: str) -> PartMask:
        scene = self.require_scene()
        if observation.segmentation is None:
            raise InputError("the sim-mask oracle needs the observation's simulator segmentation; this one has none")
        mask = np.isin(observation.segmentation, scene.part_ids())
        if not mask.any():
            raise PlanningError(f"sim-mask: the target part is not visible from camera '{observation.camera}'")
        tracked = np.isin(observation.segmentation, scene.tracked_ids()) | mask
        return PartMask(mask=mask, source="sim-mask (oracle)", track_mask=tracked)


class OracleRolloutGenerator(VideoGenerator):
    """ORACLE: asks the scene for its ground-truth robot-less future (the planner's ceiling)."""

    oracle = True

    def __init__(self, params: OracleRolloutParams | None = None) -> None:
        super().__init__(params or OracleRolloutParams())

    def generate(self, observation: Observation, task: str, mask: PartMask) -> RGBDVideo:
        scene = self.require_scene()
        p: OracleRolloutParams = self.params
        video = scene.oracle_future(observation.camera, p.num_frames, spacing=p.spacing)
        video.oracle = True
        return video


class OracleTracker(Tracker):
    """ORACLE: lifts each query pixel with frame-0 depth, carries it with the part body's ground-truth pose, projects it
    back; a point is visible where it lands in the image and the rendered depth agrees (not occluded)."""

    oracle = True

    def __init__(self, params: OracleTrackerParams | None = None) -> None:
        super().__init__(params or OracleTrackerParams())

    def track(self, video: RGBDVideo, queries: np.ndarray, mask: PartMask) -> Tracks:
        if video.part_poses is None:
            raise ConfigError(
                f"the oracle tracker needs a simulator video with ground-truth part poses; '{video.source}' has none. "
                "Use it with an oracle video generator, or pick a non-oracle tracker (e.g. lucas-kanade).")
        p: OracleTrackerParams = self.params
        k, pose = video.intrinsics, video.world_from_camera
        d0 = sample_depth(video.depth[0], queries)
        ok0 = np.isfinite(d0) & (d0 > 0)
        world0 = np.zeros((len(queries), 3))
        world0[ok0] = backproject(queries[ok0], d0[ok0], k, pose)
        body0 = transform_points(np.linalg.inv(video.part_poses[0]), world0)
        h, w = video.depth.shape[1:]
        points = np.zeros((video.num_frames, len(queries), 2), dtype=np.float32)
        visible = np.zeros((video.num_frames, len(queries)), dtype=bool)
        for i in range(video.num_frames):
            world = transform_points(video.part_poses[i], body0)
            px, z = project(world, k, pose)
            inside = ok0 & np.all(np.isfinite(px), axis=1) & (z > 0)
            inside &= (px[:, 0] >= 0) & (px[:, 0] <= w - 1) & (px[:, 1] >= 0) & (px[:, 1] <= h - 1)
            rendered = sample_depth(video.depth[i], np.where(inside[:, None], px, -1.0))
            vis = inside & np.isfinite(rendered) & (np.abs(rendered - z) < p.occlusion_tolerance_m)
            points[i] = np.where(inside[:, None], px, 0.0)
            visible[i] = vis
        return Tracks(points=points, visible=visible, source="oracle (ground truth)")
