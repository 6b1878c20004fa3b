"""Registers the file-reading backends. Cheap to import: files are read when a backend runs."""

from __future__ import annotations

from partflow.hookspecs import hookimpl
from partflow_recorded.params import FileMaskParams, RecordedParams


@hookimpl
def partflow_register_backends(registry) -> None:
    """Add the ``recorded`` video generator and the ``file-mask`` segmenter."""
    registry.add("video_generator", "recorded", "partflow_recorded.recorded:RecordedVideoGenerator",
                 params=RecordedParams,
                 description="the future read from a recorded RGBD video on disk (a human demonstration, or a clip of "
                             "partflow record: HDF5, or npz with the same fields; docs/observation-files.md); not "
                             "generated, the video's own source is named in the plan")
    registry.add("segmenter", "file-mask", "partflow_recorded.file_mask:FileMaskSegmenter", params=FileMaskParams,
                 description="the part mask stored in the observation file (part_mask, track_mask); partflow plan "
                             "--observation fills in its path")
