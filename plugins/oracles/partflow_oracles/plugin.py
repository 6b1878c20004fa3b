"""Registers the oracle backends."""

from __future__ import annotations

from partflow.hookspecs import hookimpl
from partflow_oracles.params import OracleRolloutParams, OracleTrackerParams


@hookimpl
def partflow_register_backends(registry) -> None:
    registry.add("segmenter", "sim-mask", "partflow_oracles.backends:SimMaskSegmenter", oracle=True,
                 description="ORACLE: the ground-truth part mask from the simulator's segmentation")
    registry.add("video_generator", "oracle-rollout", "partflow_oracles.backends:OracleRolloutGenerator",
                 params=OracleRolloutParams, oracle=True,
                 description="ORACLE: the scripted expert's robot-less future, rendered in a copy of the simulator")
    registry.add("tracker", "oracle", "partflow_oracles.backends:OracleTracker", params=OracleTrackerParams, oracle=True,
                 description="ORACLE: ground-truth 2D tracks, each query point carried with the part's body")
