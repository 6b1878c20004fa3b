"""Parameters of the registration tracker and the retrieval video generator (a light module: no open3d import)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from partflow.params import check_fields, count, nonnegative, positive, ranged

MAX_ITERATIONS = 10_000
"""Most ICP iterations per stage."""


@dataclass
class RegistrationParams:
    """``registration``: the part's point cloud (video depth inside the per-frame part mask) registered by open3d ICP
    frame by frame; the query pixels are carried with the accumulated rigid motion.

    The rotation guard (``rotation_guard``): every frame is also aligned with its rotation held at the previous
    frame's (translation only: a centroid shift refined by an ICP that solves for the translation alone). ICP's
    rotation is kept only where it lowers the inlier RMSE by more than ``rotation_margin_m``; otherwise the
    translation-only alignment is taken. The RMSE compares the two alignments on the same points, measured on the
    frame: its points that either alignment explains (within ``max_correspondence_m`` of the moved source; a point
    that only one of them explains counts at ``guard_cap_m`` for the other, and every residual is capped there),
    point-to-plane against the source's normals whatever the ICP variant, since point-to-point distances carry the
    sampling spacing of the depth pixels (~1-2 mm), which hides a millimetre of improvement. It is measured on the
    frame rather than on the source so that source points that turned out of view do not count against the turn that
    hid them. Thin and round parts (a faucet lever, a button) fit about as well turned as not, and plain ICP turns
    them (a lever flipped 179 degrees, a button spun 77-102 degrees although it only translates): the guard keeps a
    turn only where the geometry asks for it. The price: with ``reference = "first"`` a slow real turn shows in steps,
    each once it lowers the RMSE by the margin (on a 10 x 6 x 4 cm box turning 1-2 degrees a frame, up to 2 degrees
    behind).
    """

    method: Literal["generalized", "point-to-plane", "point-to-point"] = "generalized"
    """open3d ICP variant: generalized ICP (plane-to-plane, open3d's covariances; the default: accurate on boxes, flat
    and round parts), point-to-plane (normals estimated by open3d on the target; ill-conditioned on a flat part, a door
    or a drawer front, where it spins the part in its own plane) or point-to-point (converges slowly on smooth
    surfaces)."""
    use_colour: bool = False
    """Use open3d's coloured ICP (point-to-plane geometry plus the video's colour) instead of ``method``'s geometric
    term; it helps on textured parts and does nothing on uniform ones."""
    colour_lambda_geometric: float = ranged(0.968, lo=0, lo_open=True, hi=1)
    """Weight of the geometric term in coloured ICP (open3d's default)."""
    reference: Literal["first", "previous"] = "first"
    """'first': frame 0's part cloud is registered into every frame (no drift; the rotation guard holds the previous
    frame's rotation, so a slow turn shows once it has built up past the margin). 'previous': frame n-1's cloud into
    frame n and the increments accumulated (follows a part whose visible side changes, but drifts, and the guard's
    margin applies per frame, so a turn slower than the margin per frame is lost)."""
    predict: Literal["constant-velocity", "previous"] = "constant-velocity"
    """Initial guess of each frame: the previous frame's motion carried on, or the previous pose."""
    voxel_m: float = nonnegative(0.003)
    """Voxel size of the down-sampling before ICP (0: no down-sampling)..."""
    max_points: int = count(1500, minimum=50)
    """...grown until a cloud keeps at most this many points (the cost of ICP grows with them; a 320 x 240 door of
    ~4000 pixels registers as accurately from 1500)."""
    normal_radius_m: float = positive(0.012)
    """Neighbourhood radius of open3d's normal estimation (at most ``normal_max_nn`` neighbours); raised to 3 times the
    point spacing of frame 0's cloud where that is coarser (a small part far away: Meta-World's faucet handle at 1.8 m
    is sampled every ~9 mm at 320 x 240)."""
    normal_max_nn: int = count(30, minimum=3, hi=1000)
    max_correspondence_m: float = positive(0.015)
    """Largest point distance that counts as a correspondence in the fine ICP stage, in the fitness and in the RMSE;
    raised to 2.5 times the point spacing of frame 0's cloud where that is coarser."""
    coarse_factor: float = ranged(3.0, lo=1, hi=20)
    """A coarse ICP stage with ``coarse_factor`` times the correspondence distance runs first (1: no coarse stage)."""
    iterations: int = count(30, hi=MAX_ITERATIONS)
    """ICP iterations at most per stage."""
    fitness_threshold: float = ranged(0.2, lo=0, hi=1, hi_open=True)
    """A frame whose registration matches less than this fraction of the source points (open3d's fitness) is lost:
    every query is invisible from that frame on."""
    min_points: int = count(20, minimum=6)
    """A frame whose part mask holds fewer valid depth pixels than this is lost (frame 0: an error)."""
    rotation_guard: bool = True
    """Compare ICP against the translation-only alignment and keep the rotation only when it pays (see the class)."""
    rotation_margin_m: float = nonnegative(0.001)
    """How much ICP's rotation must lower the inlier RMSE (metres) to be kept."""
    guard_cap_m: float = positive(0.005)
    """Residuals are capped at this in the RMSE the guard (and the choice between ICP's starts) compares, so that the
    points no alignment explains (a newly seen face, stray mask pixels) do not drown the margin."""
    translation_iterations: int = count(10, hi=MAX_ITERATIONS)
    """Iterations of the translation-only ICP per stage."""
    mask_margin_px: int = nonnegative(2, hi=256)
    """The per-frame masks are dilated by this much for the visibility check of a query that starts on the part."""
    occlusion_tolerance_m: float = positive(0.01)
    """A carried query is visible where the video's depth at its pixel is within this of its own depth."""

    def __post_init__(self) -> None:
        check_fields(self)
        if self.voxel_m >= self.max_correspondence_m:
            raise ValueError(f"voxel_m must be below max_correspondence_m ({self.max_correspondence_m}), "
                             f"got {self.voxel_m!r}")


@dataclass
class RetrievalParams:
    """``retrieval``: a recorded demonstration of the same task and camera (``partflow record``), its part moved onto
    the current part and splatted into the current frame (a baseline for learned video generators)."""

    data: str = ""
    """Dataset folder recorded by ``partflow record`` (``<task>/<camera>/seed_*.h5``)."""
    num_frames: int | None = count(None, hi=256)
    """Future frames N of the output; the demonstration's frames are resampled to it (nearest recorded frame, no
    interpolation). Unset: the demonstration's own count."""
    composite: Literal["always", "nearer"] = "always"
    """Where the moved part's points land: 'always' replaces the frame's rgb/depth there (the demo's points are the
    ones its camera saw, so they are already cut by what hid them in the demo, and the current part's own frame-0
    pixels must not hide it: a button sinking behind its start position), 'nearer' only where they are nearer than
    the current frame's depth (a z-test against the static scene)."""
    fill_holes: bool = True
    """Fill single-pixel holes of the splat (pixels with at least 5 of 8 covered neighbours take their mean)."""
    align: Literal["yaw", "translation"] = "translation"
    """How the demo is moved onto the current part: 'yaw' turns it about the vertical by the yaw between the surfaces
    the two parts are mounted on (a cabinet front; for a part on a horizontal surface, with a goal, the yaw that points
    the demo's travel at the goal) and then translates it; 'translation' only translates it (centroid onto
    centroid; the default, as Meta-World's fixed-yaw layouts were measured with; the tabletop, whose layouts turn per
    seed, sets 'yaw')."""
    yaw_weight_m: float = nonnegative(0.2)
    """Metres of centroid distance one radian of yaw difference costs when choosing the nearest demo (0: by distance
    only; only where both yaws are known)."""
    scene_goal: bool = False
    """Without a goal, for a part that stands on a horizontal surface and that the demo carries away: find the demo's
    target again in the current scene (its frame-0 points around the part's final position, shifted horizontally onto
    the current points: :mod:`partflow_registration.scene_goal`) and bend the demo onto the demo's end moved there."""
    scene_goal_refine: bool = False
    """Refine the scene goal's grid shift by the move of the target's centroid (a bowl of another radius overlaps
    the demo's over a range of shifts: :func:`partflow_registration.scene_goal.scene_goal`)."""
    min_scene_fit: float = ranged(0.5, lo=0.0, hi=1.0)
    """Fewest fraction of the demo's target cells that must land on current points for the scene goal to be used."""
    appearance: Literal["demo", "current"] = "demo"
    """What is splatted in each frame: 'demo' (the default, as Meta-World was measured with): the demo's own part
    points as its camera recorded them in that frame, moved onto the current part; 'current': the current part's
    frame-0 points (mask + depth) carried by the demo's recorded part motion (its ``part_poses``, moved by the same
    alignment and bend), so the video shows this part's own shape moving, not the demo's. The demo's part may differ
    in size (the tabletop draws a cup's height and radius per seed), and a frame-0 cloud registered against another
    part's cloud fits a translation about as well as the turn (a cup's 115-degree pour tilt is lost); with 'current'
    the shapes agree. Needs clips with recorded part poses."""
    hinge_from_scene: bool = False
    """For a demo whose part turns about one fixed axis (a door), with ``appearance = "current"``: move that axis
    across the current door by the difference of the two doors' handle-to-edge distances (measured along the plane
    behind each handle: :mod:`partflow_registration.hinge_edge`), so a wider door swings its handle on its own, wider
    arc; the part then turns about that axis by the demo's angles."""
    hinge_bend: bool = False
    """With a goal, bend a demo whose part turns about one fixed axis (a door) by scaling its rotation angle (the part
    stays on its arc), instead of the straight shift used for other motions."""
    carry_tracked: bool = False
    """Also move the rest of the tracked region (``PartMask.track_mask`` less the part: the door around its handle) by
    the demo's recorded part motion (its ``part_poses``, aligned and bent as the part) and splat it under the part in
    each frame. The demos' masks hold the part alone, so without it a door's handle swings in the video while the door
    stays shut, and a tracker's queries on the door find the closed door's depth and are dropped (a turning handle,
    seen edge-on, then leaves a fit on a handful of points). Needs clips with recorded part poses."""

    def __post_init__(self) -> None:
        check_fields(self)
        if self.hinge_from_scene and self.appearance != "current":
            raise ValueError("hinge_from_scene turns the current part about the door's own hinge, so it needs "
                             "appearance = 'current' (the demo's part points keep the demo's radius)")
        if not isinstance(self.data, str) or not self.data.strip():
            raise ValueError("data must name a dataset folder recorded by `partflow record` "
                             "(e.g. --set video_generator.data=data/demos)")
