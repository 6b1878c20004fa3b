"""The part-centred view: a square crop of a frame around the part, resized for the network, and its way back.

Pixel convention
----------------
Pixel centres sit at integer coordinates, as in partflow (``CameraIntrinsics.from_fovy`` puts the principal point at
``(W - 1) / 2``) and OpenCV: pixel ``x`` covers ``[x - 0.5, x + 0.5]``. A crop box takes the full-image pixels
``x0 .. x0 + side - 1`` (and the same rows from ``y0``), i.e. the continuous span ``[x0 - 0.5, x0 + side - 0.5]``, and
resamples it to ``size`` pixels, so that with ``s = size / side``

    u = (x - x0 + 0.5) * s - 0.5        (full-image column x -> crop column u; rows alike)

and the crop's intrinsics are ``fx' = s fx``, ``fy' = s fy``, ``cx' = (cx - x0 + 0.5) s - 0.5``, ``cy'`` alike: a 3D point
projects with them exactly where its full-image projection lands through the mapping above.

Resampling
----------
* RGB: exact area average when shrinking (each crop pixel is the mean of the full-image area it covers, fractional
  pixels weighted; the identity at ``side == size``), linear interpolation when enlarging (a part smaller than ``size``).
* Mask: nearest (the full-image pixel under the crop pixel's centre).
* Depth: the depth under the crop pixel's centre, averaged (with the RGB weights) with the other pixels of its footprint
  that lie on the same surface (within ``depth_edge_m`` of it). No depth between a foreground and a background is invented at a
  silhouette, and an invalid centre (0 or NaN) gives an invalid (0) crop pixel.
* Paste (crop -> full image): bilinear for RGB; bilinear then thresholded at 1/2 for the mask; bilinear for depth where
  the four neighbours are valid and on one surface (within ``depth_edge_m``), else nearest.
* Upsample (crop -> full image, :func:`upsample`): bilinear for any real-valued channel (a correction), 0 outside the box.

Pixels of a box outside the image (see ``border`` in :func:`crop_box`) are padding: black RGB, invalid depth (0), no mask.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from partflow.types import CameraIntrinsics

DEPTH_EDGE_M = 0.02
"""Default depth tolerance (metres) within which two pixels count as the same surface when resampling depth."""


@dataclass(frozen=True)
class CropBox:
    """A square crop of a ``image_width x image_height`` image: full-image pixels ``x0 .. x0 + side - 1`` by
    ``y0 .. y0 + side - 1`` (the box may reach past the image; those pixels are padding), resampled to ``size`` pixels."""

    x0: int
    y0: int
    side: int
    size: int
    image_width: int
    image_height: int

    def __post_init__(self) -> None:
        if self.side < 1 or self.size < 1:
            raise ValueError(f"crop side and size must be >= 1 pixel, got side={self.side}, size={self.size}")
        if self.image_width < 1 or self.image_height < 1:
            raise ValueError(f"image size must be positive, got {self.image_width}x{self.image_height}")

    @property
    def scale(self) -> float:
        """Crop pixels per full-image pixel, ``size / side``."""
        return self.size / self.side

    def to_crop(self, xy: np.ndarray) -> np.ndarray:
        """Full-image pixel coordinates (..., 2) xy -> crop pixel coordinates (same convention, see the module)."""
        xy = np.asarray(xy, dtype=np.float64)
        return (xy - np.array([self.x0, self.y0]) + 0.5) * self.scale - 0.5

    def to_full(self, uv: np.ndarray) -> np.ndarray:
        """Crop pixel coordinates (..., 2) -> full-image pixel coordinates (the inverse of :meth:`to_crop`)."""
        uv = np.asarray(uv, dtype=np.float64)
        return (uv + 0.5) / self.scale - 0.5 + np.array([self.x0, self.y0])

    def crop_intrinsics(self, intrinsics: CameraIntrinsics) -> CameraIntrinsics:
        """The intrinsics of the ``size x size`` crop of an image with ``intrinsics``."""
        if (intrinsics.width, intrinsics.height) != (self.image_width, self.image_height):
            raise ValueError(f"intrinsics are for a {intrinsics.width}x{intrinsics.height} image, the box for "
                             f"{self.image_width}x{self.image_height}")
        s = self.scale
        return CameraIntrinsics(fx=intrinsics.fx * s, fy=intrinsics.fy * s, cx=(intrinsics.cx - self.x0 + 0.5) * s - 0.5,
                                cy=(intrinsics.cy - self.y0 + 0.5) * s - 0.5, width=self.size, height=self.size)

    def to_dict(self) -> dict[str, int]:
        return {"x0": self.x0, "y0": self.y0, "side": self.side, "size": self.size, "image_width": self.image_width,
                "image_height": self.image_height}


@dataclass
class PartView:
    """Frame 0 seen through a part-centred crop box: ``rgb`` (S, S, 3) uint8, ``depth`` (S, S) float32 metres (0 where
    invalid), ``mask`` (S, S) bool, the crop's ``intrinsics`` and the ``box`` it came from."""

    rgb: np.ndarray
    depth: np.ndarray
    mask: np.ndarray
    intrinsics: CameraIntrinsics
    box: CropBox


# ----------------------------------------------------------------------------------------------------------------------
# the box


def _place(start: int, side: int, length: int, border: str) -> int:
    if border == "pad":
        return start
    # "shift": keep the box inside the image where it fits, else make it cover the whole image (padded on both sides)
    lo, hi = min(0, length - side), max(0, length - side)
    return int(np.clip(start, lo, hi))


def crop_box(mask: np.ndarray, side: int, size: int = 64, border: Literal["shift", "pad"] = "shift") -> CropBox:
    """The ``side x side`` box centred on the bounding-box centre of ``mask`` (H, W bool), to be resampled to ``size``.

    ``border="shift"`` moves a box that would reach past the image back inside it (the part is then off centre, but every
    crop pixel is real); ``"pad"`` keeps the part centred and pads what lies outside. A box larger than the image is padded
    either way.
    """
    mask = np.asarray(mask)
    if mask.ndim != 2 or mask.dtype != np.bool_:
        raise ValueError(f"mask must be an H x W bool array, got {mask.dtype} of shape {mask.shape}")
    if not mask.any():
        raise ValueError("mask is empty: there is no part to centre the crop on")
    if int(side) != side or side < 1:
        raise ValueError(f"crop side must be a positive whole number of pixels, got {side}")
    if border not in ("shift", "pad"):
        raise ValueError(f"border must be 'shift' or 'pad', got {border!r}")
    side = int(side)
    h, w = mask.shape
    ys, xs = np.nonzero(mask)
    centre_x, centre_y = (xs.min() + xs.max()) / 2, (ys.min() + ys.max()) / 2
    # the box's centre is x0 + (side - 1) / 2; round half up
    x0 = math.floor(centre_x - (side - 1) / 2 + 0.5)
    y0 = math.floor(centre_y - (side - 1) / 2 + 0.5)
    return CropBox(x0=_place(x0, side, w, border), y0=_place(y0, side, h, border), side=side, size=int(size),
                   image_width=w, image_height=h)


def covering_side(masks: np.ndarray, margin: float = 1.1, minimum: int = 1) -> int:
    """Crop side (pixels) for which a box centred on the frame-0 part (``masks[0]``'s bounding-box centre) holds the part
    of every frame of ``masks`` (N, H, W bool), times ``margin``: the side callers pass to :func:`crop_box` for a clip."""
    masks = np.asarray(masks)
    if masks.ndim != 3 or masks.dtype != np.bool_ or not masks[0].any():
        raise ValueError("masks must be an N x H x W bool array with a non-empty frame 0")
    ys, xs = np.nonzero(masks[0])
    centre_x, centre_y = (xs.min() + xs.max()) / 2, (ys.min() + ys.max()) / 2
    _, ys, xs = np.nonzero(masks)
    half = max(np.abs(xs - centre_x).max(), np.abs(ys - centre_y).max()) + 0.5
    return max(int(minimum), math.ceil(2 * half * margin))


# ----------------------------------------------------------------------------------------------------------------------
# full image -> crop


def _extract(image: np.ndarray, box: CropBox) -> np.ndarray:
    """The box's ``side x side`` window of ``image`` (..., H, W), zero outside the image."""
    h, w = image.shape[-2:]
    if (w, h) != (box.image_width, box.image_height):
        raise ValueError(f"image is {w}x{h}, the crop box is for {box.image_width}x{box.image_height}")
    out = np.zeros(image.shape[:-2] + (box.side, box.side), dtype=image.dtype)
    xa, xb = max(box.x0, 0), min(box.x0 + box.side, w)
    ya, yb = max(box.y0, 0), min(box.y0 + box.side, h)
    if xa < xb and ya < yb:
        out[..., ya - box.y0:yb - box.y0, xa - box.x0:xb - box.x0] = image[..., ya:yb, xa:xb]
    return out


def _resample_weights(side: int, size: int) -> np.ndarray:
    """(size, side) matrix taking a window row of ``side`` pixels to ``size`` crop pixels (rows sum to 1).

    Shrinking (``side >= size``): the fraction of crop pixel i's footprint ``[i r - 0.5, (i + 1) r - 0.5]`` (``r = side /
    size``) that window pixel j covers, i.e. the exact area average (at ``side == size`` the identity). Pixels are constant
    over their squares there, so on a ramp a crop pixel reads the value up to 0.09 full-image pixels from its centre.
    Enlarging (``side < size``): linear interpolation at the crop pixel's centre (clamped to the window).
    """
    r = side / size
    j = np.arange(side)[None, :]
    if side >= size:
        lo = np.arange(size)[:, None] * r - 0.5
        return np.clip(np.minimum(lo + r, j + 0.5) - np.maximum(lo, j - 0.5), 0.0, None) / r
    centre = np.clip((np.arange(size)[:, None] + 0.5) * r - 0.5, 0.0, side - 1)
    return np.clip(1.0 - np.abs(j - centre), 0.0, None)


def _centre_index(side: int, size: int) -> np.ndarray:
    """Window pixel under each crop pixel's centre, ``(i + 0.5) * side / size - 0.5`` rounded (half up)."""
    return np.clip(np.floor((np.arange(size) + 0.5) * side / size).astype(np.int64), 0, side - 1)


def crop_rgb(rgb: np.ndarray, box: CropBox) -> np.ndarray:
    """(..., H, W, 3) uint8 -> (..., size, size, 3) uint8: area average (shrinking) or linear interpolation (enlarging)."""
    if rgb.dtype != np.uint8 or rgb.ndim < 3 or rgb.shape[-1] != 3:
        raise ValueError(f"rgb must be (..., H, W, 3) uint8, got {rgb.dtype} of shape {rgb.shape}")
    window = _extract(np.moveaxis(rgb, -1, -3), box).astype(np.float64)
    a = _resample_weights(box.side, box.size)
    out = np.einsum("ij,...jk,lk->...il", a, window, a, optimize=True)
    return np.moveaxis(np.clip(np.rint(out), 0, 255).astype(np.uint8), -3, -1)


def crop_mask(mask: np.ndarray, box: CropBox) -> np.ndarray:
    """(..., H, W) bool -> (..., size, size) bool, nearest (the pixel under each crop pixel's centre)."""
    if mask.dtype != np.bool_ or mask.ndim < 2:
        raise ValueError(f"mask must be (..., H, W) bool, got {mask.dtype} of shape {mask.shape}")
    idx = _centre_index(box.side, box.size)
    return _extract(mask, box)[..., idx[:, None], idx[None, :]]


def crop_depth(depth: np.ndarray, box: CropBox, depth_edge_m: float = DEPTH_EDGE_M) -> np.ndarray:
    """(..., H, W) float metres -> (..., size, size) float32 metres, 0 where invalid.

    Each crop pixel takes the depth under its centre, averaged with the pixels of its footprint within ``depth_edge_m``
    of it (the RGB resampling weights), so silhouettes stay sharp and no depth is invented between two surfaces.
    """
    if not np.issubdtype(depth.dtype, np.floating) or depth.ndim < 2:
        raise ValueError(f"depth must be (..., H, W) float metres, got {depth.dtype} of shape {depth.shape}")
    window = _extract(depth.astype(np.float64), box)
    valid = np.isfinite(window) & (window > 0)
    window = np.where(valid, window, 0.0)
    a = _resample_weights(box.side, box.size)
    taps = int((a > 0).sum(axis=1).max())
    first = np.argmax(a > 0, axis=1)
    index = np.clip(first[:, None] + np.arange(taps)[None, :], 0, box.side - 1)          # (size, taps)
    weight = np.take_along_axis(a, index, axis=1) * (first[:, None] + np.arange(taps) < box.side)
    rows, cols = index[:, :, None, None], index[None, None, :, :]                          # -> (size, taps, size, taps)
    d = window[..., rows, cols]
    ok = valid[..., rows, cols]
    centre = _centre_index(box.side, box.size)
    ref = window[..., centre[:, None], centre[None, :]]
    ref_ok = valid[..., centre[:, None], centre[None, :]]
    w = weight[:, :, None, None] * weight[None, None, :, :] * ok * (np.abs(d - ref[..., :, None, :, None]) <= depth_edge_m)
    num = (w * d).sum(axis=(-3, -1))
    den = w.sum(axis=(-3, -1))
    out = np.where(ref_ok & (den > 0), num / np.where(den > 0, den, 1.0), 0.0)
    return out.astype(np.float32)


def part_view(rgb: np.ndarray, depth: np.ndarray, mask: np.ndarray, intrinsics: CameraIntrinsics, side: int,
              size: int = 64, border: Literal["shift", "pad"] = "shift", depth_edge_m: float = DEPTH_EDGE_M) -> PartView:
    """The part-centred view of frame 0: ``rgb`` (H, W, 3) uint8, ``depth`` (H, W) float32 metres, ``mask`` (H, W) bool
    of the part, cropped to a ``side``-pixel square around the part (see :func:`crop_box`) and resampled to ``size``."""
    if rgb.shape[:2] != depth.shape or depth.shape != mask.shape:
        raise ValueError(f"rgb {rgb.shape}, depth {depth.shape} and mask {mask.shape} must share H x W")
    box = crop_box(mask, side, size, border)
    return PartView(rgb=crop_rgb(rgb, box), depth=crop_depth(depth, box, depth_edge_m), mask=crop_mask(mask, box),
                    intrinsics=box.crop_intrinsics(intrinsics), box=box)


# ----------------------------------------------------------------------------------------------------------------------
# crop -> full image


def _axis_samples(full_index: np.ndarray, origin: int, box: CropBox) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Crop coordinates of full-image pixels ``full_index`` along one axis: (lower tap, upper tap, upper weight, nearest)."""
    size = box.size
    u = np.clip((full_index - origin + 0.5) * box.scale - 0.5, 0.0, size - 1)
    lower = np.clip(np.floor(u).astype(np.int64), 0, max(size - 2, 0))
    upper = np.minimum(lower + 1, size - 1)
    frac = u - lower
    nearest = np.clip(np.floor(u + 0.5).astype(np.int64), 0, size - 1)
    return lower, upper, frac, nearest


@dataclass(frozen=True)
class _PasteGrid:
    """Where a box meets its image (rows ``ya:yb``, columns ``xa:xb``) and, per full-image pixel there, its bilinear
    taps and weights and its nearest pixel in the crop (:func:`_axis_samples`)."""

    ya: int
    yb: int
    xa: int
    xb: int
    y: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
    x: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]

    @classmethod
    def of(cls, box: CropBox) -> _PasteGrid | None:
        """The grid of ``box``; None where it lies wholly outside the image."""
        xa, xb = max(box.x0, 0), min(box.x0 + box.side, box.image_width)
        ya, yb = max(box.y0, 0), min(box.y0 + box.side, box.image_height)
        if xa >= xb or ya >= yb:
            return None
        return cls(ya, yb, xa, xb, _axis_samples(np.arange(ya, yb), box.y0, box),
                   _axis_samples(np.arange(xa, xb), box.x0, box))

    def taps(self, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The four bilinear neighbours of every pasted pixel, indexing the last two (row, column) axes."""
        (y_lo, y_hi, _, _), (x_lo, x_hi, _, _) = self.y, self.x
        return (frames[..., y_lo[:, None], x_lo[None, :]], frames[..., y_lo[:, None], x_hi[None, :]],
                frames[..., y_hi[:, None], x_lo[None, :]], frames[..., y_hi[:, None], x_hi[None, :]])

    def blend(self, t00: np.ndarray, t01: np.ndarray, t10: np.ndarray, t11: np.ndarray) -> np.ndarray:
        fy, fx = self.y[2][:, None], self.x[2][None, :]
        return (1 - fy) * ((1 - fx) * t00 + fx * t01) + fy * ((1 - fx) * t10 + fx * t11)

    def nearest(self, frames: np.ndarray) -> np.ndarray:
        return frames[..., self.y[3][:, None], self.x[3][None, :]]


def paste(view_frames: np.ndarray, full_frame0: np.ndarray, box: CropBox,
          depth_edge_m: float = DEPTH_EDGE_M) -> np.ndarray:
    """Place crop frames back into the full image: (N, S, S[, 3]) crops + frame 0 (H, W[, 3]) -> (N, H, W[, 3]).

    Outside the box every frame is ``full_frame0`` unchanged; inside (where the box meets the image) it is the crop,
    upsampled. The kind follows the dtype: uint8 (..., 3) is RGB (bilinear), bool a mask (bilinear, >= 1/2), floating
    point depth in metres (bilinear on one surface, else nearest; 0 where invalid). A crop resampled at scale 1
    (``side == size``) comes back exactly.
    """
    view_frames, full_frame0 = np.asarray(view_frames), np.asarray(full_frame0)
    is_rgb = view_frames.dtype == np.uint8 and view_frames.ndim == 4 and view_frames.shape[-1] == 3
    is_mask = view_frames.dtype == np.bool_ and view_frames.ndim == 3
    is_depth = np.issubdtype(view_frames.dtype, np.floating) and view_frames.ndim == 3
    if not (is_rgb or is_mask or is_depth):
        raise ValueError(f"view frames must be (N, S, S, 3) uint8 RGB, (N, S, S) bool masks or (N, S, S) float depth, got "
                         f"{view_frames.dtype} of shape {view_frames.shape}")
    if view_frames.shape[1:3] != (box.size, box.size):
        raise ValueError(f"view frames are {view_frames.shape[2]}x{view_frames.shape[1]}, the box makes {box.size}x{box.size}")
    if full_frame0.shape[:2] != (box.image_height, box.image_width) or full_frame0.shape[2:] != view_frames.shape[3:]:
        raise ValueError(f"frame 0 has shape {full_frame0.shape}, expected {(box.image_height, box.image_width)} + "
                         f"{view_frames.shape[3:]}")
    n = view_frames.shape[0]
    out = np.repeat(full_frame0[None], n, axis=0).astype(view_frames.dtype if is_depth else full_frame0.dtype)
    grid = _PasteGrid.of(box)
    if grid is None:
        return out
    region = (slice(None), slice(grid.ya, grid.yb), slice(grid.xa, grid.xb))
    if is_rgb:
        value = grid.blend(*grid.taps(np.moveaxis(view_frames, -1, 1).astype(np.float64)))      # (N, 3, h, w)
        out[region] = np.moveaxis(np.clip(np.rint(value), 0, 255).astype(np.uint8), 1, -1)
    elif is_mask:
        out[region] = grid.blend(*grid.taps(view_frames.astype(np.float64))) >= 0.5
    else:
        frames = view_frames.astype(np.float64)
        valid = np.isfinite(frames) & (frames > 0)
        frames = np.where(valid, frames, 0.0)
        t = grid.taps(frames)
        ok = np.logical_and.reduce(grid.taps(valid))
        spread = np.maximum.reduce(t) - np.minimum.reduce(t)
        out[region] = np.where(ok & (spread <= depth_edge_m), grid.blend(*t), grid.nearest(frames))
    return out


def upsample(view_frames: np.ndarray, box: CropBox) -> np.ndarray:
    """Bilinear upsampling of real-valued crop frames (N, S, S) into the full image (N, H, W), 0 outside the box (or
    where it leaves the image): the full-resolution form of a signed quantity, such as a network's correction, that
    :func:`paste` would mistake for depth or a mask."""
    view_frames = np.asarray(view_frames)
    if view_frames.ndim != 3 or view_frames.shape[1:] != (box.size, box.size) \
            or not np.issubdtype(view_frames.dtype, np.floating):
        raise ValueError(f"view frames must be (N, {box.size}, {box.size}) floats, got {view_frames.dtype} of shape "
                         f"{view_frames.shape}")
    out = np.zeros((view_frames.shape[0], box.image_height, box.image_width), dtype=np.float64)
    grid = _PasteGrid.of(box)
    if grid is not None:
        out[:, grid.ya:grid.yb, grid.xa:grid.xb] = grid.blend(*grid.taps(view_frames.astype(np.float64)))
    return out
