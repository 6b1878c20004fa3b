"""The reference a retrieval-conditioned regression network refines (``ModelConfig.reference = "retrieval"``).

The reference is what the ``retrieval`` generator (:mod:`partflow_registration.retrieval`) makes of the observation:
the recorded demonstration of the same task and camera whose frame-0 part lies nearest, its part moved onto the
current one, resampled to the model's ``frames`` future frames. It is cropped and encoded exactly like the model's
target (the same box around the frame-0 part, the same frame-0 codec), so the network's per-frame input is the
reference's change from frame 0 and its output the corrected change.

In training, each clip's reference comes from the *other* clips of its task and camera (its own file is excluded), as
at inference, where the evaluation seeds are never among the recorded ones.
"""

from __future__ import annotations

from collections.abc import Collection
from pathlib import Path
from typing import Any

import numpy as np
import torch

from partflow.errors import ConfigError
from partflow.types import CameraIntrinsics, Observation, PartMask
from partflow_videomodel.config import ModelConfig


def make_retriever(data_dir: str | Path, frames: int) -> Any:
    """A ``retrieval`` generator on the demonstrations in ``data_dir`` that returns ``frames`` future frames."""
    try:
        from partflow_registration.params import RetrievalParams
        from partflow_registration.retrieval import RetrievalGenerator
    except ImportError as exc:  # the plugin is optional for every other model
        raise ConfigError("a video model with reference = 'retrieval' needs the partflow-registration plugin "
                          f"(pip install -e plugins/registration): {exc}") from exc
    return RetrievalGenerator(RetrievalParams(data=str(data_dir), num_frames=int(frames)))


def reference_frames(retriever: Any, observation: Observation, task: str, mask: np.ndarray, side: int,
                     config: ModelConfig, exclude: Collection[str | Path] = ()) -> tuple[torch.Tensor, dict[str, Any]]:
    """The encoded reference (5, T, S, S) for one observation and part ``mask`` (H, W bool), cropped with ``side``
    around the mask like the model's input, and what the retriever reported (which demo, the offset)."""
    from partflow_videomodel.data import encode_frames

    video = retriever.retrieve(observation, task, PartMask(mask=np.asarray(mask, dtype=bool), source="reference"),
                               exclude=exclude)
    if video.num_frames != config.frames + 1:
        raise ValueError(f"the reference has {video.num_frames - 1} future frames, the model {config.frames}")
    example = encode_frames(video.rgb, video.depth, video.masks, video.intrinsics, side, config, mask0=mask)
    assert example.frames is not None
    return example.frames, dict(retriever.last_info)


def clip_observation(rgb: np.ndarray, depth: np.ndarray, intrinsics: CameraIntrinsics, world_from_camera: np.ndarray,
                     camera: str) -> Observation:
    """A recorded clip's frame 0 as the observation the retriever expects."""
    return Observation(rgb=np.ascontiguousarray(rgb), depth=np.asarray(depth, dtype=np.float32), intrinsics=intrinsics,
                       world_from_camera=np.asarray(world_from_camera, dtype=np.float64), camera=camera)
