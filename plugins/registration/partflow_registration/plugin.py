"""Registers the ``registration`` tracker and the ``retrieval`` video generator. Cheap to import: open3d and h5py are
imported by the backend modules only."""

from __future__ import annotations

from partflow.hookspecs import hookimpl
from partflow_registration.params import RegistrationParams, RetrievalParams


@hookimpl
def partflow_register_backends(registry) -> None:
    registry.add("tracker", "registration", "partflow_registration.tracker:RegistrationTracker",
                 params=RegistrationParams,
                 description="open3d ICP of the part's point cloud (video depth + per-frame masks) frame by frame, with a "
                             "rotation guard against the spurious turns of thin or round parts; needs videos with masks")
    registry.add("video_generator", "retrieval", "partflow_registration.retrieval:RetrievalGenerator",
                 params=RetrievalParams,
                 description="baseline: the recorded demonstration (same task and camera) whose part starts nearest, "
                             "moved onto the current part and splatted into the current frame")
