"""The text-conditioned segmentation net: a small U-Net on RGB + normalised depth whose blocks are modulated (FiLM)
by the sentence embedding; two output channels, the part and the rigid body the tracker follows."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from partflow.errors import InputError

OUTPUTS = ("part", "track")
"""The output channels: the part to hold or touch, the rigidly moving body around it (``PartMask.track_mask``)."""


@dataclass
class SegConfig:
    """The net's architecture and input encoding (stored in the checkpoint's config.json)."""

    width: int = 160
    height: int = 120
    channels: list[int] = field(default_factory=lambda: [16, 32, 64, 96])
    embed_dim: int = 384
    in_channels: int = 4

    def __post_init__(self) -> None:
        if self.width % 8 or self.height % 8 or self.width < 16 or self.height < 16:
            raise InputError(f"the net's input size must be multiples of 8 of at least 16, got {self.width}x{self.height}")
        if len(self.channels) != 4 or any(int(c) < 4 for c in self.channels):
            raise InputError(f"channels must be 4 widths of at least 4, got {self.channels}")

    def to_dict(self) -> dict:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> SegConfig:
        known = set(cls.__dataclass_fields__)
        unknown = set(d) - known
        if unknown:
            raise InputError(f"unknown model config keys {sorted(unknown)}")
        return cls(**d)


class FiLMBlock(nn.Module):
    """conv-GN-FiLM-SiLU, conv-GN-SiLU, with a residual 1x1 when widths differ."""

    def __init__(self, cin: int, cout: int, embed_dim: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(cin, cout, 3, padding=1)
        self.norm1 = nn.GroupNorm(min(8, cout // 4), cout)
        self.conv2 = nn.Conv2d(cout, cout, 3, padding=1)
        self.norm2 = nn.GroupNorm(min(8, cout // 4), cout)
        self.film = nn.Linear(embed_dim, 2 * cout)
        nn.init.zeros_(self.film.weight)
        nn.init.zeros_(self.film.bias)
        self.skip = nn.Conv2d(cin, cout, 1) if cin != cout else nn.Identity()

    def forward(self, x: torch.Tensor, e: torch.Tensor) -> torch.Tensor:
        gamma, beta = self.film(e)[:, :, None, None].chunk(2, dim=1)
        h = self.norm1(self.conv1(x)) * (1 + gamma) + beta
        h = F.silu(h)
        h = F.silu(self.norm2(self.conv2(h)))
        return h + self.skip(x)


class TextSegNet(nn.Module):
    """(B, 4, H, W) image + (B, 384) sentence embedding -> (B, 2, H, W) logits (part, track)."""

    def __init__(self, config: SegConfig) -> None:
        super().__init__()
        self.config = config
        c1, c2, c3, c4 = (int(c) for c in config.channels)
        e = config.embed_dim
        self.embed = nn.Sequential(nn.Linear(e, e), nn.SiLU())
        self.enc1 = FiLMBlock(config.in_channels, c1, e)
        self.enc2 = FiLMBlock(c1, c2, e)
        self.enc3 = FiLMBlock(c2, c3, e)
        self.mid = FiLMBlock(c3, c4, e)
        self.dec3 = FiLMBlock(c4 + c3, c3, e)
        self.dec2 = FiLMBlock(c3 + c2, c2, e)
        self.dec1 = FiLMBlock(c2 + c1, c1, e)
        self.head = nn.Conv2d(c1, len(OUTPUTS), 1)

    def forward(self, x: torch.Tensor, embedding: torch.Tensor) -> torch.Tensor:
        cfg = self.config
        if x.ndim != 4 or tuple(x.shape[1:]) != (cfg.in_channels, cfg.height, cfg.width):
            raise InputError(f"text-seg net input must be (B, {cfg.in_channels}, {cfg.height}, {cfg.width}), "
                             f"got {tuple(x.shape)}")
        if embedding.ndim != 2 or embedding.shape != (x.shape[0], cfg.embed_dim):
            raise InputError(f"text-seg net embedding must be ({x.shape[0]}, {cfg.embed_dim}), got "
                             f"{tuple(embedding.shape)}")
        e = self.embed(embedding)
        h1 = self.enc1(x, e)
        h2 = self.enc2(F.max_pool2d(h1, 2), e)
        h3 = self.enc3(F.max_pool2d(h2, 2), e)
        m = self.mid(F.max_pool2d(h3, 2), e)
        d3 = self.dec3(torch.cat([F.interpolate(m, scale_factor=2.0), h3], 1), e)
        d2 = self.dec2(torch.cat([F.interpolate(d3, scale_factor=2.0), h2], 1), e)
        d1 = self.dec1(torch.cat([F.interpolate(d2, scale_factor=2.0), h1], 1), e)
        return self.head(d1)


def encode_image(rgb: np.ndarray, depth: np.ndarray | None, config: SegConfig) -> np.ndarray:
    """(4, h, w) float32 net input from an ``H x W x 3`` uint8 image and metric depth (``None``: no depth channel):
    both shrunk to the net's size (:func:`partflow_textseg.data.make_example`'s way), then :func:`normalise_input`."""
    from partflow_textseg.data import shrink, shrink_depth

    if not isinstance(rgb, np.ndarray) or rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        raise InputError(f"text-seg needs an H x W x 3 uint8 image, got "
                         f"{getattr(rgb, 'dtype', type(rgb).__name__)} {getattr(rgb, 'shape', '')}")
    h, w = rgb.shape[:2]
    if depth is not None and (not isinstance(depth, np.ndarray) or depth.shape != (h, w)):
        raise InputError(f"text-seg depth must be {h}x{w} like the image, got {getattr(depth, 'shape', depth)}")
    small = np.clip(np.rint(shrink(rgb, config.height, config.width)), 0, 255).astype(np.uint8)
    d = (np.zeros((config.height, config.width), np.float32) if depth is None
         else shrink_depth(depth, config.height, config.width).astype(np.float32))
    return normalise_input(small, d)


def normalise_input(rgb: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """(4, h, w) float32 from an ``h x w x 3`` uint8 image and its depth in metres (0 = none): RGB in [-0.5, 0.5],
    depth divided by its median valid value, minus 1 (unit-free: any camera distance), 0 where missing."""
    d = np.asarray(depth, np.float32)
    ok = np.isfinite(d) & (d > 0)
    scale = float(np.median(d[ok])) if ok.any() else 1.0
    d = np.where(ok, d / scale - 1.0, 0.0)
    x = np.concatenate([rgb.astype(np.float32) / 255.0 - 0.5, d[..., None]], axis=2)
    return np.ascontiguousarray(x.transpose(2, 0, 1), dtype=np.float32)


def resize(t: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """(B, C, H, W) -> (B, C, height, width): area averaging when shrinking, bilinear otherwise."""
    if t.shape[-2:] == (height, width):
        return t
    if t.shape[-2] >= height and t.shape[-1] >= width:
        return F.adaptive_avg_pool2d(t, (height, width))
    return F.interpolate(t, size=(height, width), mode="bilinear", align_corners=False)
