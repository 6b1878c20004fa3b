"""Parameters of the antipodal grasp detector (a light module: no open3d or fcl import).

All lengths are metres, all angles degrees. Every value is checked in ``__post_init__``; a bad one raises
``ValueError`` naming the field, which the registry turns into a ``ConfigError``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from partflow.params import check_fields, count, fraction, nonnegative, positive, ranged


def _vector3(name: str, value: tuple[float, ...], *, nonzero: bool) -> None:
    if len(value) != 3 or not all(math.isfinite(v) for v in value):
        raise ValueError(f"{name} must be 3 finite numbers, got {value!r}")
    if nonzero and math.hypot(*value) < 1e-9:
        raise ValueError(f"{name} must not be the zero vector")


@dataclass(frozen=True)
class AntipodalParams:
    """How the antipodal detector samples, scores and checks candidates, and when it pushes instead of grasping."""

    # -- sampling ------------------------------------------------------------------------------------------------------
    num_samples: int = count(64)
    """Surface points (farthest-point sampled on the downsampled part cloud) that seed candidates."""
    num_approaches: int = count(8, hi=360)
    """Approach directions tried around each closing axis, evenly spaced over 360 deg."""
    depths: tuple[float, ...] = nonnegative((0.015, 0.028, 0.04))
    """How far the fingertips reach past the part's front along the approach (clipped to 95% of the finger depth)."""
    min_contact_depth: float = positive(0.01)
    """The fingertips reach at least this far past the contact line, so the contacts are on the pads, not the tips."""
    voxel_size: float = positive(0.004)
    """Voxel size of the part downsampling (open3d) that normals, curvature and candidates are computed on."""
    normal_radius: float = positive(0.008)
    """Neighbourhood radius of the normal and curvature estimates."""
    max_neighbors: int = count(30, hi=1000)
    """At most this many neighbours per normal estimate."""
    min_normal_neighbours: int = count(0, minimum=0, hi=100)
    """Where ``normal_radius`` holds fewer points than this around the median point (the query included), the radius
    grows to twice the median point spacing. 0 (the default, as every Meta-World and tabletop row was measured with)
    keeps the fixed radius, which holds 1-4 points on clouds sampled ~8 mm apart (a part seen from afar): their
    normals are then open3d's default +z."""
    max_curvature: float = fraction(0.08)
    """Surface variation lambda_min / sum(lambda) above which a point is an edge/corner and seeds no candidate."""
    viewpoint: tuple[float, float, float] | None = ranged(None)
    """World position of the camera. If set, normals are turned toward it (right for single-view clouds);
    otherwise they are turned outward by a free-space test against the scene plus a vote away from the part centroid."""

    # -- antipodality --------------------------------------------------------------------------------------------------
    friction_cone_deg: float = ranged(20.0, lo=0, lo_open=True, hi=90, hi_open=True)
    """Half-angle of the friction cone: the closing line must lie inside both contacts' cones."""
    allow_one_sided: bool = True
    """Also keep candidates whose far contact is not observed (single-view clouds see one side of a part): the far
    side either ends where the view does (a side wall is seen along the closing extent) or is extrapolated as a
    circle; they are scored with ``one_sided_weight``."""
    one_sided_weight: float = fraction(0.4)
    """Antipodality of a one-sided candidate is this x that of its observed contact; a two-sided (observed) pair
    scores 0.5-1, so below 0.5 observed pairs are preferred."""
    one_sided_wall_fraction: float = fraction(0.7)
    """A far contact seen edge-on is where the part ends (no extrapolation) when a side wall (normals across the
    closing axis, within twice ``unobserved_angle_deg``) is seen along at least this fraction of the closing extent;
    otherwise the hidden far side is extrapolated as a circle."""
    unobserved_angle_deg: float = ranged(10.0, lo=0, lo_open=True, hi=45, hi_open=True)
    """A contact whose normal is within this of perpendicular to the closing axis is seen edge-on."""

    # -- scoring -----------------------------------------------------------------------------------------------------
    # score = antipodality x (weighted mean of the other terms); the weights below are normalised by their sum
    weight_centring: float = nonnegative(0.15)
    """The part fills the finger pads evenly (not at their edge)."""
    weight_points: float = nonnegative(0.15)
    """There are points between the fingers (saturates at a surface over half the pad)."""
    weight_approach: float = nonnegative(0.3)
    """The approach follows ``approach_direction``."""
    weight_visible_side: float = nonnegative(0.15)
    """The approach comes from the side the part was seen from (against its mean outward normal)."""
    weight_part_centre: float = nonnegative(0.25)
    """The grasp is near the centre of the part's robust bounding box (balanced, away from its ends)."""
    weight_across: float = nonnegative(0.2)
    """For elongated parts, the fingers close across the long (PCA) axis, pads along it."""
    weight_contact_depth: float = nonnegative(0.15)
    """The contacts sit deep in the finger pads, not at the tips."""
    lift_height: float = nonnegative(0.03)
    """When the predicted motion raises the part's body by more than this (m) and the body's cloud is given, the
    part-centre term measures from a balance point toward the body's centroid (0 turns this off)."""
    sphere_tolerance: float = fraction(0.08)
    """A part whose surface fits a sphere (smaller than the opening) within this fraction of its radius (RMS) is
    grasped through the sphere's centre rather than its visible box centre (0: off)."""
    balance_blend: float = fraction(0.5)
    """Where the balance point lies from the part's centre (0) to the part point nearest the body's centroid (1)."""
    approach_direction: tuple[float, float, float] = ranged((0.0, 0.0, -1.0))
    """Preferred approach in the world frame (default: straight down, world z up)."""

    # -- collisions ----------------------------------------------------------------------------------------------------
    collision_voxel_size: float = positive(0.005)
    """The scene (and part) cloud becomes cubes of this side, one per occupied voxel, for the fcl check."""
    collision_margin: float = positive(0.005)
    """Clearance added on each side of the part between the fingers (>= sqrt(3)/2 x the collision voxel size)."""
    max_grasps: int = count(10)
    """At most this many collision-free grasps are returned, best first."""
    nms_distance: float = positive(0.01)
    """A grasp closer than this (and within ``nms_angle_deg``) to a better returned one is dropped as a duplicate."""
    nms_angle_deg: float = nonnegative(20.0, hi=180)

    # -- pushing -------------------------------------------------------------------------------------------------------
    push_min_travel: float = positive(0.002)
    """Below this the part does not move (no push)."""
    push_max_travel: float = positive(0.10)
    """A push is a short stroke: the part's reference point travels at most this far."""
    push_max_rotation_deg: float = nonnegative(5.0, hi=180)
    """A push barely rotates the part."""
    push_max_lateral: float = fraction(0.3)
    """Largest sideways deviation from the straight stroke, as a fraction of the travel (min 3 mm)."""
    push_face_angle_deg: float = ranged(35.0, lo=0, lo_open=True, hi=90, hi_open=True)
    """A point is on the pushed face when its outward normal is within this angle of the reversed push direction."""
    push_min_face_fraction: float = fraction(0.15)
    """A push needs at least this fraction of the part's points on a face the motion goes into..."""
    push_sweep_fraction: float = fraction(0.1)
    """...or this fraction of its points to run into other scene points when swept along the stroke (0: off)."""
    push_sweep_radius: float = positive(0.01)
    """How near a swept part point must pass a scene point to count as running into it (m)."""
    flat_thickness: float = positive(0.008)
    """A part thinner than this along its thinnest axis counts as flat: with no feasible grasp it is pushed instead."""

    def __post_init__(self) -> None:
        check_fields(self)  # the declared ranges (finite numbers, counts >= 1, fractions in [0, 1], ...)
        if not self.depths:
            raise ValueError("depths must list at least one depth")
        if self.normal_radius < 2 * self.voxel_size:
            raise ValueError(f"normal_radius ({self.normal_radius}) must be at least twice voxel_size "
                             f"({self.voxel_size}) so that every normal has neighbours")
        if self.collision_margin < self.collision_voxel_size * math.sqrt(3) / 2:
            raise ValueError(f"collision_margin ({self.collision_margin}) must be >= sqrt(3)/2 x collision_voxel_size "
                             f"({self.collision_voxel_size}), how far a voxel cube can reach past its points: "
                             "otherwise the fingers touch the voxels of the part they close on")
        if self.push_min_travel >= self.push_max_travel:
            raise ValueError(f"push_min_travel ({self.push_min_travel}) must be < push_max_travel "
                             f"({self.push_max_travel})")
        weights = [name for name in self.__dataclass_fields__ if name.startswith("weight_")]
        if not any(getattr(self, name) > 0 for name in weights):
            raise ValueError(f"{', '.join(weights)}: at least one score weight must be positive")
        _vector3("approach_direction", self.approach_direction, nonzero=True)
        if self.viewpoint is not None:
            _vector3("viewpoint", self.viewpoint, nonzero=False)
