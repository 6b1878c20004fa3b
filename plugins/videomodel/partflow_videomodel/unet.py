"""A factorized spatio-temporal U-Net for part-centred RGBD(+mask) video, small enough to train on two CPU cores.

Tensors are ``(B, C, T, H, W)``: ``T`` future frames of ``H x W`` pixels. Every residual block alternates a spatial
(1, 3, 3) and a temporal (3, 1, 1) convolution (spatial, temporal, spatial), each after GroupNorm and SiLU, with a FiLM
scale/shift from the conditioning embedding after the first convolution and a residual connection around the block.

Input per future frame (``2 * 5 + 1`` channels): the frame's own five channels (the noisy change for diffusion, zeros for
regression), frame 0's five channels (the condition, the same for every frame) and a frame-index channel
``(n + 1) / T``. The conditioning embedding is a learned task embedding, plus a sinusoidal timestep embedding through an
MLP when the network serves diffusion. The output is five channels per frame; its last convolution starts at zero, so
an untrained network predicts "no change".
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import torch
import torch.nn.functional as F
from torch import nn

from partflow_videomodel.normalize import NUM_CHANNELS

if TYPE_CHECKING:
    from partflow_videomodel.config import ModelConfig


def _groups(channels: int) -> int:
    """GroupNorm groups: 8 where they divide the channels, else the largest of 4, 2, 1 that does."""
    return next(g for g in (8, 4, 2, 1) if channels % g == 0)


def spatial_conv(c_in: int, c_out: int, stride: int = 1) -> nn.Conv3d:
    """A (1, 3, 3) convolution: within each frame."""
    return nn.Conv3d(c_in, c_out, kernel_size=(1, 3, 3), stride=(1, stride, stride), padding=(0, 1, 1))


def temporal_conv(c_in: int, c_out: int) -> nn.Conv3d:
    """A (3, 1, 1) convolution: across neighbouring frames, per pixel."""
    return nn.Conv3d(c_in, c_out, kernel_size=(3, 1, 1), padding=(1, 0, 0))


def timestep_embedding(t: torch.Tensor, dim: int, max_period: float = 10_000.0) -> torch.Tensor:
    """Sinusoidal embedding (B, dim) of timesteps ``t`` (B,)."""
    half = dim // 2
    freqs = torch.exp(-math.log(max_period) * torch.arange(half, dtype=torch.float32, device=t.device) / half)
    args = t.float()[:, None] * freqs[None]
    emb = torch.cat([torch.cos(args), torch.sin(args)], dim=1)
    return F.pad(emb, (0, dim % 2))


class ResBlock(nn.Module):
    """GN-SiLU-spatial conv, GN-FiLM-SiLU-temporal conv, GN-SiLU-spatial conv, plus a (1x1x1 if needed) skip."""

    def __init__(self, c_in: int, c_out: int, emb_dim: int) -> None:
        super().__init__()
        self.norm1 = nn.GroupNorm(_groups(c_in), c_in)
        self.conv1 = spatial_conv(c_in, c_out)
        self.norm2 = nn.GroupNorm(_groups(c_out), c_out)
        self.film = nn.Linear(emb_dim, 2 * c_out)
        self.conv2 = temporal_conv(c_out, c_out)
        self.norm3 = nn.GroupNorm(_groups(c_out), c_out)
        self.conv3 = spatial_conv(c_out, c_out)
        self.skip = nn.Identity() if c_in == c_out else nn.Conv3d(c_in, c_out, kernel_size=1)

    def forward(self, x: torch.Tensor, emb: torch.Tensor) -> torch.Tensor:
        h = self.conv1(F.silu(self.norm1(x)))
        scale, shift = self.film(emb)[:, :, None, None, None].chunk(2, dim=1)
        h = self.conv2(F.silu(self.norm2(h) * (1 + scale) + shift))
        h = self.conv3(F.silu(self.norm3(h)))
        return h + self.skip(x)


class UNet(nn.Module):
    """The video U-Net: ``forward(x, cond, task, timestep=None)`` -> (B, 5, T, H, W).

    ``channels`` are the widths of the levels (each level after the first halves the resolution, so ``H`` and ``W``
    must be multiples of ``2 ** (len(channels) - 1)``); ``frames`` the number ``T`` of future frames; ``num_tasks`` the
    size of the task embedding table; ``timestep`` whether a diffusion timestep is an input.
    """

    def __init__(self, channels: tuple[int, ...] = (32, 64, 128), frames: int = 8, num_tasks: int = 1,
                 timestep: bool = False, frame_channels: int = NUM_CHANNELS) -> None:
        super().__init__()
        channels = tuple(int(c) for c in channels)
        if not channels or any(c < 1 for c in channels):
            raise ValueError(f"channels must be a non-empty tuple of positive widths, got {channels}")
        if frames < 1 or num_tasks < 1:
            raise ValueError(f"frames and num_tasks must be >= 1, got {frames}, {num_tasks}")
        self.channels, self.frames, self.num_tasks, self.timestep = channels, int(frames), int(num_tasks), bool(timestep)
        self.frame_channels = int(frame_channels)
        emb_dim = 4 * channels[0]
        self.emb_dim = emb_dim
        self.task_embed = nn.Embedding(self.num_tasks, emb_dim)
        self.time_mlp = nn.Sequential(nn.Linear(emb_dim, emb_dim), nn.SiLU(), nn.Linear(emb_dim, emb_dim)) if timestep else None

        self.stem = spatial_conv(2 * self.frame_channels + 1, channels[0])
        self.down = nn.ModuleList()
        self.downsample = nn.ModuleList()
        prev = channels[0]
        for i, c in enumerate(channels):
            self.down.append(ResBlock(prev, c, emb_dim))
            if i < len(channels) - 1:
                self.downsample.append(spatial_conv(c, c, stride=2))
            prev = c
        self.mid = ResBlock(prev, prev, emb_dim)
        self.up = nn.ModuleList()
        self.upsample = nn.ModuleList()
        for i in reversed(range(len(channels))):
            c = channels[i]
            self.up.append(ResBlock(prev + c, c, emb_dim))
            if i > 0:
                self.upsample.append(spatial_conv(c, c))
            prev = c
        self.head_norm = nn.GroupNorm(_groups(prev), prev)
        self.head = spatial_conv(prev, self.frame_channels)
        nn.init.zeros_(self.head.weight)
        nn.init.zeros_(self.head.bias)

    @classmethod
    def from_config(cls, config: ModelConfig) -> UNet:
        """The network a :class:`~partflow_videomodel.config.ModelConfig` describes."""
        return cls(channels=config.channels, frames=config.frames, num_tasks=config.num_tasks,
                   timestep=config.objective == "diffusion")

    @property
    def multiple(self) -> int:
        """Image sides must be multiples of this."""
        return 2 ** (len(self.channels) - 1)

    def embed(self, task: torch.Tensor, timestep: torch.Tensor | None) -> torch.Tensor:
        """The conditioning embedding (B, emb_dim) of the task indices and, for diffusion, the timesteps."""
        emb = self.task_embed(task)
        if self.time_mlp is not None:
            if timestep is None:
                raise ValueError("this network was built for diffusion and needs a timestep")
            emb = emb + self.time_mlp(timestep_embedding(timestep.reshape(-1).expand(task.shape[0]), self.emb_dim))
        elif timestep is not None:
            raise ValueError("this network was built without a timestep input (regression)")
        return F.silu(emb)

    def forward(self, x: torch.Tensor, cond: torch.Tensor, task: torch.Tensor,
                timestep: torch.Tensor | None = None) -> torch.Tensor:
        """``x`` (B, 5, T, H, W) per-frame input, ``cond`` (B, 5, H, W) frame 0, ``task`` (B,) long task indices,
        ``timestep`` (B,) diffusion timesteps (diffusion networks only) -> (B, 5, T, H, W)."""
        b, c, t, h, w = x.shape
        if c != self.frame_channels or t != self.frames:
            raise ValueError(f"x must be (B, {self.frame_channels}, {self.frames}, H, W), got {tuple(x.shape)}")
        if cond.shape != (b, c, h, w):
            raise ValueError(f"cond must be {(b, c, h, w)}, got {tuple(cond.shape)}")
        if h % self.multiple or w % self.multiple:
            raise ValueError(f"image sides must be multiples of {self.multiple}, got {h}x{w}")
        if task.shape != (b,):
            raise ValueError(f"task must be (B,) = ({b},) indices, got {tuple(task.shape)}")
        emb = self.embed(task, timestep)
        index = (torch.arange(t, dtype=x.dtype, device=x.device) + 1) / t
        inputs = torch.cat([x, cond[:, :, None].expand(b, c, t, h, w), index[None, None, :, None, None].expand(b, 1, t, h, w)],
                           dim=1)
        hidden = self.stem(inputs)
        skips = []
        for i, block in enumerate(self.down):
            hidden = block(hidden, emb)
            skips.append(hidden)
            if i < len(self.downsample):
                hidden = self.downsample[i](hidden)
        hidden = self.mid(hidden, emb)
        for j, block in enumerate(self.up):
            hidden = block(torch.cat([hidden, skips.pop()], dim=1), emb)
            if j < len(self.upsample):
                hidden = self.upsample[j](F.interpolate(hidden, scale_factor=(1, 2, 2), mode="nearest"))
        return self.head(F.silu(self.head_norm(hidden)))


def count_parameters(model: nn.Module) -> int:
    """Trainable parameters of ``model``."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)
