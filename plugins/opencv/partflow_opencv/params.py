"""Parameters of the OpenCV trackers (a light module: no cv2 import)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal


@dataclass
class LucasKanadeParams:
    """Pyramidal Lucas-Kanade, chained frame to frame, with a forward-backward consistency check."""

    window: int = 21
    """Side of the square search window at each pyramid level, pixels (odd)."""
    levels: int = 3
    """Pyramid levels above the full image."""
    fb_threshold_px: float = 1.0
    """A point whose forward-then-backward track misses its start by more than this is marked lost."""
    max_iterations: int = 30
    epsilon: float = 0.01
    min_eigen_threshold: float = 1e-4
    """OpenCV's minimum eigenvalue of the spatial gradient matrix: below it a point has no texture to follow."""

    def __post_init__(self) -> None:
        if self.window < 3 or self.window % 2 == 0:
            raise ValueError(f"window must be an odd number >= 3, got {self.window}")
        if not 0 <= self.levels <= 8:
            raise ValueError(f"levels must be between 0 and 8, got {self.levels}")
        if self.fb_threshold_px <= 0:
            raise ValueError(f"fb_threshold_px must be positive, got {self.fb_threshold_px}")
        if self.max_iterations < 1 or self.epsilon <= 0:
            raise ValueError("max_iterations must be >= 1 and epsilon > 0")


@dataclass
class RGBDRigidParams:
    """Dense RGB-D alignment of the tracked rigid region per frame; queries are carried with the fitted motion."""

    levels: int = 3
    """Pyramid levels at most, full resolution included (coarse to fine)."""
    min_level_pixels: int = 64
    """A coarser level is used only while the tracked region keeps at least this many pixels on it."""
    iterations: int = 12
    """Levenberg-Marquardt iterations at most on the coarsest level..."""
    fine_iterations: int = 6
    """...and on each finer one (they start close)."""
    reference: Literal["previous", "first"] = "previous"
    """Photometric reference: 'previous' compares with the frame before (robust to slow changes of shading), 'first'
    with frame 0 (no drift). The geometric term always compares with frame 0's geometry."""
    predict: Literal["constant-velocity", "none"] = "constant-velocity"
    """Initial guess of each frame's motion: the previous frame's velocity carried on, or the previous pose."""
    velocity_damping: float = 1.0
    """Fraction of the previous frame's velocity carried on by the constant-velocity guess."""
    depth_weight: float = 1.0
    """Weight of the depth residual against the photometric one (each normalised by its scale)."""
    depth_sigma_m: float = 0.005
    """Scale of the depth residual (metres): Huber weights fall off beyond ~1.3 of it."""
    occlusion_tolerance_m: float = 0.02
    """A region point whose measured depth is this much in front of it is occluded and carries no weight..."""
    occlusion_penalty: float = 0.7
    """...and costs between what a typical visible point does (0: the points a part hides as it slides behind something,
    a button into its housing, do not hold it back) and what an outlier does (1: a wrong pose that hides the region
    behind something gains nothing)."""
    min_grey_sigma: float = 2.0
    """Floor of the robust scale of the photometric residual (grey levels, 0-255)."""
    mask_weight: float = 1.0
    """Weight of the per-frame part-mask residual (used when the video carries masks; 0 turns it off)."""
    mask_sigma: float = 0.2
    """Scale of the mask residual (the mask is 0..1)."""
    visibility_tolerance_m: float = 0.01
    """A region point is visible (its appearance is the next frame's reference) where the depth measured at it is
    within this of its own depth."""
    lift_tolerance_m: float = 0.004
    """A carried query is visible where lifting it as the planner does (its pixel, the depth measured there) lands
    within this of where the fitted motion carries it..."""
    min_visible: int = 30
    """...or, when fewer pass, the best this many within visibility_tolerance_m."""
    search_px: int = 8
    """Radius of the image-shift search around each start (full-resolution pixels; 0 turns it off)."""
    search_gain: float = 0.2
    """The best shift replaces the start only if it lowers the search cost by this fraction (the search is coarse)."""
    search_points: int = 300
    """Region points the shift search scores (a random subset beyond this)."""
    search_grey_sigma: float = 10.0
    """Photometric scale of the shift search and of the alignment score (grey levels)."""
    search_depth_m: float = 0.05
    """Depth scale of the shift search (loose: the part may also move along depth)."""
    second_start_px: float = 1.0
    """When the constant-velocity prediction moves the region more than this from the previous pose, the previous
    pose is tried as a second start (the part may have stopped)."""
    flow_restart: bool = True
    """Try a further start from Lucas-Kanade tracks fitted rigidly when the aligned frame scores above restart_score."""
    restart_score: float = 1.0
    """Alignment score (mean truncated cost) above which the flow start is tried."""
    lost_score: float = 8.0
    """A frame whose alignment scores above this (an outlier or a point out of view costs ~9, a good frame 0.2-1)
    matches nothing: the part is lost there, and every query is invisible from that frame on."""
    flow_min_region_px: int = 400
    """The flow start is for large regions only (Lucas-Kanade windows on a small part are mostly background)."""
    flow_points: int = 150
    """Most textured visible region points the flow start tracks."""
    flow_window: int = 21
    flow_levels: int = 4
    flow_inlier_m: float = 0.01
    """Inlier distance of the flow start's rigid fit."""
    prior_rotation_deg: float = 1.0
    """Scale of the prior that keeps each frame's rotation near the previous one turned on by ``prior_turn_keep`` of
    the previous frame's turn (0 turns the prior off); it decides only where the images do not (the spin of a ball, a
    small part)."""
    prior_turn_keep: float = 0.0
    """Fraction of the previous frame's turn the prior expects again: 0 expects no turn, 1 the same turn."""
    max_points: int = 1500
    """Region pixels used in the alignment at full resolution (a random subset beyond this)."""
    coarse_points: int = 200
    """A coarser level uses a quarter of the points of the one below, but at least this many."""
    damping: float = 1e-3
    """Initial Levenberg-Marquardt damping."""
    tolerance_m: float = 1e-4
    """Iterations stop when a step moves less than this (and turns less than tolerance_rad)."""
    tolerance_rad: float = 1e-4
    tolerance_cost: float = 1e-3
    """...or lowers the cost by less than this fraction."""
    crop_margin_px: int = 48
    """The images are processed on a window this much larger than the region's predicted extent (0: whole image)."""
    far_depth_m: float = 10.0
    """Depth given to pixels without a measurement."""
    seed: int = 0

    def __post_init__(self) -> None:
        if not 1 <= self.levels <= 6:
            raise ValueError(f"levels must be between 1 and 6, got {self.levels}")
        if self.iterations < 1 or self.fine_iterations < 1:
            raise ValueError(f"iterations and fine_iterations must be >= 1, got {self.iterations}, {self.fine_iterations}")
        if not 0 <= self.prior_turn_keep <= 1:
            raise ValueError(f"prior_turn_keep must be in [0, 1], got {self.prior_turn_keep}")
        if not 0 <= self.velocity_damping <= 1.5:
            raise ValueError(f"velocity_damping must be in [0, 1.5], got {self.velocity_damping}")
        for key in ("depth_sigma_m", "occlusion_tolerance_m", "min_grey_sigma", "mask_sigma", "visibility_tolerance_m",
                    "damping", "tolerance_m", "tolerance_rad", "tolerance_cost", "far_depth_m", "search_grey_sigma",
                    "restart_score", "lost_score", "flow_inlier_m", "lift_tolerance_m",
                    "search_depth_m"):
            if not getattr(self, key) > 0:
                raise ValueError(f"{key} must be positive, got {getattr(self, key)}")
        for key in ("depth_weight", "mask_weight"):
            if not getattr(self, key) >= 0:
                raise ValueError(f"{key} must be >= 0, got {getattr(self, key)}")
        if self.search_px < 0 or self.search_points < 6 or self.prior_rotation_deg < 0 or self.second_start_px < 0:
            raise ValueError("search_px must be >= 0, search_points >= 6 and prior_rotation_deg >= 0")
        if self.flow_points < 6 or self.flow_window < 3 or self.flow_window % 2 == 0 or not 0 <= self.flow_levels <= 8:
            raise ValueError("flow_points must be >= 6, flow_window an odd number >= 3, flow_levels in 0..8")
        if self.max_points < 6 or self.coarse_points < 6 or self.min_visible < 3 or self.crop_margin_px < 0:
            raise ValueError(f"max_points must be >= 6, got {self.max_points}")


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
    window: int = 21
    """Lucas-Kanade window side (odd)."""
    levels: int = 3
    """Pyramid levels above the full image (Lucas-Kanade and Farneback)."""
    max_iterations: int = 30
    min_eigen_threshold: float = 1e-4
    dis_preset: Literal["ultrafast", "fast", "medium"] = "fast"
    dis_finest_scale: int = 1
    """DIS stops at this pyramid scale (0: full resolution). The presets stop at 2 (1/4 resolution), which costs
    ~0.1 px per frame on a pure translation; 1 costs ~0.02 px at ~5 ms per 320x240 flow."""
    fb_threshold_px: float = 1.0
    """A point whose forward-then-backward track misses its start by more than this is lost."""
    depth_check_m: float = 0.01
    """A track whose lifted point is this far off the rigid motion fitted to all tracks is dropped (0: no check)."""
    fit_inlier_m: float = 0.01
    """Inlier distance of the per-frame rigid fit."""
    min_fit_points: int = 6
    """The rigid fit (and with it the checks and the re-seeding) needs this many tracks."""
    use_masks: bool = True
    """Where the video carries per-frame part masks, a query that started on the mask must stay on it."""
    mask_margin_px: int = 2
    """The masks are dilated by this much first."""
    reseed: bool = True
    """Re-seed lost queries where the fitted motion carries them, if the measured depth agrees."""
    reseed_tolerance_m: float = 0.01
    seed: int = 0

    def __post_init__(self) -> None:
        if self.window < 3 or self.window % 2 == 0:
            raise ValueError(f"window must be an odd number >= 3, got {self.window}")
        if not 0 <= self.levels <= 8:
            raise ValueError(f"levels must be between 0 and 8, got {self.levels}")
        if self.max_iterations < 1 or self.min_eigen_threshold <= 0:
            raise ValueError("max_iterations must be >= 1 and min_eigen_threshold > 0")
        for key in ("fb_threshold_px", "fit_inlier_m", "reseed_tolerance_m"):
            if not getattr(self, key) > 0:
                raise ValueError(f"{key} must be positive, got {getattr(self, key)}")
        if not 0 <= self.dis_finest_scale <= 4:
            raise ValueError(f"dis_finest_scale must be in 0..4, got {self.dis_finest_scale}")
        if self.depth_check_m < 0 or self.mask_margin_px < 0 or self.min_fit_points < 3:
            raise ValueError("depth_check_m and mask_margin_px must be >= 0, min_fit_points >= 3")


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
