"""A learned goal model: where the part will be at the end of its motion, read from the current RGBD frame.

Retrieval (:mod:`partflow_registration.retrieval`) moves a recorded demonstration onto the current part by one
translation, so on a task whose goal moves between seeds (the peg of ``assembly``, the shelf, the hoop) the retrieved
motion ends where the *demo's* goal was. The goal model predicts the part's final position in the current scene; the
``goal-retrieval`` generator (:mod:`partflow_videomodel.goal_generator`) bends the retrieved motion to end there.

The network is a small fully convolutional U-Net on the whole frame at half resolution (RGB, depth minus the frame's
median depth, the part mask, a learned task embedding as constant channels). It outputs two maps: a heatmap whose
spatial softmax is where the part's final centroid projects in the image, and a map of that centroid's world height.
The expected pixel (soft-argmax) and the expected height under the softmax give the 3D goal: the camera ray through
the pixel meets the horizontal plane at that height. A convolution finds a peg wherever it stands, so a few recorded
goal positions per camera teach the detector for all of them (the training shifts the frames to drive that home);
the height is nearly constant per task, which a plane intersection turns into an accurate 3D point.

Targets come from recorded clips (``partflow record``): for every frame t before the last, the input is frame t
(the part partly moved, as at a replan) and the target the last frame's part centroid (mask + depth, world).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from torch.nn import functional as F

from partflow.types import CameraIntrinsics

GOAL_FORMAT = "partflow-goal-model"
IN_CHANNELS = 5  # rgb, depth relative to the frame's median, part mask


@dataclass
class GoalConfig:
    """The goal network and its input encoding (saved as ``config.json`` beside ``model.safetensors``)."""

    task_names: list[str] = field(default_factory=list)
    """The tasks it knows, in embedding order (filled from the training data)."""
    sentences: dict[str, str] = field(default_factory=dict)
    """Task name -> the task sentence of its clips (a generator is asked with the sentence)."""
    other_sentences: dict[str, list[str]] = field(default_factory=dict)
    """Task name -> the other sentences its clips were recorded with (the tabletop's pour names a cup or a mug)."""
    downsample: int = 2
    """Input frames are shrunk by this factor (320 x 240 -> 160 x 120 at 2: a peg a few pixels wide stays visible)."""
    stem_stride: int = 2
    """A strided first convolution shrinks the input by this factor before the U-Net, whose maps (and so the heatmap)
    come out at that resolution; the soft-argmax reads the goal pixel to a fraction of a map cell."""
    channels: list[int] = field(default_factory=lambda: [16, 32, 64, 128, 128])
    """Feature channels per U-Net level (each level halves the resolution)."""
    task_dims: int = 8
    """Size of the learned task embedding."""
    depth_scale: float = 0.3
    """Depth minus the frame's median, divided by this (metres), clipped to +-3."""
    heat_sigma: float = 1.5
    """Width (input pixels) of the Gaussian target of the heatmap's cross-entropy."""
    height_weight: float = 10.0
    """Weight of the height error (metres) against the pixel error (input pixels / 10)."""
    seed: int = 0

    @property
    def output_stride(self) -> int:
        """Full-resolution pixels per heatmap cell."""
        return self.downsample * self.stem_stride

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> GoalConfig:
        known = {f for f in cls.__dataclass_fields__}
        bad = sorted(set(data) - known)
        if bad:
            raise ValueError(f"unknown goal-model config key(s) {', '.join(bad)}; known: {', '.join(sorted(known))}")
        config = cls(**data)
        if config.downsample < 1 or config.stem_stride < 1 or len(config.channels) < 2 or config.depth_scale <= 0:
            raise ValueError(f"invalid goal-model config {config}")
        return config


def _block(cin: int, cout: int) -> nn.Sequential:
    groups = 8 if cout % 8 == 0 else 1
    return nn.Sequential(nn.Conv2d(cin, cout, 3, padding=1), nn.GroupNorm(groups, cout), nn.SiLU(),
                         nn.Conv2d(cout, cout, 3, padding=1), nn.GroupNorm(groups, cout), nn.SiLU())


class GoalNet(nn.Module):
    """Fully convolutional U-Net: (B, 5, H, W) frames + task index -> (B, 2, H/s, W/s) heat logits and height
    (metres), s = ``stem_stride``."""

    def __init__(self, config: GoalConfig) -> None:
        super().__init__()
        self.config = config
        ch = list(config.channels)
        self.embed = nn.Embedding(max(1, len(config.task_names)), config.task_dims)
        s = config.stem_stride
        self.stem = nn.Conv2d(IN_CHANNELS, ch[0], kernel_size=2 * s - 1 if s > 1 else 3, stride=s,
                              padding=s - 1 if s > 1 else 1)
        self.down = nn.ModuleList()
        cin = ch[0] + config.task_dims
        for c in ch:
            self.down.append(_block(cin, c))
            cin = c
        self.up = nn.ModuleList(_block(ch[i + 1] + ch[i], ch[i]) for i in range(len(ch) - 2, -1, -1))
        self.head = nn.Conv2d(ch[0], 2, 1)

    def forward(self, x: torch.Tensor, task: torch.Tensor) -> torch.Tensor:
        y = F.silu(self.stem(x))
        b, _, h, w = y.shape
        e = self.embed(task)[:, :, None, None].expand(b, -1, h, w)
        feats, y = [], torch.cat([y, e], dim=1)
        for i, block in enumerate(self.down):
            if i:
                y = F.avg_pool2d(y, 2, ceil_mode=True)
            y = block(y)
            feats.append(y)
        for block, skip in zip(self.up, reversed(feats[:-1])):
            y = F.interpolate(y, size=skip.shape[-2:], mode="bilinear", align_corners=False)
            y = block(torch.cat([y, skip], dim=1))
        return self.head(y)


def encode_goal_input(rgb: np.ndarray, depth: np.ndarray, mask: np.ndarray, config: GoalConfig) -> np.ndarray:
    """One frame (H, W, 3 uint8; H, W metres; H, W bool) as the network's input (5, H/d, W/d) float32."""
    d = config.downsample
    h, w = depth.shape
    hh, ww = h // d, w // d
    rgb = rgb[: hh * d, : ww * d].reshape(hh, d, ww, d, 3).mean(axis=(1, 3)) / 255.0
    dep = np.asarray(depth[: hh * d, : ww * d], dtype=np.float32)
    valid = np.isfinite(dep) & (dep > 0)
    med = float(np.median(dep[valid])) if valid.any() else 1.0
    rel = np.where(valid, (dep - med) / config.depth_scale, 3.0)
    rel = np.clip(rel, -3.0, 3.0).reshape(hh, d, ww, d).mean(axis=(1, 3))
    m = np.asarray(mask[: hh * d, : ww * d], dtype=np.float32).reshape(hh, d, ww, d).mean(axis=(1, 3))
    out = np.concatenate([rgb.transpose(2, 0, 1), rel[None], m[None]], axis=0)
    return out.astype(np.float32)


def _cell_grid(h: int, w: int, like: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Cell coordinates x, y of an h x w map, flattened (h*w,), in ``like``'s dtype and device."""
    ys, xs = torch.meshgrid(torch.arange(h, dtype=like.dtype, device=like.device),
                            torch.arange(w, dtype=like.dtype, device=like.device), indexing="ij")
    return xs.reshape(-1), ys.reshape(-1)


def soft_readout(maps: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Network output (B, 2, h, w) -> expected pixel (B, 2: x, y in map cells), expected height (B,), and the log
    softmax over cells (B, h*w)."""
    b, _, h, w = maps.shape
    logp = F.log_softmax(maps[:, 0].reshape(b, -1), dim=1)
    p = logp.exp()
    xs, ys = _cell_grid(h, w, maps)
    px = torch.stack([(p * xs).sum(1), (p * ys).sum(1)], dim=1)
    height = (p * maps[:, 1].reshape(b, -1)).sum(1)
    return px, height, logp


def goal_loss(maps: torch.Tensor, target_px: torch.Tensor, target_height: torch.Tensor,
              config: GoalConfig) -> torch.Tensor:
    """Cross-entropy against a Gaussian at the target pixel + L1 on the soft-argmax pixel + weighted L1 on height."""
    b, _, h, w = maps.shape
    px, height, logp = soft_readout(maps)
    xs, ys = _cell_grid(h, w, maps)
    d2 = (xs - target_px[:, :1]) ** 2 + (ys - target_px[:, 1:]) ** 2
    q = torch.softmax(-d2 / (2 * config.heat_sigma ** 2), dim=1)
    ce = -(q * logp).sum(1).mean()
    l1 = (px - target_px).abs().sum(1).mean() / 10.0
    return ce + l1 + config.height_weight * (height - target_height).abs().mean()


def pixel_to_cell(pixel: np.ndarray, config: GoalConfig) -> np.ndarray:
    """Full-resolution pixel coordinates (x, y) -> heatmap cell coordinates (pixel centres to cell centres)."""
    return (np.asarray(pixel, dtype=np.float64) + 0.5) / config.output_stride - 0.5


def cell_to_pixel(cell: np.ndarray, config: GoalConfig) -> np.ndarray:
    """Heatmap cell coordinates -> full-resolution pixel coordinates (the inverse of :func:`pixel_to_cell`)."""
    return (np.asarray(cell, dtype=np.float64) + 0.5) * config.output_stride - 0.5


def ray_plane_point(pixel: np.ndarray, height: float, intrinsics: CameraIntrinsics,
                    world_from_camera: np.ndarray) -> np.ndarray:
    """The world point where the camera ray through ``pixel`` (x, y; full-resolution image pixels) meets the
    horizontal plane ``z = height``; ValueError if the ray runs (nearly) parallel to it or the point lies behind."""
    ray_cam = np.array([(pixel[0] - intrinsics.cx) / intrinsics.fx, (pixel[1] - intrinsics.cy) / intrinsics.fy, 1.0])
    rot, origin = world_from_camera[:3, :3], world_from_camera[:3, 3]
    ray = rot @ ray_cam
    if abs(ray[2]) < 1e-6:
        raise ValueError("the camera ray through the goal pixel runs parallel to the goal's height plane")
    s = (height - origin[2]) / ray[2]
    if s <= 0:
        raise ValueError("the goal's height plane lies behind the camera along the goal pixel's ray")
    return origin + s * ray


@dataclass
class GoalPrediction:
    """What the goal model read from one frame: the goal pixel (full resolution), its height and the 3D point."""

    pixel: np.ndarray
    height: float
    point: np.ndarray
    spread_px: float
    """Standard deviation of the heatmap around its mean (full-resolution pixels): how sure the detector is."""


class GoalModel:
    """A trained goal network with its config, ready to predict (EMA weights, eval mode)."""

    def __init__(self, net: GoalNet, config: GoalConfig, path: Path | None = None,
                 device: torch.device | None = None) -> None:
        self.net = net.eval()
        self.config = config
        self.path = path
        self.device = device or torch.device("cpu")

    def task_index(self, task: str) -> int:
        """The embedding index of a task name or sentence; ConfigError listing the known tasks otherwise."""
        names = self.config.task_names
        if task in names:
            return names.index(task)
        matches = [n for n in names if task in (self.config.sentences.get(n), *self.config.other_sentences.get(n, ()))]
        if len(matches) == 1:
            return names.index(matches[0])
        from partflow.errors import ConfigError

        known = "; ".join(f"{n} ({' / '.join(repr(x) for x in self.sentences_of(n))})" for n in names)
        raise ConfigError(f"the goal model {self.path or ''} was not trained on the task {task!r}"
                          f"{' (its sentence is shared by ' + ', '.join(matches) + ')' if matches else ''}; "
                          f"it knows: {known}")

    def sentences_of(self, name: str) -> list[str]:
        """Every sentence the task ``name`` was trained with (its first one first)."""
        first = self.config.sentences.get(name, "")
        return [first, *self.config.other_sentences.get(name, ())] if first else []

    @torch.inference_mode()
    def predict(self, rgb: np.ndarray, depth: np.ndarray, mask: np.ndarray, task: str, intrinsics: CameraIntrinsics,
                world_from_camera: np.ndarray) -> GoalPrediction:
        """The part's predicted final position for one observation (full-resolution arrays)."""
        x = torch.from_numpy(encode_goal_input(rgb, depth, mask, self.config))[None].to(self.device)
        t = torch.tensor([self.task_index(task)], device=self.device)
        maps = self.net(x, t)
        px, height, logp = soft_readout(maps)
        xs, ys = _cell_grid(*maps.shape[-2:], maps)
        var = (logp[0].exp() * ((xs - px[0, 0]) ** 2 + (ys - px[0, 1]) ** 2)).sum()
        pixel = cell_to_pixel(px[0].cpu().numpy().astype(np.float64), self.config)
        hgt = float(height[0])
        point = ray_plane_point(pixel, hgt, intrinsics, np.asarray(world_from_camera, dtype=np.float64))
        spread = float(var.sqrt()) * self.config.output_stride
        return GoalPrediction(pixel=pixel, height=hgt, point=point, spread_px=spread)


def save_goal_model(folder: str | Path, net: GoalNet, config: GoalConfig, extra: dict[str, Any]) -> Path:
    """``folder/model.safetensors`` + ``folder/config.json`` (``{"format", "model": config, **extra}``), atomically."""
    from safetensors.torch import save_file

    from partflow_videomodel.checkpoint import CONFIG_FILE, WEIGHTS_FILE, atomic_replace

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu().contiguous() for k, v in net.state_dict().items()}
    tmp = folder / f".{WEIGHTS_FILE}.tmp"
    save_file(state, str(tmp), metadata={"format": GOAL_FORMAT})
    atomic_replace(tmp, folder / WEIGHTS_FILE)
    tmp = folder / f".{CONFIG_FILE}.tmp"
    tmp.write_text(json.dumps({"format": GOAL_FORMAT, "model": config.to_dict(), **extra}, indent=2) + "\n")
    atomic_replace(tmp, folder / CONFIG_FILE)
    return folder


def load_goal_model(folder: str | Path, device: str | torch.device = "cpu") -> GoalModel:
    """A goal model folder written by :func:`save_goal_model` (``partflow train-goal``); a missing, corrupt or
    mismatched file is a :class:`~partflow_videomodel.checkpoint.CheckpointError` naming it."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    from partflow_videomodel.checkpoint import (
        CONFIG_FILE,
        WEIGHTS_FILE,
        CheckpointError,
        MissingCheckpointError,
        check_state_dict,
    )

    folder = Path(folder)
    cfg_path, weights = folder / CONFIG_FILE, folder / WEIGHTS_FILE
    for path in (cfg_path, weights):
        if not path.is_file():
            raise MissingCheckpointError(f"{folder} is not a goal-model folder (`partflow train-goal --out DIR`): "
                                         f"{path.name} is missing")
    try:
        document = json.loads(cfg_path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CheckpointError(f"{cfg_path}: cannot read the goal-model config, it is truncated or corrupt ({exc})") from exc
    found = document.get("format") if isinstance(document, dict) else None
    if found != GOAL_FORMAT:
        raise CheckpointError(f"{cfg_path}: not a goal model (format {found!r}, expected {GOAL_FORMAT!r}); is this "
                              "a video-model checkpoint?")
    try:
        config = GoalConfig.from_dict(document["model"])
    except (KeyError, TypeError, ValueError) as exc:
        raise CheckpointError(f"{cfg_path}: invalid goal-model config: {exc}") from exc
    try:
        state = load_file(str(weights))
    except (SafetensorError, OSError, ValueError, RuntimeError) as exc:
        raise CheckpointError(f"{weights}: cannot read the weights, the file is truncated or corrupt "
                              f"({type(exc).__name__}: {exc})") from exc
    net = GoalNet(config)
    check_state_dict(str(weights), net.state_dict(), state)
    net.load_state_dict(state, strict=True)
    dev = torch.device(device)
    return GoalModel(net.to(dev), config, folder, dev)
