"""The ``goal-retrieval`` video generator: retrieval with a learned goal.

``generate(observation, task, mask)`` asks the goal model (:mod:`partflow_videomodel.goal`) where the part will end
up, from the observation, its part mask and the task; then the retrieval generator
(:class:`partflow_registration.retrieval.RetrievalGenerator`) takes the nearest recorded demo of the task and camera,
moves it onto the part and bends its motion to end at the predicted goal (``retrieve(..., goal=...)``) when the
model is sure of it (its heatmap's spread at most ``max_spread_px``) and the goal can be placed in 3D (the camera
ray through its pixel meets its height's plane in front of the camera); otherwise the aligned demo is left as it is.
The frames are the demo's part splatted into the observation, as retrieval renders them; the video's ``info`` holds
the retrieval's report and the goal prediction (pixel, height, 3D point, heatmap spread, whether it was used).
Nothing here comes from the simulator.
"""

from __future__ import annotations

from typing import Any

from partflow.errors import ConfigError, InputError, PartflowError
from partflow.interfaces import VideoGenerator
from partflow.types import Observation, PartMask, RGBDVideo
from partflow_videomodel.generators import cached_load
from partflow_videomodel.goal import GoalModel, load_goal_model
from partflow_videomodel.params import GoalRetrievalGeneratorParams


class GoalRetrievalVideoGenerator(VideoGenerator):
    """The retrieved demo, bent to end at the learned goal (see the module docstring)."""

    hybrid = True  # it reads recorded demonstrations at inference: results label it HYBRID

    def __init__(self, params: GoalRetrievalGeneratorParams | None = None) -> None:
        if params is None:
            raise ConfigError("the goal-retrieval video generator needs `checkpoint` (a goal model) and `data` "
                              "(recorded demonstrations)")
        super().__init__(params)
        try:
            from partflow_registration.params import RetrievalParams
            from partflow_registration.retrieval import RetrievalGenerator
        except ImportError as exc:
            raise ConfigError("goal-retrieval needs the partflow-registration plugin (pip install -e "
                              f"plugins/registration): {exc}") from exc
        self.model: GoalModel = cached_load(params.checkpoint, params.device, load_goal_model)
        self.retriever = RetrievalGenerator(RetrievalParams(data=params.data, num_frames=params.num_frames or None,
                                                            align=params.align, scene_goal=params.scene_goal,
                                                            hinge_bend=params.hinge_bend,
                                                            appearance=params.appearance,
                                                            hinge_from_scene=params.hinge_from_scene,
                                                            scene_goal_refine=params.scene_goal_refine,
                                                            carry_tracked=params.carry_tracked))

    def generate(self, observation: Observation, task: str, mask: PartMask) -> RGBDVideo:
        if mask.mask.shape != observation.shape:
            raise InputError(f"part mask is {mask.mask.shape[1]}x{mask.mask.shape[0]} but the observation is "
                             f"{observation.shape[1]}x{observation.shape[0]}")
        if not mask.mask.any():
            raise InputError("goal-retrieval: the part mask is empty, so there is no part to move")
        self.model.task_index(task)  # an unknown task is a ConfigError of its own, not a geometry problem
        try:
            goal = self.model.predict(observation.rgb, observation.depth, mask.mask, task, observation.intrinsics,
                                      observation.world_from_camera)
        except ValueError as exc:
            if isinstance(exc, PartflowError):
                raise
            # a part near the camera's own height (the kitchen's upper slide cabinet) puts the goal's height plane
            # nearly along the rays: a prediction that misses it is no goal, and the demo is left unbent, as for an
            # unsure one (not an error that ends the episode)
            video = self.retriever.retrieve(observation, task, mask, goal=None)
            info = {**video.info, "goal_used": False, "goal_unplaced": str(exc)}
            return self._video(video, info)
        # a spread-out heatmap is a guess (measured on seeds 136-147: from frame 0 the pour goal is the same point
        # for every layout, and pick-place goals with a spread above 35 px miss the bowl by 13-47 cm)
        used = self.params.max_spread_px is None or goal.spread_px <= self.params.max_spread_px
        extra: dict[str, Any] = {}
        if used and self.params.max_goal_shift_m is not None:
            unbent = self.retriever.retrieve(observation, task, mask, goal=None)
            shift = goal_shift(unbent, goal.point)
            extra["goal_shift_m"] = shift
            if not shift <= self.params.max_goal_shift_m:         # NaN (no end points) is no check passed either
                used = False
                video = unbent
        if used or not extra:
            video = self.retriever.retrieve(observation, task, mask, goal=goal.point if used else None)
        info = {**video.info, "goal_pixel": goal.pixel.tolist(), "goal_height_m": goal.height,
                "goal_point": goal.point.tolist(), "goal_spread_px": goal.spread_px, "goal_used": used, **extra}
        return self._video(video, info)

    @staticmethod
    def _video(video: RGBDVideo, info: dict[str, Any]) -> RGBDVideo:
        return RGBDVideo(rgb=video.rgb, depth=video.depth, intrinsics=video.intrinsics,
                         world_from_camera=video.world_from_camera, masks=video.masks,
                         source=f"goal-retrieval ({video.source})", oracle=False, info=info)


def goal_shift(video: RGBDVideo, goal: Any) -> float:
    """Distance (m) from ``goal`` to the centroid of the part's points in ``video``'s last frame (NaN without any)."""
    import numpy as np

    from partflow.geometry.camera import depth_to_points

    points = depth_to_points(video.depth[-1], video.intrinsics, video.world_from_camera, mask=video.masks[-1])
    if not len(points):
        return float("nan")
    return float(np.linalg.norm(points.mean(axis=0) - np.asarray(goal, dtype=np.float64)))
