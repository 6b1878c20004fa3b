"""Parameters of the OpenCV trackers (a light module: no cv2 import)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from partflow.params import check_fields, count, fraction, nonnegative, positive, ranged, seed_field

MAX_WINDOW = 255
"""Largest Lucas-Kanade window side (OpenCV's cost grows with its square)."""
MAX_ITERATIONS = 10_000
"""Most iterations of any solver loop (more never converges further; it only stalls a plan)."""


def _check_odd(name: str, value: int) -> None:
    if value % 2 == 0:
        raise ValueError(f"{name} must be an odd number >= 3, got {value}")


@dataclass
class LucasKanadeParams:
    """Pyramidal Lucas-Kanade, chained frame to frame, with a forward-backward consistency check."""

    window: int = count(21, minimum=3, hi=MAX_WINDOW)
    """Side of the square search window at each pyramid level, pixels (odd)."""
    levels: int = ranged(3, lo=0, hi=8)
    """Pyramid levels above the full image."""
    fb_threshold_px: float = positive(1.0)
    """A point whose forward-then-backward track misses its start by more than this is marked lost."""
    max_iterations: int = count(30, hi=MAX_ITERATIONS)
    epsilon: float = positive(0.01)
    min_eigen_threshold: float = positive(1e-4)
    """OpenCV's minimum eigenvalue of the spatial gradient matrix: below it a point has no texture to follow."""

    def __post_init__(self) -> None:
        check_fields(self)
        _check_odd("window", self.window)


@dataclass
class RGBDRigidParams:
    """Dense RGB-D alignment of the tracked rigid region per frame; queries are carried with the fitted motion."""

    levels: int = ranged(3, lo=1, hi=6)
    """Pyramid levels at most, full resolution included (coarse to fine)."""
    min_level_pixels: int = count(64)
    """A coarser level is used only while the tracked region keeps at least this many pixels on it."""
    iterations: int = count(12, hi=MAX_ITERATIONS)
    """Levenberg-Marquardt iterations at most on the coarsest level..."""
    fine_iterations: int = count(6, hi=MAX_ITERATIONS)
    """...and on each finer one (they start close)."""
    reference: Literal["previous", "first"] = "previous"
    """Photometric reference: 'previous' compares with the frame before (robust to slow changes of shading), 'first'
    with frame 0 (no drift). The geometric term always compares with frame 0's geometry."""
    predict: Literal["constant-velocity", "none"] = "constant-velocity"
    """Initial guess of each frame's motion: the previous frame's velocity carried on, or the previous pose."""
    velocity_damping: float = nonnegative(1.0, hi=1.5)
    """Fraction of the previous frame's velocity carried on by the constant-velocity guess."""
    depth_weight: float = nonnegative(1.0)
    """Weight of the depth residual against the photometric one (each normalised by its scale)."""
    depth_sigma_m: float = positive(0.005)
    """Scale of the depth residual (metres): Huber weights fall off beyond ~1.3 of it."""
    occlusion_tolerance_m: float = positive(0.02)
    """A region point whose measured depth is this much in front of it is occluded and carries no weight..."""
    occlusion_penalty: float = fraction(0.7)
    """...and costs between what a typical visible point does (0: the points a part hides as it slides behind something,
    a button into its housing, do not hold it back) and what an outlier does (1: a wrong pose that hides the region
    behind something gains nothing)."""
    min_grey_sigma: float = positive(2.0)
    """Floor of the robust scale of the photometric residual (grey levels, 0-255)."""
    mask_weight: float = nonnegative(1.0)
    """Weight of the per-frame part-mask residual (used when the video carries masks; 0 turns it off)."""
    mask_sigma: float = positive(0.2)
    """Scale of the mask residual (the mask is 0..1)."""
    visibility_tolerance_m: float = positive(0.01)
    """A region point is visible (its appearance is the next frame's reference) where the depth measured at it is
    within this of its own depth."""
    lift_tolerance_m: float = positive(0.004)
    """A carried query is visible where lifting it as the planner does (its pixel, the depth measured there) lands
    within this of where the fitted motion carries it..."""
    min_visible: int = count(30, minimum=3)
    """...or, when fewer pass, the best this many within visibility_tolerance_m."""
    search_px: int = nonnegative(8, hi=256)
    """Radius of the image-shift search around each start (full-resolution pixels; 0 turns it off)."""
    search_gain: float = fraction(0.2)
    """The best shift replaces the start only if it lowers the search cost by this fraction (the search is coarse)."""
    search_points: int = count(300, minimum=6)
    """Region points the shift search scores (a random subset beyond this)."""
    search_grey_sigma: float = positive(10.0)
    """Photometric scale of the shift search and of the alignment score (grey levels)."""
    search_depth_m: float = positive(0.05)
    """Depth scale of the shift search (loose: the part may also move along depth)."""
    second_start_px: float = nonnegative(1.0)
    """When the constant-velocity prediction moves the region more than this from the previous pose, the previous
    pose is tried as a second start (the part may have stopped)."""
    flow_restart: bool = True
    """Try a further start from Lucas-Kanade tracks fitted rigidly when the aligned frame scores above restart_score."""
    restart_score: float = positive(1.0)
    """Alignment score (mean truncated cost) above which the flow start is tried."""
    lost_score: float = positive(8.0)
    """A frame whose alignment scores above this (an outlier or a point out of view costs ~9, a good frame 0.2-1)
    matches nothing: the part is lost there, and every query is invisible from that frame on."""
    flow_min_region_px: int = nonnegative(400)
    """The flow start is for large regions only (Lucas-Kanade windows on a small part are mostly background)."""
    flow_points: int = count(150, minimum=6)
    """Most textured visible region points the flow start tracks."""
    flow_window: int = count(21, minimum=3, hi=MAX_WINDOW)
    flow_levels: int = ranged(4, lo=0, hi=8)
    flow_inlier_m: float = positive(0.01)
    """Inlier distance of the flow start's rigid fit."""
    prior_rotation_deg: float = nonnegative(1.0)
    """Scale of the prior that keeps each frame's rotation near the previous one turned on by ``prior_turn_keep`` of
    the previous frame's turn (0 turns the prior off); it decides only where the images do not (the spin of a ball, a
    small part)."""
    prior_turn_keep: float = fraction(0.0)
    """Fraction of the previous frame's turn the prior expects again: 0 expects no turn, 1 the same turn."""
    max_points: int = count(1500, minimum=6)
    """Region pixels used in the alignment at full resolution (a random subset beyond this)."""
    coarse_points: int = count(200, minimum=6)
    """A coarser level uses a quarter of the points of the one below, but at least this many."""
    damping: float = positive(1e-3)
    """Initial Levenberg-Marquardt damping."""
    tolerance_m: float = positive(1e-4)
    """Iterations stop when a step moves less than this (and turns less than tolerance_rad)."""
    tolerance_rad: float = positive(1e-4)
    tolerance_cost: float = positive(1e-3)
    """...or lowers the cost by less than this fraction."""
    crop_margin_px: int = nonnegative(48)
    """The images are processed on a window this much larger than the region's predicted extent (0: whole image)."""
    far_depth_m: float = positive(10.0)
    """Depth given to pixels without a measurement."""
    seed: int = seed_field()

    def __post_init__(self) -> None:
        check_fields(self)
        _check_odd("flow_window", self.flow_window)


@dataclass
class FlowTrackerParams:
    """Optical-flow tracks checked forward-backward, against depth (a rigid fit of the lifted tracks) and the video's
    part masks, with lost queries re-seeded from the fitted motion."""

    flow: Literal["lk", "dis", "farneback"] = "lk"
    """Sparse pyramidal Lucas-Kanade at the points, or dense DIS / Farneback flow sampled at them."""
    anchor: Literal["chain", "first"] = "chain"
    """'chain': frame n-1 -> n; 'first': Lucas-Kanade also re-tracks each point from frame 0, started where the chain
    put it (no drift where the appearance allows)."""
    predict: bool = True
    """Start Lucas-Kanade where the previous frame's fitted motion, carried on, puts each point."""
    window: int = count(21, minimum=3, hi=MAX_WINDOW)
    """Lucas-Kanade window side (odd)."""
    levels: int = ranged(3, lo=0, hi=8)
    """Pyramid levels above the full image (Lucas-Kanade and Farneback)."""
    max_iterations: int = count(30, hi=MAX_ITERATIONS)
    min_eigen_threshold: float = positive(1e-4)
    dis_preset: Literal["ultrafast", "fast", "medium"] = "fast"
    dis_finest_scale: int = ranged(1, lo=0, hi=4)
    """DIS stops at this pyramid scale (0: full resolution). The presets stop at 2 (1/4 resolution), which costs
    ~0.1 px per frame on a pure translation; 1 costs ~0.02 px at ~5 ms per 320x240 flow."""
    fb_threshold_px: float = positive(1.0)
    """A point whose forward-then-backward track misses its start by more than this is lost."""
    depth_check_m: float = nonnegative(0.01)
    """A track whose lifted point is this far off the rigid motion fitted to all tracks is dropped (0: no check)."""
    fit_inlier_m: float = positive(0.01)
    """Inlier distance of the per-frame rigid fit."""
    min_fit_points: int = count(6, minimum=3)
    """The rigid fit (and with it the checks and the re-seeding) needs this many tracks."""
    use_masks: bool = True
    """Where the video carries per-frame part masks, a query that started on the mask must stay on it."""
    mask_margin_px: int = nonnegative(2, hi=256)
    """The masks are dilated by this much first."""
    reseed: bool = True
    """Re-seed lost queries where the fitted motion carries them, if the measured depth agrees."""
    reseed_tolerance_m: float = positive(0.01)
    seed: int = seed_field()

    def __post_init__(self) -> None:
        check_fields(self)
        _check_odd("window", self.window)


@dataclass
class LKRobustParams(FlowTrackerParams):
    """``lk-robust``: Lucas-Kanade with the depth, mask and rigid-motion checks and re-seeding, each point also
    re-tracked from frame 0 (on the Meta-World benchmark that anchoring gave 33% good plans against 26% chained)."""

    flow: Literal["lk", "dis", "farneback"] = "lk"
    anchor: Literal["chain", "first"] = "first"


@dataclass
class DISFlowParams(FlowTrackerParams):
    """``dis-flow``: dense DIS optical flow sampled at the queries, with the same checks and re-seeding."""

    flow: Literal["lk", "dis", "farneback"] = "dis"
