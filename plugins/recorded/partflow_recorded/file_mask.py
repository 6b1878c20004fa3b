"""The ``file-mask`` segmenter: the part mask stored in the observation file, returned as it is.

Whatever made the mask (a person, another segmenter, a simulator's ground truth when the file was exported from a
clip) is the file's business; its ``source`` names the file. ``partflow plan --observation FILE`` sets its ``path``.
"""

from __future__ import annotations

import numpy as np

from partflow.errors import ConfigError, InputError, InputFileError
from partflow.interfaces import Segmenter
from partflow.observation_files import read_observation_file
from partflow.types import Observation, PartMask
from partflow_recorded.params import FileMaskParams


class FileMaskSegmenter(Segmenter):
    """Returns ``part_mask`` (and ``track_mask``) of the observation file at ``path``."""

    def __init__(self, params: FileMaskParams | None = None) -> None:
        super().__init__(params or FileMaskParams())

    def segment(self, observation: Observation, task: str) -> PartMask:
        p: FileMaskParams = self.params
        if not p.path:
            raise ConfigError("segmenter 'file-mask' needs the observation file: set path (partflow plan "
                              "--observation FILE sets it), or pick another segmenter with --set segmenter.name=...")
        item = read_observation_file(p.path)
        mask = item.mask()
        if mask is None:
            raise InputFileError(p.path, "part_mask", "is not in the file, and segmenter 'file-mask' returns the "
                                                      "file's own mask: add part_mask (bool H x W) to the file, or "
                                                      "pick a segmenter that finds the part, --set segmenter.name=...")
        if item.observation.shape != observation.shape or not np.array_equal(item.observation.rgb, observation.rgb):
            raise InputError(f"segmenter 'file-mask': the mask of {p.path} belongs to another image than the one "
                             "planned on; point path at the observation file itself")
        return mask
