"""Registers the learned video generators. Cheap to import: torch is imported by the backend module only."""

from __future__ import annotations

from partflow.hookspecs import hookimpl
from partflow_videomodel.params import DiffusionGeneratorParams, GoalRetrievalGeneratorParams, RegressionGeneratorParams


@hookimpl
def partflow_register_backends(registry) -> None:
    registry.add("video_generator", "regression", "partflow_videomodel.generators:RegressionVideoGenerator",
                 params=RegressionGeneratorParams,
                 description="learned: part-centred factorized U-Net trained by regression (`partflow train`), one pass")
    registry.add("video_generator", "diffusion", "partflow_videomodel.generators:DiffusionVideoGenerator",
                 params=DiffusionGeneratorParams,
                 description="learned: part-centred factorized U-Net trained by diffusion (`partflow train`), DDIM")
    registry.add("video_generator", "goal-retrieval", "partflow_videomodel.goal_generator:GoalRetrievalVideoGenerator",
                 params=GoalRetrievalGeneratorParams,
                 description="learned goal: the retrieved demo's motion bent to end where a goal network "
                             "(`partflow train-goal`) puts the part")
