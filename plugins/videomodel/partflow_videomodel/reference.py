"""The reference a retrieval-conditioned regression network refines (``ModelConfig.reference = "retrieval"``).

The reference is what the ``retrieval`` generator (:mod:`partflow_registration.retrieval`) makes of the observation:
the recorded demonstration of the same task and camera whose frame-0 part lies nearest, its part moved onto the
current one, resampled to the model's ``frames`` future frames. It is cropped and encoded exactly like the model's
target (the same box around the frame-0 part, the same frame-0 codec), so the network's per-frame input is the
reference's change from frame 0 and its output the corrected change. A residual model's correction can be added back
to the full-resolution reference (:func:`refine_full_resolution`) instead of the whole future being rebuilt from the
64-pixel crop.

In training, each clip's reference comes from the *other* clips of its task and camera (its own file is excluded), as
at inference, where the evaluation seeds are never among the recorded ones.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from partflow.errors import ConfigError
from partflow.types import CameraIntrinsics, Observation, PartMask, RGBDVideo
from partflow_videomodel.config import ModelConfig
from partflow_videomodel.normalize import (
    DEPTH_CHANNEL,
    MASK_CHANNEL,
    NUM_CHANNELS,
    ChannelCodec,
    Frames,
    depth_to_unit,
    mask_to_unit,
    rgb_to_unit,
    saturated_alike,
    unit_to_depth,
    unit_to_mask,
    unit_to_rgb,
)
from partflow_videomodel.views import CropBox, upsample

SATURATION_TOLERANCE = 1e-3
"""How far (in depth-channel units, 0.3 mm at ``depth_scale`` 0.3 m) a correction must bring a saturated reference
pixel into the channel's range before it counts as a new surface there."""


def make_retriever(data_dir: str | Path, frames: int, options: Mapping[str, Any] | None = None) -> Any:
    """A ``retrieval`` generator on the demonstrations in ``data_dir`` that returns ``frames`` future frames, made with
    the retrieval ``options`` (``RetrievalParams`` keys: a model's :meth:`ModelConfig.retrieval_options`, so training
    and inference build the same reference; default: the retrieval generator's defaults)."""
    try:
        from partflow_registration.params import RetrievalParams
        from partflow_registration.retrieval import RetrievalGenerator
    except ImportError as exc:  # the plugin is optional for every other model
        raise ConfigError("a video model with reference = 'retrieval' needs the partflow-registration plugin "
                          f"(pip install -e plugins/registration): {exc}") from exc
    return RetrievalGenerator(RetrievalParams(data=str(data_dir), num_frames=int(frames), **dict(options or {})))


def retrieve_reference(retriever: Any, observation: Observation, task: str, mask: np.ndarray, config: ModelConfig,
                       exclude: Collection[str | Path] = (), factor: int = 1,
                       goal: np.ndarray | None = None) -> RGBDVideo:
    """The full-resolution reference video (frame 0 + ``factor x config.frames`` future frames) for one observation and
    part ``mask`` (H, W bool): the retriever's nearest demo moved onto the part (and, with ``goal``, bent to end
    there). Its every ``factor``-th frame is the ``config.frames``-frame reference (the retriever spreads frames evenly
    over the demo either way)."""
    video = retriever.retrieve(observation, task, PartMask(mask=np.asarray(mask, dtype=bool), source="reference"),
                               exclude=exclude, goal=goal)
    if video.num_frames != factor * config.frames + 1:
        raise ValueError(f"the reference has {video.num_frames - 1} future frames, the model {config.frames} "
                         f"(x {factor})")
    return video


def encode_reference(video: RGBDVideo, mask: np.ndarray, side: int, config: ModelConfig, every: int = 1) -> torch.Tensor:
    """A reference video's future frames (every ``every``-th of them) encoded (5, T, S, S), cropped with ``side``
    around the part ``mask`` like the model's input."""
    from partflow_videomodel.data import encode_frames

    if video.masks is None:
        raise ValueError("the reference video has no part masks to encode")
    keep = np.arange(0, video.num_frames, every)
    example = encode_frames(video.rgb[keep], video.depth[keep], video.masks[keep], video.intrinsics, side, config,
                            mask0=mask)
    assert example.frames is not None
    return example.frames


def reference_frames(retriever: Any, observation: Observation, task: str, mask: np.ndarray, side: int,
                     config: ModelConfig, exclude: Collection[str | Path] = ()) -> tuple[torch.Tensor, dict[str, Any]]:
    """The encoded reference (5, T, S, S) for one observation and part ``mask`` (H, W bool), cropped with ``side``
    around the mask like the model's input, and what the retriever reported (which demo, the offset)."""
    video = retrieve_reference(retriever, observation, task, mask, config, exclude)
    return encode_reference(video, mask, side, config), dict(video.info)


def interpolate_in_time(correction: np.ndarray, factor: int) -> np.ndarray:
    """A correction (C, T, S, S) of frames ``factor, 2 factor, .., T factor`` spread linearly over the frames
    ``1 .. T factor`` in between (frame 0, the observation, is never corrected): ``factor = 1`` returns it unchanged."""
    if factor == 1:
        return correction
    t = correction.shape[1]
    known = np.concatenate([np.zeros_like(correction[:, :1]), correction], axis=1)      # frames 0, f, 2f, ..
    position = np.arange(1, t * factor + 1) / factor
    lower = np.minimum(np.floor(position).astype(np.int64), t - 1)
    weight = (position - lower)[None, :, None, None]
    return (1 - weight) * known[:, lower] + weight * known[:, lower + 1]


def refine_full_resolution(reference: RGBDVideo, correction: np.ndarray, box: CropBox,
                           codec: ChannelCodec) -> Frames:
    """The reference's future frames with a residual network's ``correction`` (5, T, S, S: its output minus its input,
    in network channels of the crop ``box``) added at the image's own resolution.

    Each channel of the full-resolution reference is encoded with the clip's frame-0 ``codec``, the correction is
    upsampled into it (bilinear, :func:`~partflow_videomodel.views.upsample`; nothing changes outside the box) and the
    sum decoded, so a zero correction gives back the reference exactly (no round trip through the 64-pixel crop). Depth
    follows the crop-space rule: a pixel whose channel saturates before and after on the same side (beyond the depth
    channel's range, or no measurement) keeps the reference's depth.
    """
    if correction.ndim != 4 or correction.shape[0] != NUM_CHANNELS or correction.shape[1] != reference.num_frames - 1:
        raise ValueError(f"correction must be ({NUM_CHANNELS}, {reference.num_frames - 1}, S, S), got "
                         f"{correction.shape}")
    if reference.masks is None:
        raise ValueError("the reference video has no part masks to refine")
    rgb, depth, masks = reference.rgb[1:], np.asarray(reference.depth[1:], dtype=np.float32), reference.masks[1:]
    up = [upsample(np.asarray(correction[c], dtype=np.float64), box) for c in range(NUM_CHANNELS)]
    unit_rgb = rgb_to_unit(rgb) + np.stack(up[:3], axis=-1)
    unit_d0 = depth_to_unit(depth, codec.depth_ref, codec.depth_scale)
    unit_d = unit_d0 + up[DEPTH_CHANNEL]
    out_depth = unit_to_depth(unit_d, codec.depth_ref, codec.depth_scale)
    # float rounding in the network leaves a "zero" correction at +-1e-7: a saturated pixel comes into range only when
    # the correction brings it there by more than that
    static = saturated_alike(unit_d, unit_d0, SATURATION_TOLERANCE)
    out_depth = np.where(static, depth, out_depth).astype(np.float32)
    out_mask = unit_to_mask(mask_to_unit(masks) + up[MASK_CHANNEL])
    return Frames(rgb=unit_to_rgb(unit_rgb), depth=out_depth, mask=out_mask)


def clip_observation(rgb: np.ndarray, depth: np.ndarray, intrinsics: CameraIntrinsics, world_from_camera: np.ndarray,
                     camera: str) -> Observation:
    """A recorded clip's frame 0 as the observation the retriever expects."""
    return Observation(rgb=np.ascontiguousarray(rgb), depth=np.asarray(depth, dtype=np.float32), intrinsics=intrinsics,
                       world_from_camera=np.asarray(world_from_camera, dtype=np.float64), camera=camera)
