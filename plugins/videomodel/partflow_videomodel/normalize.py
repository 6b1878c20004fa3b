"""Network channels: RGB, depth and the part mask as five channels in [-1, 1], and the way back.

Channels (in this order, channel-first: ``(5, ..., H, W)``):

* 0-2 RGB: ``rgb / 127.5 - 1``.
* 3 depth: ``(d - d_ref) / scale`` clipped to [-1, 1], where ``d_ref`` is the median valid depth of the frame-0 part and
  ``scale`` (default 0.3 m) the depth range the channel resolves on either side of it. Depth is relative to the part so
  that the channel spends its precision where the part is, and the far background (Meta-World's sky is ~112 m away)
  saturates at +1.
* 4 part mask: +1 on the part, -1 elsewhere.

Invalid depth (0, negative or not finite: no measurement) is encoded as +1, like background beyond ``d_ref + scale``.
Decoding is exact (up to float rounding) for every value strictly inside (-1, 1). A value at or beyond +-1 (clipped,
invalid, or a network output past the range) says only that the surface is at least ``scale`` in front of or behind
the part, so it decodes to 0 m, partflow's "no measurement", and is never lifted to 3D as if it were a real depth.
``saturation`` lowers that threshold for network outputs that approach the bound without reaching it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

NUM_CHANNELS = 5
RGB_CHANNELS = slice(0, 3)
DEPTH_CHANNEL = 3
MASK_CHANNEL = 4
DEPTH_SCALE_M = 0.3


def valid_depth(depth: np.ndarray) -> np.ndarray:
    """Where ``depth`` holds a measurement: finite and > 0."""
    depth = np.asarray(depth)
    return np.isfinite(depth) & (depth > 0)


def reference_depth(depth: np.ndarray, mask: np.ndarray) -> float:
    """Median valid depth (metres) of the part ``mask`` in frame 0; of the whole frame when no part pixel has depth."""
    depth, mask = np.asarray(depth), np.asarray(mask, dtype=bool)
    if depth.shape != mask.shape:
        raise ValueError(f"depth {depth.shape} and mask {mask.shape} must have the same shape")
    valid = valid_depth(depth)
    on_part = depth[valid & mask]
    if on_part.size:
        return float(np.median(on_part))
    if valid.any():
        return float(np.median(depth[valid]))
    raise ValueError("frame 0 has no valid depth (finite, > 0) to take a reference depth from")


def rgb_to_unit(rgb: np.ndarray) -> np.ndarray:
    """uint8 RGB -> float32 in [-1, 1]."""
    if np.asarray(rgb).dtype != np.uint8:
        raise ValueError(f"rgb must be uint8, got {np.asarray(rgb).dtype}")
    return (np.asarray(rgb, dtype=np.float32) / np.float32(127.5) - np.float32(1.0)).astype(np.float32)


def unit_to_rgb(x: np.ndarray) -> np.ndarray:
    """float in [-1, 1] -> uint8 RGB (rounded; values outside the range clip to 0 / 255)."""
    return np.clip(np.rint((np.asarray(x, dtype=np.float64) + 1.0) * 127.5), 0, 255).astype(np.uint8)


def depth_to_unit(depth: np.ndarray, depth_ref: float, scale: float = DEPTH_SCALE_M) -> np.ndarray:
    """Depth (metres, 0 / non-finite where invalid) -> ``(d - d_ref) / scale`` clipped to [-1, 1]; invalid -> +1."""
    _check_depth_args(depth_ref, scale)
    depth = np.asarray(depth, dtype=np.float64)
    valid = valid_depth(depth)
    x = np.clip((np.where(valid, depth, 0.0) - depth_ref) / scale, -1.0, 1.0)
    return np.where(valid, x, 1.0).astype(np.float32)


def unit_to_depth(x: np.ndarray, depth_ref: float, scale: float = DEPTH_SCALE_M, saturation: float = 1.0) -> np.ndarray:
    """The depth channel -> metres: ``d_ref + x * scale`` where ``|x| < saturation``, else 0 (no measurement, see the
    module). With the default ``saturation=1`` it inverts :func:`depth_to_unit` exactly on every unclipped value."""
    _check_depth_args(depth_ref, scale)
    if not 0 < saturation <= 1:
        raise ValueError(f"saturation must be in (0, 1], got {saturation}")
    x = np.asarray(x, dtype=np.float64)
    depth = depth_ref + x * scale
    return np.where((np.abs(x) < saturation) & (depth > 0), depth, 0.0).astype(np.float32)


def mask_to_unit(mask: np.ndarray) -> np.ndarray:
    """bool mask -> +1 on the part, -1 elsewhere (float32)."""
    return np.where(np.asarray(mask, dtype=bool), 1.0, -1.0).astype(np.float32)


def unit_to_mask(x: np.ndarray) -> np.ndarray:
    """The mask channel -> bool (> 0 is the part)."""
    return np.asarray(x) > 0


def saturated_alike(x: np.ndarray, before: np.ndarray, tolerance: float = 0.0) -> np.ndarray:
    """Where the depth channel ``x`` saturates (``|x| >= 1 - tolerance``) on the same side as ``before`` does
    (``|before| >= 1``): the surface has not come into the channel's range, so the caller keeps ``before``'s depth (the
    far background stays measured) instead of decoding "no measurement"."""
    x, before = np.asarray(x), np.asarray(before)
    return (np.abs(x) >= 1.0 - tolerance) & (np.abs(before) >= 1.0) & (np.sign(x) == np.sign(before))


def _check_depth_args(depth_ref: float, scale: float) -> None:
    if not (np.isfinite(depth_ref) and depth_ref > 0):
        raise ValueError(f"reference depth must be a positive number of metres, got {depth_ref}")
    if not (np.isfinite(scale) and scale > 0):
        raise ValueError(f"depth scale must be a positive number of metres, got {scale}")


@dataclass
class Frames:
    """Frames decoded from network channels: ``rgb`` (..., H, W, 3) uint8, ``depth`` (..., H, W) float32 metres (0 where
    invalid or saturated), ``mask`` (..., H, W) bool."""

    rgb: np.ndarray
    depth: np.ndarray
    mask: np.ndarray


@dataclass(frozen=True)
class ChannelCodec:
    """Encodes frames of one clip into network channels and decodes them back, relative to frame 0's part depth."""

    depth_ref: float
    """Median depth (metres) of the frame-0 part."""
    depth_scale: float = DEPTH_SCALE_M
    """Depth (metres) at which the depth channel reaches +-1 either side of ``depth_ref``."""

    def __post_init__(self) -> None:
        _check_depth_args(self.depth_ref, self.depth_scale)

    @classmethod
    def from_frame0(cls, depth: np.ndarray, mask: np.ndarray, depth_scale: float = DEPTH_SCALE_M) -> ChannelCodec:
        """The codec of a clip whose frame 0 has ``depth`` (H, W) metres and part ``mask`` (H, W) bool."""
        return cls(depth_ref=reference_depth(depth, mask), depth_scale=depth_scale)

    def encode(self, rgb: np.ndarray, depth: np.ndarray, mask: np.ndarray) -> torch.Tensor:
        """``rgb`` (..., H, W, 3) uint8, ``depth`` (..., H, W) metres, ``mask`` (..., H, W) bool -> float32 tensor
        (5, ..., H, W): a frame (H, W) gives (5, H, W), a clip (T, H, W) gives (5, T, H, W)."""
        rgb, depth, mask = np.asarray(rgb), np.asarray(depth), np.asarray(mask)
        if rgb.shape[:-1] != depth.shape or depth.shape != mask.shape or rgb.shape[-1:] != (3,):
            raise ValueError(f"rgb {rgb.shape} must be depth {depth.shape} / mask {mask.shape} plus a last axis of 3")
        channels = np.concatenate([np.moveaxis(rgb_to_unit(rgb), -1, 0),
                                   depth_to_unit(depth, self.depth_ref, self.depth_scale)[None],
                                   mask_to_unit(mask)[None]], axis=0)
        return torch.from_numpy(np.ascontiguousarray(channels))

    def decode(self, x: torch.Tensor | np.ndarray, saturation: float = 1.0) -> Frames:
        """Channels (5, ..., H, W) -> :class:`Frames` (uint8 RGB, depth metres, bool mask)."""
        x = x.detach().cpu().numpy() if isinstance(x, torch.Tensor) else np.asarray(x)
        if x.shape[0] != NUM_CHANNELS:
            raise ValueError(f"expected {NUM_CHANNELS} channels first, got shape {x.shape}")
        return Frames(rgb=unit_to_rgb(np.moveaxis(x[RGB_CHANNELS], 0, -1)),
                      depth=unit_to_depth(x[DEPTH_CHANNEL], self.depth_ref, self.depth_scale, saturation),
                      mask=unit_to_mask(x[MASK_CHANNEL]))
