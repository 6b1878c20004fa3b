"""The learned video model (partflow-videomodel): views, channels, the U-Net, both objectives, config and checkpoints.

Everything runs on tiny configs on one CPU thread; the training tests overfit one synthetic clip (a moving square).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from partflow_videomodel.checkpoint import load_checkpoint, save_checkpoint
from partflow_videomodel.config import ModelConfig
from partflow_videomodel.normalize import (
    MASK_CHANNEL,
    ChannelCodec,
    depth_to_unit,
    mask_to_unit,
    reference_depth,
    rgb_to_unit,
    unit_to_depth,
    unit_to_mask,
    unit_to_rgb,
)
from partflow_videomodel.objectives import (
    DiffusionObjective,
    RegressionObjective,
    cosine_alpha_bar,
    make_objective,
    part_weights,
)
from partflow_videomodel.unet import UNet, count_parameters
from partflow_videomodel.views import (
    CropBox,
    covering_side,
    crop_box,
    crop_depth,
    crop_mask,
    crop_rgb,
    part_view,
    paste,
    upsample,
)

from partflow.types import CameraIntrinsics

H, W = 240, 320


@pytest.fixture(autouse=True)
def one_thread(one_torch_thread):
    """Every test here runs torch on one thread (see conftest)."""


def moving_square(size: int = 16, frames: int = 4) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Frames 0..frames of a yellow 4x4 square (0.9 m) sliding 2 px per frame right over a graded wall (1.0 m)."""
    n = frames + 1
    xx = np.mgrid[0:size, 0:size][1]
    rgb = np.zeros((n, size, size, 3), np.uint8)
    rgb[..., 0] = xx * 255 // size
    rgb[..., 2] = 80
    depth = np.full((n, size, size), 1.0, np.float32)
    mask = np.zeros((n, size, size), bool)
    for i in range(n):
        mask[i, 6:10, 3 + 2 * i:7 + 2 * i] = True
    rgb[mask] = (255, 255, 0)
    depth[mask] = 0.9
    return rgb, depth, mask


def encoded_square(batch: int = 1) -> tuple[ChannelCodec, torch.Tensor, torch.Tensor, torch.Tensor]:
    rgb, depth, mask = moving_square()
    codec = ChannelCodec.from_frame0(depth[0], mask[0])
    x = codec.encode(rgb, depth, mask)                                       # (5, 5, 16, 16)
    cond, frames = x[:, 0][None].repeat(batch, 1, 1, 1), x[:, 1:][None].repeat(batch, 1, 1, 1, 1)
    return codec, cond, frames, torch.zeros(batch, dtype=torch.long)


def scene(seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A 320x240 RGBD frame: textured wall at 2 m, a 40x30 px box at 1 m (the part), a strip without depth."""
    rng = np.random.default_rng(seed)
    rgb = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    depth = np.full((H, W), 2.0, np.float32)
    depth[:, :10] = 0.0
    mask = np.zeros((H, W), bool)
    mask[100:130, 150:190] = True
    depth[mask] = 1.0
    return rgb, depth, mask


# ----------------------------------------------------------------------------------------------------------------------
# the network


def test_unet_output_shape_on_a_tiny_config():
    model = UNet(channels=(8, 16), frames=4, num_tasks=3)
    x, cond = torch.randn(2, 5, 4, 16, 16), torch.randn(2, 5, 16, 16)
    out = model(x, cond, torch.tensor([0, 2]))
    assert out.shape == (2, 5, 4, 16, 16)
    with pytest.raises(ValueError, match="timestep"):
        model(x, cond, torch.tensor([0, 2]), torch.tensor([3, 4]))
    with pytest.raises(ValueError, match="multiples of 2"):
        model(torch.randn(1, 5, 4, 15, 15), torch.randn(1, 5, 15, 15), torch.tensor([0]))
    diffusion = UNet(channels=(8, 16), frames=4, timestep=True)
    assert diffusion(x, cond, torch.tensor([0, 0]), torch.tensor([3, 99])).shape == (2, 5, 4, 16, 16)
    with pytest.raises(ValueError, match="needs a timestep"):
        diffusion(x, cond, torch.tensor([0, 0]))


def test_default_config_has_one_to_three_million_parameters():
    for objective in ("regression", "diffusion"):
        n = count_parameters(UNet.from_config(ModelConfig(objective=objective)))
        assert 1_000_000 <= n <= 3_000_000, (objective, n)


def test_task_embedding_and_frame_index_change_the_output():
    torch.manual_seed(0)
    model = UNet(channels=(8, 16), frames=4, num_tasks=2)
    torch.nn.init.normal_(model.head.weight, std=0.1)                      # the head starts at zero
    x, cond = torch.zeros(1, 5, 4, 16, 16), torch.randn(1, 5, 16, 16)
    a, b = model(x, cond, torch.tensor([0])), model(x, cond, torch.tensor([1]))
    assert not torch.allclose(a, b)
    assert not torch.allclose(a[:, :, 0], a[:, :, -1])                     # same input per frame, told apart by the index


def test_untrained_regression_predicts_no_change():
    _, cond, _, task = encoded_square()
    model = UNet(channels=(8, 16), frames=4)
    out = RegressionObjective().predict(model, cond, task)
    assert out.shape == (1, 5, 4, 16, 16)
    assert torch.equal(out, cond[:, :, None].expand_as(out))


# ----------------------------------------------------------------------------------------------------------------------
# the objectives


def test_cosine_schedule_runs_from_signal_to_noise():
    ab = cosine_alpha_bar(100)
    assert ab.shape == (100,)
    assert ab[0] > 0.999 and ab[-1] < 1e-3
    assert torch.all(ab[1:] < ab[:-1])


def test_ddim_sampler_shape_determinism_and_step_counts():
    torch.manual_seed(0)
    model = UNet(channels=(8, 16), frames=4, timestep=True)
    torch.nn.init.normal_(model.head.weight, std=0.05)
    _, cond, _, task = encoded_square(batch=2)
    objective = DiffusionObjective()
    a = objective.sample(model, cond, task, steps=10, generator=torch.Generator().manual_seed(7))
    b = objective.sample(model, cond, task, steps=10, generator=torch.Generator().manual_seed(7))
    c = objective.sample(model, cond, task, steps=10, generator=torch.Generator().manual_seed(8))
    assert a.shape == (2, 5, 4, 16, 16)
    assert torch.equal(a, b)
    assert not torch.allclose(a, c)
    for steps in (1, 5):
        out = objective.sample(model, cond, task, steps=steps, generator=torch.Generator().manual_seed(7))
        assert out.shape == (2, 5, 4, 16, 16) and torch.isfinite(out).all()
        assert out.min() >= -1 and out.max() <= 1
    assert objective.schedule(5) == [99, 74, 50, 25, 0]
    assert objective.schedule(1) == [99]
    with pytest.raises(ValueError):
        objective.schedule(0)


class OracleV(torch.nn.Module):
    """Returns the exact v of a known change x0 at any (x_t, t): a perfect network."""

    def __init__(self, objective: DiffusionObjective, x0: torch.Tensor, frames: int) -> None:
        super().__init__()
        self.objective, self.x0, self.frames = objective, x0, frames
        self.calls = 0

    def forward(self, x, cond, task, timestep=None):
        self.calls += 1
        a, sigma = self.objective._coefficients(timestep, x)
        return (a * x - self.x0) / sigma


def test_ddim_with_a_perfect_network_returns_the_true_frames():
    objective = DiffusionObjective()
    _, cond, frames, task = encoded_square()
    x0 = frames - cond[:, :, None]
    t = torch.tensor([37])
    x_t, v = objective.q_sample(x0, t, torch.randn(x0.shape, generator=torch.Generator().manual_seed(0)))
    a, sigma = objective._coefficients(t, x0)
    assert torch.allclose(a * x_t - sigma * v, x0, atol=1e-5)               # v-parametrisation inverts
    for steps in (1, 4, 10):
        oracle = OracleV(objective, x0, frames=4)
        out = objective.sample(oracle, cond, task, steps=steps, generator=torch.Generator().manual_seed(1))
        assert oracle.calls == steps
        assert torch.allclose(out, frames, atol=1e-4)


def test_regression_overfits_a_moving_square():
    codec, cond, frames, task = encoded_square()
    torch.manual_seed(0)
    model = UNet(channels=(8, 16), frames=4)
    objective = RegressionObjective()
    optimiser = torch.optim.AdamW(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(200):
        loss = objective.loss(model, cond, frames, task)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        losses.append(loss.item())
    assert min(losses[-10:]) < losses[0] / 10, (losses[0], losses[-10:])
    decoded = codec.decode(objective.predict(model, cond, task)[0])
    true_mask = moving_square()[2][1:]
    inter = (decoded.mask & true_mask).sum(axis=(1, 2))
    union = (decoded.mask | true_mask).sum(axis=(1, 2))
    assert np.all(inter / union > 0.7), inter / union                       # the square moved where it should
    assert np.abs(decoded.depth[-1][true_mask[-1]] - 0.9).max() < 0.03       # and carries its depth


def test_diffusion_training_loss_falls():
    _, cond, frames, task = encoded_square(batch=4)
    torch.manual_seed(0)
    model = UNet(channels=(8, 16), frames=4, timestep=True)
    objective = DiffusionObjective()

    def held_out_loss() -> float:                                             # fixed timesteps and noise
        with torch.no_grad():
            return float(np.mean([objective.loss(model, cond, frames, task, generator=torch.Generator().manual_seed(k))
                                  for k in range(4)]))

    before = held_out_loss()
    optimiser = torch.optim.AdamW(model.parameters(), lr=3e-3)
    generator = torch.Generator().manual_seed(0)
    for _ in range(150):
        loss = objective.loss(model, cond, frames, task, generator=generator)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    after = held_out_loss()
    assert after < 0.5 * before, (before, after)


def test_part_pixels_weigh_part_weight_times_the_others():
    _, cond, frames, task = encoded_square()
    w = part_weights(cond, frames, 5.0)
    union = torch.from_numpy(moving_square()[2].any(axis=0))
    assert w.shape == (1, 1, 1, 16, 16)
    assert torch.equal(w[0, 0, 0], torch.where(union, 5.0, 1.0))

    class Offset(torch.nn.Module):                                        # predicts the true change plus an error
        frames = 4

        def __init__(self, where: torch.Tensor) -> None:
            super().__init__()
            self.where = where

        def forward(self, x, cond_, task_, timestep=None):
            return frames - cond_[:, :, None] + 0.1 * self.where.to(x.dtype)

    background = ~union & (torch.arange(16)[:, None] < 4)                 # top rows, away from the square
    on_part = RegressionObjective().loss(Offset(union), cond, frames, task).item()
    off_part = RegressionObjective().loss(Offset(background), cond, frames, task).item()
    assert on_part > 0 and off_part > 0
    # the same error per pixel costs five times as much on the part
    assert on_part / union.sum().item() == pytest.approx(5 * off_part / background.sum().item(), rel=1e-5)


def test_frame_weighting_follows_each_frames_own_mask():
    _, cond, frames, _ = encoded_square()
    w = part_weights(cond, frames, 4.0, "frame")
    masks = torch.from_numpy(moving_square()[2][1:])                       # the future frames' masks (T, H, W)
    assert w.shape == (1, 1, 4, 16, 16)
    assert torch.equal(w[0, 0], torch.where(masks, 4.0, 1.0))
    with pytest.raises(ValueError, match="weighting"):
        part_weights(cond, frames, 4.0, "everywhere")


def test_frame_weighting_keeps_an_uncertain_part_that_union_weighting_erases():
    """Under doubt about where a part went, the symmetric union loss's optimum is "nowhere"; the frame-weighted one keeps
    the part wherever it is likely enough. A row of 3 pixels, 2 future frames: at frame 1 the part is on one of the 3
    pixels (equally likely), at frame 2 it covers all of them (so every pixel is in every clip's union)."""
    cond = -torch.ones(1, 5, 1, 3)
    clips = []
    for j in range(3):
        f = -torch.ones(1, 5, 2, 1, 3)
        f[:, MASK_CHANNEL, 0, 0, j] = 1.0
        f[:, MASK_CHANNEL, 1] = 1.0
        clips.append(f)
    task = torch.zeros(1, dtype=torch.long)

    class Constant(torch.nn.Module):                                           # the same frame-1 mask everywhere
        frames = 2

        def __init__(self, mask_change: float) -> None:
            super().__init__()
            self.mask_change = mask_change

        def forward(self, x, cond_, task_, timestep=None):
            out = torch.zeros_like(x)
            out[:, MASK_CHANNEL, 0] = self.mask_change
            out[:, MASK_CHANNEL, 1] = 2.0                                      # frame 2 is certain and right
            return out

    def expected_loss(weighting: str, mask_change: float) -> float:
        objective = RegressionObjective(part_weight=5.0, weighting=weighting)
        return sum(objective.loss(Constant(mask_change), cond, f, task).item() for f in clips)

    assert expected_loss("union", 0.0) < expected_loss("union", 2.0)          # symmetric: predict no part
    assert expected_loss("frame", 2.0) < expected_loss("frame", 0.0)          # asymmetric: keep it on all three


def test_ddim_with_a_perfect_x0_network_returns_the_true_frames():
    objective = DiffusionObjective(prediction="x0")
    _, cond, frames, task = encoded_square()
    x0 = frames - cond[:, :, None]

    class OracleX0(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.frames, self.calls = 4, 0

        def forward(self, x, cond_, task_, timestep=None):
            self.calls += 1
            return x0

    for steps in (1, 3):
        oracle = OracleX0()
        out = objective.sample(oracle, cond, task, steps=steps, generator=torch.Generator().manual_seed(2))
        assert oracle.calls == steps
        assert torch.allclose(out, frames, atol=1e-5)
    with pytest.raises(ValueError, match="prediction"):
        DiffusionObjective(prediction="eps")


@pytest.mark.parametrize("objective", [RegressionObjective(target="frames"),
                                       DiffusionObjective(prediction="x0", target="frames")])
def test_whole_frame_targets_are_the_frames_themselves(objective):
    _, cond, frames, task = encoded_square()

    class Perfect(torch.nn.Module):                                        # returns the whole future frames
        frames = 4

        def forward(self, x, cond_, task_, timestep=None):
            return frames

    assert objective.loss(Perfect(), cond, frames, task, generator=torch.Generator().manual_seed(0)).item() < 1e-10
    out = objective.generate(Perfect(), cond, task, steps=2, generator=torch.Generator().manual_seed(0))
    assert torch.allclose(out, frames, atol=1e-5)


@pytest.mark.parametrize("objective", [RegressionObjective(mask_channel=False),
                                       DiffusionObjective(prediction="x0", mask_channel=False)])
def test_without_the_mask_channel_the_network_neither_sees_nor_predicts_a_mask(objective):
    _, cond, frames, task = encoded_square()
    seen = []

    class Perfect(torch.nn.Module):                                        # returns the RGB-D change, records its inputs
        frames = 4

        def forward(self, x, cond_, task_, timestep=None):
            seen.append(cond_.clone())
            change = frames - cond[:, :, None]
            change[:, MASK_CHANNEL] = 0.0                                   # no mask motion to predict
            return change

    loss = objective.loss(Perfect(), cond, frames, task, generator=torch.Generator().manual_seed(0))
    assert loss.item() < 1e-10                                             # the moving mask is not in the target
    out = objective.generate(Perfect(), cond, task, steps=2, generator=torch.Generator().manual_seed(0))
    assert all(torch.all(c[:, MASK_CHANNEL] == -1.0) for c in seen)        # the condition's mask is hidden
    assert torch.allclose(out[:, :MASK_CHANNEL], frames[:, :MASK_CHANNEL], atol=1e-5)
    assert torch.all(out[:, MASK_CHANNEL] == -1.0)                         # no part mask comes out
    assert cond[0, MASK_CHANNEL].max() == 1.0                               # the caller's tensors are left alone
    # the loss still weighs the recorded part's pixels: an error there costs more than the same error elsewhere
    def off_by(where):
        class Off(Perfect):
            def forward(self, x, cond_, task_, timestep=None):
                out_ = super().forward(x, cond_, task_, timestep)
                out_[:, 0][:, :, where] += 0.5
                return out_
        return objective.loss(Off(), cond, frames, task, generator=torch.Generator().manual_seed(0)).item()

    part = torch.zeros(16, 16, dtype=torch.bool)
    part[6:10, 3:7] = True                                                  # the square at frame 0
    far = torch.zeros(16, 16, dtype=torch.bool)
    far[12:16, 12:16] = True
    assert off_by(part) > 2 * off_by(far)


def test_make_objective_follows_the_config():
    assert isinstance(make_objective(ModelConfig()), RegressionObjective)
    diffusion = make_objective(ModelConfig(objective="diffusion", train_timesteps=50, part_weight=2.0))
    assert isinstance(diffusion, DiffusionObjective) and diffusion.timesteps == 50 and diffusion.part_weight == 2.0
    x0 = make_objective(ModelConfig(objective="diffusion", prediction="x0", loss_weighting="frame"))
    assert x0.prediction == "x0" and x0.weighting == "frame"
    assert make_objective(ModelConfig(loss_weighting="frame")).weighting == "frame"
    assert make_objective(ModelConfig(target="frames")).target == "frames"
    assert not make_objective(ModelConfig(mask_channel=False)).mask_channel
    assert not make_objective(ModelConfig(objective="diffusion", mask_channel=False)).mask_channel
    for bad in ({"loss_weighting": "all"}, {"prediction": "eps"}, {"view": "robot"}, {"target": "flow"}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            ModelConfig(**bad)


# ----------------------------------------------------------------------------------------------------------------------
# channels


def test_depth_normalisation_round_trip_is_exact_on_unclipped_values():
    rng = np.random.default_rng(0)
    d_ref, scale = 1.37, 0.3
    depth = (d_ref + rng.uniform(-0.2999, 0.2999, (64, 64))).astype(np.float32)
    x = depth_to_unit(depth, d_ref, scale)
    assert x.dtype == np.float32 and np.abs(x).max() < 1
    back = unit_to_depth(x, d_ref, scale)
    np.testing.assert_allclose(back, depth, rtol=2e-7, atol=0)                 # float32 rounding only (asked: 1e-6)
    # clipped values and missing depth saturate at the bound and decode to "no measurement"
    special = np.array([d_ref + 0.5, d_ref - 0.31, 112.0, 0.0, np.nan], np.float32)
    x = depth_to_unit(special, d_ref, scale)
    np.testing.assert_array_equal(x, [1, -1, 1, 1, 1])
    np.testing.assert_array_equal(unit_to_depth(x, d_ref, scale), 0.0)
    assert unit_to_depth(np.array([0.97]), d_ref, scale, saturation=0.95)[0] == 0.0
    with pytest.raises(ValueError):
        depth_to_unit(depth, 0.0, scale)


def test_rgb_and_mask_channels_round_trip():
    rgb = np.arange(256, dtype=np.uint8).reshape(16, 16)[..., None].repeat(3, axis=-1)
    x = rgb_to_unit(rgb)
    assert x.min() == -1 and x.max() == 1
    np.testing.assert_array_equal(unit_to_rgb(x), rgb)
    mask = np.eye(5, dtype=bool)
    np.testing.assert_array_equal(unit_to_mask(mask_to_unit(mask)), mask)
    assert set(np.unique(mask_to_unit(mask))) == {-1.0, 1.0}


def test_codec_encodes_a_clip_relative_to_the_part_and_decodes_it():
    rgb, depth, mask = moving_square()
    depth[0, 0, 0] = 0.0                                                    # a pixel without depth
    codec = ChannelCodec.from_frame0(depth[0], mask[0], depth_scale=0.3)
    assert codec.depth_ref == pytest.approx(0.9)
    x = codec.encode(rgb, depth, mask)
    assert x.shape == (5, 5, 16, 16) and x.dtype == torch.float32
    assert x[3, 1][torch.from_numpy(mask[1])].abs().max() < 1e-6            # the part sits at depth 0
    frames = codec.decode(x)
    np.testing.assert_array_equal(frames.rgb, rgb)
    np.testing.assert_array_equal(frames.mask, mask)
    np.testing.assert_allclose(frames.depth, depth, rtol=1e-6)
    assert frames.depth[0, 0, 0] == 0.0


def test_reference_depth_is_the_median_of_valid_part_depth():
    depth = np.array([[1.0, 2.0, 0.0], [3.0, np.nan, 9.0]], np.float32)
    mask = np.array([[True, True, True], [True, True, False]])
    assert reference_depth(depth, mask) == pytest.approx(2.0)
    assert reference_depth(depth, np.zeros_like(mask)) == pytest.approx(2.5)  # no part depth: whole frame
    with pytest.raises(ValueError):
        reference_depth(np.zeros((2, 2), np.float32), np.ones((2, 2), bool))


# ----------------------------------------------------------------------------------------------------------------------
# views


def test_crop_intrinsics_project_like_the_full_image_through_the_box():
    full = CameraIntrinsics.from_fovy(45.0, W, H)
    rng = np.random.default_rng(1)
    points = np.column_stack([rng.uniform(-0.3, 0.3, 50), rng.uniform(-0.2, 0.2, 50), rng.uniform(0.8, 2.0, 50)])

    def project(k: CameraIntrinsics, p: np.ndarray) -> np.ndarray:
        return np.column_stack([k.fx * p[:, 0] / p[:, 2] + k.cx, k.fy * p[:, 1] / p[:, 2] + k.cy])

    for box in (CropBox(x0=92, y0=33, side=160, size=64, image_width=W, image_height=H),
                CropBox(x0=-20, y0=200, side=53, size=64, image_width=W, image_height=H)):
        crop = box.crop_intrinsics(full)
        assert (crop.width, crop.height) == (64, 64)
        np.testing.assert_allclose(project(crop, points), box.to_crop(project(full, points)), atol=1e-9)
        np.testing.assert_allclose(box.to_full(box.to_crop(project(full, points))), project(full, points), atol=1e-9)
    # the box's corners: full pixel x0 - 0.5 (left edge of its first pixel) is the crop's left edge -0.5
    box = CropBox(x0=92, y0=33, side=160, size=64, image_width=W, image_height=H)
    np.testing.assert_allclose(box.to_crop([[91.5, 32.5], [251.5, 192.5]]), [[-0.5, -0.5], [63.5, 63.5]])


@pytest.mark.parametrize("side", [160, 64, 37])
def test_crop_content_agrees_with_the_crop_intrinsics(side):
    """A bright blob rendered at a 3D point's projection lands, in the crop, where the crop intrinsics project it."""
    full = CameraIntrinsics.from_fovy(45.0, W, H)
    point = np.array([0.05, -0.03, 1.2])
    x, y = full.fx * point[0] / point[2] + full.cx, full.fy * point[1] / point[2] + full.cy
    yy, xx = np.mgrid[0:H, 0:W]
    blob = np.exp(-((xx - x) ** 2 + (yy - y) ** 2) / (2 * 3.0 ** 2))
    rgb = np.repeat(np.rint(blob * 255).astype(np.uint8)[..., None], 3, axis=-1)
    mask = blob > 0.3
    view = part_view(rgb, np.where(mask, 1.0, 2.0).astype(np.float32), mask, full, side, size=64)
    k = view.intrinsics
    expected = [k.fx * point[0] / point[2] + k.cx, k.fy * point[1] / point[2] + k.cy]
    weight = view.rgb[..., 0].astype(np.float64)
    vv, uu = np.mgrid[0:64, 0:64]
    centroid = [(weight * uu).sum() / weight.sum(), (weight * vv).sum() / weight.sum()]
    np.testing.assert_allclose(centroid, expected, atol=0.05)
    assert abs(expected[0] - 31.5) < 1 and abs(expected[1] - 31.5) < 1       # the part is centred


@pytest.mark.parametrize("side", [160, 64, 37])
def test_crop_mask_and_depth_sample_at_the_crop_pixel_centres(side):
    """A disc's mask and depth land in the crop where the box maps the disc's centre (no half-pixel shift)."""
    centre = np.array([170.3, 114.6])
    yy, xx = np.mgrid[0:H, 0:W]
    disc = (xx - centre[0]) ** 2 + (yy - centre[1]) ** 2 < (side / 3) ** 2
    box = crop_box(disc, side, size=64)
    expected = box.to_crop([xx[disc].mean(), yy[disc].mean()])
    vv, uu = np.mgrid[0:64, 0:64]
    for crop in (crop_mask(disc, box), crop_depth(np.where(disc, 1.0, 0.0).astype(np.float32), box) > 0):
        np.testing.assert_allclose([uu[crop].mean(), vv[crop].mean()], expected, atol=0.15)


def test_crop_box_is_centred_on_the_part_and_handles_the_border():
    mask = np.zeros((H, W), bool)
    mask[100:130, 150:191] = True                                          # bbox centre (170, 114.5)
    box = crop_box(mask, 61, size=64)
    assert (box.x0 + 30, box.y0 + 30) == (170, 115)
    corner = np.zeros((H, W), bool)
    corner[0:10, 310:320] = True
    shifted = crop_box(corner, 50)
    assert (shifted.x0, shifted.y0) == (W - 50, 0)
    padded = crop_box(corner, 50, border="pad")
    assert (padded.x0 + 24.5, padded.y0 + 24.5) == (314.5, 4.5)           # still centred, reaching past the image
    padded_depth = crop_depth(np.full((H, W), 1.5, np.float32), padded)
    assert (padded_depth[:, 40:] == 0).all() and (padded_depth[:25] == 0).all()   # beyond the image: no depth
    assert (padded_depth[27:, :37] == 1.5).all()
    too_big = crop_box(mask, 300)                                           # taller than the image: covers it, padded
    assert too_big.y0 <= 0 and too_big.y0 + 300 >= H and too_big.x0 == W - 300
    with pytest.raises(ValueError):
        crop_box(np.zeros((H, W), bool), 50)


def test_covering_side_holds_the_part_of_every_frame():
    masks = np.zeros((3, H, W), bool)
    masks[0, 100:110, 100:110] = True
    masks[2, 100:110, 140:150] = True                                      # moved 40 px right
    side = covering_side(masks, margin=1.0)
    box = crop_box(masks[0], side, size=side)
    assert crop_mask(masks, box).sum() == masks.sum()
    assert covering_side(masks, margin=1.1) > side


def test_crop_depth_invents_no_depth_across_silhouettes():
    rgb, depth, mask = scene()
    for side in (160, 97, 41):
        view = part_view(rgb, depth, mask, CameraIntrinsics.from_fovy(45.0, W, H), side, size=64)
        assert set(np.unique(view.depth)) <= {0.0, 1.0, 2.0}
        np.testing.assert_array_equal(view.depth[view.mask], 1.0)
    # on one smooth surface a crop pixel reads the depth at its centre: within 0.09 px when shrinking, exact when enlarging
    slope = 0.5 / (W - 1)
    tilted = np.broadcast_to(np.linspace(1.0, 1.5, W, dtype=np.float32), (H, W))
    for side, tolerance in ((160, 0.09 * slope), (41, 1e-6)):
        box = crop_box(mask, side, size=64)
        crop = crop_depth(tilted, box)
        centres = box.to_full(np.column_stack([np.arange(64), np.zeros(64)]))[:, 0]
        np.testing.assert_allclose(crop[0, 1:-1], np.interp(centres, np.arange(W), tilted[0])[1:-1], rtol=0, atol=tolerance)


def test_paste_round_trip_of_an_unscaled_crop_is_the_identity_inside_the_box():
    rgb, depth, mask = scene()
    rng = np.random.default_rng(2)
    future_rgb = rng.integers(0, 256, (3, H, W, 3), dtype=np.uint8)
    future_depth = rng.uniform(0.5, 3.0, (3, H, W)).astype(np.float32)
    future_depth[:, ::7] = 0.0
    future_mask = rng.random((3, H, W)) > 0.5
    for box in (crop_box(mask, 64, size=64), CropBox(x0=-10, y0=200, side=64, size=64, image_width=W, image_height=H)):
        inside = np.zeros((H, W), bool)
        inside[max(box.y0, 0):box.y0 + 64, max(box.x0, 0):box.x0 + 64] = True
        for frames, frame0, crop in ((future_rgb, rgb, crop_rgb), (future_depth, depth, crop_depth),
                                     (future_mask, mask, crop_mask)):
            pasted = paste(crop(frames, box), frame0, box)
            assert pasted.shape == frames.shape and pasted.dtype == frames.dtype
            np.testing.assert_array_equal(pasted[:, inside], frames[:, inside])
            np.testing.assert_array_equal(pasted[:, ~inside], np.broadcast_to(frame0[~inside], pasted[:, ~inside].shape))


def test_paste_of_a_scaled_crop_puts_the_part_back_where_it_was():
    rgb, depth, mask = scene()
    box = crop_box(mask, 160, size=64)
    masks = np.stack([mask, np.roll(mask, 12, axis=1)])
    pasted = paste(crop_mask(masks, box), np.zeros((H, W), bool), box)
    iou = (pasted & masks).sum(axis=(1, 2)) / (pasted | masks).sum(axis=(1, 2))
    assert np.all(iou > 0.85), iou
    depths = np.stack([depth, np.where(masks[1], 1.0, 2.0).astype(np.float32)])
    pasted_depth = paste(crop_depth(depths, box), depth, box)
    assert set(np.unique(pasted_depth)) <= {0.0, 1.0, 2.0}                   # no depth between the part and the wall
    assert (pasted_depth[masks & pasted] == 1.0).all()
    inner = np.zeros((H, W), bool)
    inner[box.y0 + 5:box.y0 + 155, box.x0 + 5:box.x0 + 155] = True
    smooth = np.broadcast_to(np.linspace(0, 255, W), (H, W)).astype(np.uint8)[..., None].repeat(3, axis=-1)
    back = paste(crop_rgb(smooth[None], box), rgb, box)[0]
    assert np.abs(back[inner].astype(int) - smooth[inner].astype(int)).max() <= 1
    # on a ramp, crop and paste land within 0.1 full-image pixels of where they started (the area average's bias)
    slope = 0.5 / (W - 1)
    ramp = np.broadcast_to(np.linspace(1.0, 1.5, W, dtype=np.float32), (H, W))
    back = paste(crop_depth(ramp[None], box), depth, box)[0]
    np.testing.assert_allclose(back[inner], ramp[inner], rtol=0, atol=0.1 * slope)


def test_upsample_spreads_a_crop_signal_over_its_box_only():
    _, _, mask = scene()
    box = crop_box(mask, 160, size=64)
    inside = np.zeros((H, W), bool)
    inside[box.y0:box.y0 + 160, box.x0:box.x0 + 160] = True
    up = upsample(np.full((2, 64, 64), -0.25), box)
    assert up.shape == (2, H, W)
    np.testing.assert_allclose(up[:, inside], -0.25)
    assert (up[:, ~inside] == 0).all()
    # a linear ramp in crop columns stays linear in full-image columns (bilinear, same pixel convention as paste)
    ramp = np.broadcast_to(np.arange(64, dtype=np.float64), (1, 64, 64))
    row = upsample(ramp, box)[0, box.y0 + 80, box.x0 + 5:box.x0 + 155]
    expected = box.to_crop(np.column_stack([np.arange(box.x0 + 5, box.x0 + 155), np.zeros(150)]))[:, 0]
    np.testing.assert_allclose(row, expected, atol=1e-9)
    with pytest.raises(ValueError, match="floats"):
        upsample(np.zeros((2, 64, 64), dtype=bool), box)


def test_a_correction_interpolated_in_time_passes_through_the_network_frames():
    from partflow_videomodel.reference import interpolate_in_time

    rng = np.random.default_rng(5)
    correction = rng.normal(size=(5, 4, 8, 8))
    assert interpolate_in_time(correction, 1) is correction
    dense = interpolate_in_time(correction, 3)
    assert dense.shape == (5, 12, 8, 8)
    np.testing.assert_allclose(dense[:, 2::3], correction)                   # frames 3, 6, 9, 12 are the network's
    np.testing.assert_allclose(dense[:, 0], correction[:, 0] / 3)            # from frame 0, never corrected
    np.testing.assert_allclose(dense[:, 4], (correction[:, 0] + 2 * correction[:, 1]) / 3)


def test_a_zero_correction_at_full_resolution_gives_back_the_reference():
    from partflow_videomodel.reference import refine_full_resolution

    from partflow.types import RGBDVideo

    rgb, depth, mask = scene()
    rng = np.random.default_rng(4)
    frames = 3
    ref_rgb = rng.integers(0, 256, (frames + 1, H, W, 3), dtype=np.uint8)
    ref_depth = rng.uniform(0.8, 1.6, (frames + 1, H, W)).astype(np.float32)
    ref_depth[:, :, :20] = 0.0                                                  # no measurement there
    ref_depth[:, :40, :] = 4.0                                                  # beyond the depth channel's range
    ref_masks = np.stack([np.roll(mask, 6 * i, axis=1) for i in range(frames + 1)])
    intr = CameraIntrinsics.from_fovy(45.0, W, H)
    reference = RGBDVideo(rgb=ref_rgb, depth=ref_depth, intrinsics=intr, world_from_camera=np.eye(4), masks=ref_masks)
    codec = ChannelCodec.from_frame0(depth, mask, depth_scale=0.3)
    box = crop_box(mask, 160, size=64)
    same = refine_full_resolution(reference, np.zeros((5, frames, 64, 64)), box, codec)
    np.testing.assert_array_equal(same.rgb, ref_rgb[1:])
    np.testing.assert_array_equal(same.depth, ref_depth[1:])
    np.testing.assert_array_equal(same.mask, ref_masks[1:])
    # a uniform depth correction moves the measured, in-range surface by correction x depth_scale inside the box only
    correction = np.zeros((5, frames, 64, 64))
    correction[3] = 0.1
    correction[4] = -2.0                                                        # and removes the part there
    moved = refine_full_resolution(reference, correction, box, codec)
    inside = np.zeros((H, W), bool)
    inside[box.y0:box.y0 + 160, box.x0:box.x0 + 160] = True
    in_range = inside[None] & (np.abs(ref_depth[1:] - codec.depth_ref) < 0.2)
    np.testing.assert_allclose(moved.depth[in_range], ref_depth[1:][in_range] + 0.03, atol=1e-5)
    np.testing.assert_array_equal(moved.depth[:, ~inside], ref_depth[1:, ~inside])
    assert not moved.mask[:, inside].any() and (moved.mask[:, ~inside] == ref_masks[1:, ~inside]).all()
    assert (moved.depth[:, :40][inside[None, :40].repeat(frames, 0)] == 4.0).all()   # saturated stays the far wall
    with pytest.raises(ValueError, match="correction must be"):
        refine_full_resolution(reference, np.zeros((5, frames + 1, 64, 64)), box, codec)


# ----------------------------------------------------------------------------------------------------------------------
# config and checkpoints


def test_config_json_round_trip_and_validation():
    config = ModelConfig(size=32, frames=6, channels=(16, 32), num_tasks=2, task_names=("door-open", "faucet-open"),
                         depth_scale=0.25, objective="diffusion", seed=3)
    again = ModelConfig.from_json(config.to_json())
    assert again == config and again.channels == (16, 32)
    assert again.task_index("faucet-open") == 1
    with pytest.raises(KeyError, match="door-open"):
        again.task_index("basketball")
    with pytest.raises(ValueError, match="'depth_sacle'"):
        ModelConfig.from_dict({"depth_sacle": 0.3})
    for bad in ({"size": 30, "channels": [8, 16, 32]}, {"objective": "gan"}, {"num_tasks": 2, "task_names": ["a"]},
                {"depth_scale": 0.0}, {"frames": 0}, {"channels": []}, {"task_names": ["a", "a"], "num_tasks": 2},
                {"mask_channel": "no"}):
        with pytest.raises(ValueError):
            ModelConfig.from_dict(bad)


def test_checkpoint_round_trip(tmp_path):
    config = ModelConfig(size=16, frames=4, channels=(8, 16), num_tasks=2, objective="diffusion")
    torch.manual_seed(0)
    model = UNet.from_config(config)
    torch.nn.init.normal_(model.head.weight, std=0.1)
    save_checkpoint(tmp_path / "ckpt", model, config)
    loaded, loaded_config = load_checkpoint(tmp_path / "ckpt")
    assert loaded_config == config
    x, cond, task, t = torch.randn(1, 5, 4, 16, 16), torch.randn(1, 5, 16, 16), torch.tensor([1]), torch.tensor([10])
    assert torch.equal(loaded(x, cond, task, t), model(x, cond, task, t))
    with pytest.raises(FileNotFoundError):
        load_checkpoint(tmp_path / "nothing")
