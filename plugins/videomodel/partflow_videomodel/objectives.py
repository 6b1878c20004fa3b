"""Two ways to train and run the same U-Net: deterministic regression and DDPM diffusion (v-prediction, DDIM sampling).

Both work in normalised channels (:mod:`partflow_videomodel.normalize`) and on the same target, the change of every
future frame from frame 0 (``frames - cond``, in [-2, 2]): the static scene costs the network nothing. Both weight the
pixels of the part (the union of its masks over the clip, frame 0 included) ``part_weight`` times the others, and both
return frames (``cond + change``, clipped to [-1, 1]) that :meth:`ChannelCodec.decode
<partflow_videomodel.normalize.ChannelCodec.decode>` (or :func:`decode_batch`) maps back to uint8 RGB, depth in metres
and a bool mask.

``target = "frames"`` (the design ablation) makes both predict the future frames themselves instead of the change.
``mask_channel = False`` (the other ablation) holds the mask channel at "no part" (-1) in every input and target, so
the network neither sees nor predicts a mask; the loss weights still come from the recorded masks.

Shapes: ``cond`` (B, 5, H, W) frame 0, ``frames`` (B, 5, T, H, W) the future frames, ``task`` (B,) long.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import torch

from partflow_videomodel.normalize import MASK_CHANNEL, ChannelCodec, Frames

if TYPE_CHECKING:
    from partflow_videomodel.config import ModelConfig


class VideoNet(Protocol):
    """What the objectives need of a network (``UNet`` is one)."""

    frames: int

    def __call__(self, x: torch.Tensor, cond: torch.Tensor, task: torch.Tensor,
                 timestep: torch.Tensor | None = None) -> torch.Tensor: ...


def part_weights(cond: torch.Tensor, frames: torch.Tensor, part_weight: float, weighting: str = "union") -> torch.Tensor:
    """Per-pixel loss weights, ``part_weight`` on the part's pixels and 1 elsewhere: with ``weighting = "union"``
    (B, 1, 1, H, W), the union of the part masks over the clip (frame 0 included) in every frame; with ``"frame"``
    (B, 1, T, H, W), each future frame's own part mask (see ``ModelConfig.loss_weighting``)."""
    if weighting == "frame":
        on = frames[:, MASK_CHANNEL] > 0                                              # (B, T, H, W)
        return (1.0 + (part_weight - 1.0) * on.to(frames.dtype))[:, None]
    if weighting != "union":
        raise ValueError(f"weighting must be 'union' or 'frame', got {weighting!r}")
    union = (cond[:, MASK_CHANNEL] > 0) | (frames[:, MASK_CHANNEL] > 0).any(dim=1)
    return (1.0 + (part_weight - 1.0) * union.to(frames.dtype))[:, None, None]


def hide_mask(x: torch.Tensor) -> torch.Tensor:
    """``x`` (B, 5, ...) with its mask channel held at -1 ("no part"): what a network without a mask channel sees."""
    out = x.clone()
    out[:, MASK_CHANNEL] = -1.0
    return out


def _check(cond: torch.Tensor, frames: torch.Tensor | None, task: torch.Tensor) -> None:
    if cond.ndim != 4:
        raise ValueError(f"cond must be (B, C, H, W), got {tuple(cond.shape)}")
    if frames is not None and (frames.ndim != 5 or frames.shape[:2] != cond.shape[:2] or frames.shape[3:] != cond.shape[2:]):
        raise ValueError(f"frames must be (B, C, T, H, W) matching cond {tuple(cond.shape)}, got {tuple(frames.shape)}")
    if task.shape != cond.shape[:1]:
        raise ValueError(f"task must hold one index per clip, got shape {tuple(task.shape)} for {cond.shape[0]} clips")


def _no_reference(reference: torch.Tensor | None) -> None:
    if reference is not None:
        raise ValueError("the diffusion objective takes no reference (ModelConfig.reference needs regression)")


def _future_shape(model: VideoNet, cond: torch.Tensor) -> tuple[int, ...]:
    b, c, h, w = cond.shape
    return (b, c, model.frames, h, w)


@dataclass
class RegressionObjective:
    """Predict the change from frame 0 in one deterministic pass; weighted L1 loss."""

    part_weight: float = 5.0
    weighting: str = "union"
    target: str = "change"
    residual: bool = False
    """With a reference: the network's output is added to its input (the reference), i.e. it predicts the correction."""
    mask_channel: bool = True
    """False: the mask channel is held at "no part" in the condition, the reference and the target (see the module)."""
    name = "regression"

    def __post_init__(self) -> None:
        if not self.part_weight >= 1:
            raise ValueError(f"part_weight must be >= 1, got {self.part_weight}")
        if self.target not in ("change", "frames"):
            raise ValueError(f"target must be 'change' or 'frames', got {self.target!r}")
        part_weights(torch.zeros(1, 5, 1, 1), torch.zeros(1, 5, 1, 1, 1), self.part_weight, self.weighting)  # checks

    def network_input(self, cond: torch.Tensor, shape: tuple[int, ...],
                      reference: torch.Tensor | None = None) -> torch.Tensor:
        """The network's per-frame input (B, 5, T, H, W): zeros, or with a ``reference`` (its future frames, shaped
        like the output) the reference's change from frame 0 (its frames with ``target = "frames"``), which the
        network then corrects."""
        if reference is None:
            return cond.new_zeros(shape)
        if tuple(reference.shape) != tuple(shape):
            raise ValueError(f"reference must be {tuple(shape)}, got {tuple(reference.shape)}")
        return reference if self.target == "frames" else reference - cond[:, :, None]

    def _output(self, model: VideoNet, x: torch.Tensor, cond: torch.Tensor, task: torch.Tensor) -> torch.Tensor:
        """The network's output, plus its input ``x`` (the reference; zeros without one) when ``residual``."""
        out = model(x, cond, task)
        return out + x if self.residual else out

    def loss(self, model: VideoNet, cond: torch.Tensor, frames: torch.Tensor, task: torch.Tensor,
             generator: torch.Generator | None = None, reference: torch.Tensor | None = None) -> torch.Tensor:
        """Weighted mean absolute error of the predicted change (``generator`` is unused; it keeps the signature;
        ``reference``: see :meth:`network_input`)."""
        _check(cond, frames, task)
        w = part_weights(cond, frames, self.part_weight, self.weighting)
        w = w.expand(-1, -1, frames.shape[2], -1, -1)
        if not self.mask_channel:
            cond, frames = hide_mask(cond), hide_mask(frames)
            reference = None if reference is None else hide_mask(reference)
        change = frames if self.target == "frames" else frames - cond[:, :, None]
        pred = self._output(model, self.network_input(cond, tuple(frames.shape), reference), cond, task)
        return (w * (pred - change).abs()).mean() / w.mean()

    @torch.no_grad()
    def predict(self, model: VideoNet, cond: torch.Tensor, task: torch.Tensor,
                reference: torch.Tensor | None = None) -> torch.Tensor:
        """The future frames (B, 5, T, H, W): frame 0 plus the predicted change, clipped to [-1, 1]."""
        _check(cond, None, task)
        if not self.mask_channel:
            cond = hide_mask(cond)
            reference = None if reference is None else hide_mask(reference)
        out = self._output(model, self.network_input(cond, _future_shape(model, cond), reference), cond, task)
        return (out if self.target == "frames" else cond[:, :, None] + out).clamp(-1.0, 1.0)

    def generate(self, model: VideoNet, cond: torch.Tensor, task: torch.Tensor,
                 reference: torch.Tensor | None = None, **_: object) -> torch.Tensor:
        """:meth:`predict` (sampling options are ignored): the common entry point of both objectives."""
        return self.predict(model, cond, task, reference)


def cosine_alpha_bar(timesteps: int, s: float = 0.008, max_beta: float = 0.999) -> torch.Tensor:
    """Cumulative signal fractions alpha_bar_t, t = 0 .. timesteps - 1, of the cosine schedule (Nichol & Dhariwal 2021):
    ``f(t) = cos^2(((t / T + s) / (1 + s)) pi / 2)``, alpha_bar_t = f(t + 1) / f(0), betas clipped at ``max_beta``."""
    f = [math.cos(((i / timesteps + s) / (1 + s)) * math.pi / 2) ** 2 for i in range(timesteps + 1)]
    betas = torch.tensor([min(1 - f[i + 1] / f[i], max_beta) for i in range(timesteps)], dtype=torch.float64)
    return torch.cumprod(1 - betas, dim=0)


class DiffusionObjective:
    """DDPM on the change from frame 0: cosine schedule over ``timesteps`` (100) training steps, v-prediction (or
    x0-prediction, ``prediction = "x0"``), MSE weighted like the regression; deterministic DDIM sampling (eta = 0) with
    any number of steps."""

    name = "diffusion"

    def __init__(self, timesteps: int = 100, part_weight: float = 5.0, weighting: str = "union",
                 prediction: str = "v", target: str = "change", mask_channel: bool = True) -> None:
        if timesteps < 2:
            raise ValueError(f"timesteps must be >= 2, got {timesteps}")
        if not part_weight >= 1:
            raise ValueError(f"part_weight must be >= 1, got {part_weight}")
        if prediction not in ("v", "x0"):
            raise ValueError(f"prediction must be 'v' or 'x0', got {prediction!r}")
        if target not in ("change", "frames"):
            raise ValueError(f"target must be 'change' or 'frames', got {target!r}")
        self.timesteps, self.part_weight = int(timesteps), float(part_weight)
        self.weighting, self.prediction, self.target = weighting, prediction, target
        self.mask_channel = bool(mask_channel)
        part_weights(torch.zeros(1, 5, 1, 1), torch.zeros(1, 5, 1, 1, 1), self.part_weight, self.weighting)  # checks
        self.alpha_bar = cosine_alpha_bar(self.timesteps)

    def _coefficients(self, t: torch.Tensor, like: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """sqrt(alpha_bar_t) and sqrt(1 - alpha_bar_t), shaped to broadcast against ``like`` (B, ...)."""
        ab = self.alpha_bar.to(like.device)[t.to(like.device)]
        shape = (-1,) + (1,) * (like.ndim - 1)
        return ab.sqrt().to(like.dtype).reshape(shape), (1 - ab).sqrt().to(like.dtype).reshape(shape)

    def q_sample(self, x0: torch.Tensor, t: torch.Tensor, noise: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The noisy ``x_t = a x0 + sigma eps`` and its v-target ``v = a eps - sigma x0``."""
        a, sigma = self._coefficients(t, x0)
        return a * x0 + sigma * noise, a * noise - sigma * x0

    def loss(self, model: VideoNet, cond: torch.Tensor, frames: torch.Tensor, task: torch.Tensor,
             generator: torch.Generator | None = None, reference: torch.Tensor | None = None) -> torch.Tensor:
        """Weighted mean squared error of the predicted v (or x0) at uniformly drawn timesteps (``generator`` draws t
        and noise). A ``reference`` is refused: a diffusion network's per-frame input is the noisy sample."""
        _no_reference(reference)
        _check(cond, frames, task)
        w = part_weights(cond, frames, self.part_weight, self.weighting).expand(-1, -1, frames.shape[2], -1, -1)
        if not self.mask_channel:
            cond, frames = hide_mask(cond), hide_mask(frames)
        x0 = frames if self.target == "frames" else frames - cond[:, :, None]
        t = torch.randint(0, self.timesteps, (x0.shape[0],), generator=generator, device=x0.device)
        noise = torch.randn(x0.shape, generator=generator, dtype=x0.dtype, device=x0.device)
        x_t, v = self.q_sample(x0, t, noise)
        pred = model(x_t, cond, task, t)
        goal = x0 if self.prediction == "x0" else v
        return (w * (pred - goal) ** 2).mean() / w.mean()

    def clean_estimate(self, model_out: torch.Tensor, x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """The network's estimate of the clean change x0 from its output at ``x`` (x_t) and timesteps ``t``."""
        if self.prediction == "x0":
            return model_out
        a, sigma = self._coefficients(t, x)
        return a * x - sigma * model_out

    def schedule(self, steps: int) -> list[int]:
        """The DDIM timesteps, evenly spaced from ``timesteps - 1`` down to 0 (``steps`` of them, at most ``timesteps``)."""
        if not 1 <= steps <= self.timesteps:
            raise ValueError(f"steps must be in 1..{self.timesteps}, got {steps}")
        if steps == 1:
            return [self.timesteps - 1]
        return [round((self.timesteps - 1) * (1 - i / (steps - 1))) for i in range(steps)]

    @torch.no_grad()
    def sample(self, model: VideoNet, cond: torch.Tensor, task: torch.Tensor, steps: int = 10,
               generator: torch.Generator | None = None) -> torch.Tensor:
        """DDIM (eta = 0) from Gaussian noise drawn with ``generator``: the future frames (B, 5, T, H, W) in [-1, 1].

        Each step's estimate of the change is clipped to the range that keeps ``cond + change`` in [-1, 1].
        """
        _check(cond, None, task)
        if not self.mask_channel:
            cond = hide_mask(cond)
        shape = _future_shape(model, cond)
        base = torch.zeros_like(cond) if self.target == "frames" else cond
        lo, hi = (-1.0 - base)[:, :, None], (1.0 - base)[:, :, None]
        x = torch.randn(shape, generator=generator, dtype=cond.dtype, device=cond.device)
        ts = self.schedule(steps)
        x0 = x
        for i, step in enumerate(ts):
            t = torch.full((shape[0],), step, dtype=torch.long, device=cond.device)
            a, sigma = self._coefficients(t, x)
            x0 = torch.maximum(torch.minimum(self.clean_estimate(model(x, cond, task, t), x, t), hi), lo)
            if i + 1 < len(ts):
                eps = (x - a * x0) / sigma
                a_next, sigma_next = self._coefficients(torch.full_like(t, ts[i + 1]), x)
                x = a_next * x0 + sigma_next * eps
        return base[:, :, None] + x0

    def generate(self, model: VideoNet, cond: torch.Tensor, task: torch.Tensor, steps: int = 10,
                 generator: torch.Generator | None = None, reference: torch.Tensor | None = None) -> torch.Tensor:
        """:meth:`sample`: the common entry point of both objectives (no ``reference``, see :meth:`loss`)."""
        _no_reference(reference)
        return self.sample(model, cond, task, steps=steps, generator=generator)


Objective = RegressionObjective | DiffusionObjective


def make_objective(config: ModelConfig) -> Objective:
    """The objective a :class:`~partflow_videomodel.config.ModelConfig` names."""
    if config.objective == "regression":
        return RegressionObjective(part_weight=config.part_weight, weighting=config.loss_weighting,
                                   target=config.target, residual=config.reference_residual,
                                   mask_channel=config.mask_channel)
    return DiffusionObjective(timesteps=config.train_timesteps, part_weight=config.part_weight,
                              weighting=config.loss_weighting, prediction=config.prediction, target=config.target,
                              mask_channel=config.mask_channel)


def decode_batch(x: torch.Tensor, codecs: Sequence[ChannelCodec], saturation: float = 1.0) -> list[Frames]:
    """Frames (B, 5, T, H, W) in normalised channels -> one :class:`Frames` per clip (uint8 RGB, metres, bool mask),
    each decoded with its own clip's codec (its frame-0 reference depth)."""
    if len(codecs) != x.shape[0]:
        raise ValueError(f"one codec per clip: {len(codecs)} codecs for {x.shape[0]} clips")
    return [codec.decode(x[i], saturation) for i, codec in enumerate(codecs)]
