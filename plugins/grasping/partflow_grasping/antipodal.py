"""Antipodal grasp detection on point clouds, in the spirit of GPD (ten Pas et al., 2017), plus push contacts.

Pipeline of :meth:`AntipodalGraspDetector.detect`:

1. **Surface.** The part cloud is voxel-downsampled (open3d); normals and covariances come from open3d, curvature is
   the surface variation ``lambda_min / sum(lambda)`` of the covariance. Normals are turned outward: toward
   ``viewpoint`` when one is given, otherwise by free-space votes made consistent over the surface (see
   :meth:`AntipodalGraspDetector._outward_sign`).
2. **Push or grasp.** See :mod:`partflow_grasping.motion` for the push rule; a pushed part gets one contact pose.
3. **Candidates.** Seeds are farthest-point samples among the low-curvature surface points. A seed ``p`` pairs with
   the part point ``q`` that best satisfies the two-contact friction-cone condition (the line ``p - q`` lies inside
   both contacts' cones, ``|p - q|`` fits between the fingers); a seed without an observed partner (single views) is
   kept as *one-sided*, closing along its normal. On elongated parts, half the seeds also close across the part
   (in their tangent plane, across the long principal axis), which is all a face seen head-on offers. Each closing
   axis gets ``num_approaches`` approach directions around it and ``len(depths)`` depths: how far the fingertips
   reach past the part's front along the approach (the first part point they meet, within a finger length of the
   contact line), and at least ``min_contact_depth`` past the contact line.
4. **Closing region.** For each candidate the part points inside the volume the fingers sweep give the opening
   (their extent along the closing axis plus ``collision_margin`` on each side, rejected above ``max_width``); the
   gripper is recentred on them, and the points at the two extremes are the actual contacts.
5. **Score** = antipodality x the weighted mean (weights normalised by their sum) of seven terms, each in [0, 1]:

   * antipodality: at each of the two extreme contacts, ``q = (cos(angle) - cos(cone)) / (1 - cos(cone))`` with
     ``angle`` between the contact's mean outward normal and the closing direction (1 on the axis, 0 at the edge of
     the friction cone, forgiving small normal errors); a two-sided candidate scores ``0.5 + 0.5 min(q+, q-)``.
     A candidate whose far contact is not in its cone may be *one-sided* (single views see one side of a part),
     scored ``one_sided_weight x (0.5 + 0.5 q)`` of its observed contact x a certainty factor. If the far contact
     is seen edge-on (normal within ``unobserved_angle_deg`` of perpendicular) and a side wall (points whose
     normals lie across the closing axis) is seen along at least ``one_sided_wall_fraction`` of the closing extent,
     the part ends where the view does (the front of a bar ending at its bottom edge): the observed extent is used.
     Otherwise the far side is taken for a convex surface seen up to its limb (a can, a round bar) and its hidden
     rest is extrapolated as a circle through the contacts: the opening grows by ``extent x tan^2(angle / 2)`` on
     that side (the full diameter for a can seen from the front), and the certainty factor is ``1 - 0.5 x`` the
     extrapolated share of the extent. A face seen head-on (both contacts edge-on, walled) scores
     ``one_sided_weight x 0.5``. A far normal pointing the wrong way is rejected. Observed pairs therefore outrank
     one-sided guesses;
   * centring: ``1 - |mean y of the closing-region points| / (finger half width)``, i.e. the part fills the finger
     pads evenly rather than sitting at their edge;
   * points: closing-region point count / the count of a surface covering half the finger pad (saturating at 1):
     evidence that there is something to hold (GPD's occupancy), without favouring the biggest regions;
   * approach: ``(1 + approach . approach_direction) / 2`` (default: from above);
   * visible side: ``(1 - approach . mean outward normal) / 2``, i.e. approach from the side the camera saw, through
     space observed to be free;
   * part centre: ``1 - distance(grasp centre, part's robust box centre) / part radius``: balanced grasps, away from
     the ends of the part;
   * across: ``1 - elongation x max(|closing axis . long axis|, |approach . long axis|)`` (PCA): on elongated parts
     the fingers close across the long axis and their pads lie along it;
   * contact depth: how far behind the fingertips the two contacts sit (the shallower one), full marks at half the
     finger length: the part is held by the pads, not pinched at the tips.

6. **Collisions.** In score order, each candidate's width is refined on the raw part points, then its finger and palm
   boxes (:class:`~partflow_grasping.collision.VoxelCollider`, python-fcl) are tested against the voxelised scene
   *including the part*: part points between the fingers are free by construction, part points in the way of a
   finger or the palm collide. A k-d tree pre-test settles the sure collisions of a batch of candidates first.
   Near-duplicates of an accepted grasp are skipped; at most ``max_grasps`` are returned.

If no candidate fits in the gripper, or the part is flat (thinner than ``flat_thickness``) and none is collision-free,
the part is pushed instead: along its motion if it moves, else into its dominant visible face.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import open3d as o3d
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import breadth_first_order, connected_components, minimum_spanning_tree
from scipy.spatial import cKDTree

from partflow.errors import InputError, PlanningError
from partflow.interfaces import GraspDetector, GripperModel
from partflow.types import Grasp
from partflow_grasping.checks import check_cloud, check_motion
from partflow_grasping.collision import VoxelCollider
from partflow_grasping.gripper import GripperGeometry
from partflow_grasping.motion import MotionSummary, contact_frame, is_push, summarize_motion
from partflow_grasping.params import AntipodalParams

SOURCE = "antipodal"


@dataclass
class Surface:
    """The downsampled part surface: points, outward unit normals, curvature (surface variation)."""

    points: np.ndarray
    normals: np.ndarray
    curvature: np.ndarray

    @property
    def mean_normal(self) -> np.ndarray:
        """Unit mean of the outward normals (the side the part was seen from); zero if they cancel."""
        m = self.normals.sum(axis=0)
        n = np.linalg.norm(m)
        return m / n if n > 1e-9 * len(self.normals) else np.zeros(3)


@dataclass
class _Candidates:
    """Flat arrays of the candidates that fit in the gripper, best first."""

    rotation: np.ndarray  # (C, 3, 3) columns x (closing), y, z (approach)
    window_centre: np.ndarray  # (C, 3) centre of the closing-region window (before recentring)
    offset: np.ndarray  # (C,) origin = window centre + offset x approach (+ recentring along the closing axis)
    hidden: np.ndarray  # (C, 2) extrapolated unseen extent beyond the observed (-x, +x) extremes, metres
    score: np.ndarray  # (C,)
    terms: np.ndarray  # (C, 8) antipodal, centring, points, approach, visible side, part centre, across, depth


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, 1e-12)


@dataclass(frozen=True)
class _Shape:
    centre: np.ndarray  # robust bounding-box centre (2nd-98th percentiles along the principal axes)
    radius: float  # half its diagonal
    axes: np.ndarray  # (3, 3) principal axes as columns, largest spread first
    elongation: float  # 1 - sqrt(lambda_2 / lambda_1), 0 for round or square parts, -> 1 for bars
    max_extent: float = 0.0  # the largest robust extent along a principal axis


def _shape(points: np.ndarray) -> _Shape:
    mean = points.mean(axis=0)
    evals, evecs = np.linalg.eigh(np.cov((points - mean).T) if len(points) > 1 else np.eye(3))
    s = (points - mean) @ evecs
    lo, hi = np.percentile(s, 2, axis=0), np.percentile(s, 98, axis=0)
    centre = mean + evecs @ (0.5 * (lo + hi))
    radius = max(0.5 * float(np.linalg.norm(hi - lo)), 1e-3)
    elongation = float(1 - np.sqrt(max(evals[1], 0) / evals[2])) if evals[2] > 0 else 0.0
    return _Shape(centre, radius, evecs[:, ::-1], elongation, float(np.max(hi - lo)))


def fit_sphere(points: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Least-squares sphere through ``points``: (centre, radius, RMS radial residual)."""
    a = np.hstack([2 * points, np.ones((len(points), 1))])
    b = (points**2).sum(axis=1)
    sol, *_ = np.linalg.lstsq(a, b, rcond=None)
    centre = sol[:3]
    radius = float(np.sqrt(max(sol[3] + centre @ centre, 0.0)))
    residual = float(np.sqrt(np.mean((np.linalg.norm(points - centre, axis=1) - radius) ** 2)))
    return centre, radius, residual


def farthest_point_sampling(points: np.ndarray, k: int) -> np.ndarray:
    """Indices of ``k`` points spread over ``points``, starting from the point farthest from the centroid."""
    k = min(k, len(points))
    chosen = np.empty(k, dtype=np.int64)
    chosen[0] = int(np.argmax(np.linalg.norm(points - points.mean(axis=0), axis=1)))
    dist = np.linalg.norm(points - points[chosen[0]], axis=1)
    for i in range(1, k):
        chosen[i] = int(np.argmax(dist))
        dist = np.minimum(dist, np.linalg.norm(points - points[chosen[i]], axis=1))
    return chosen


@dataclass
class DetectionReport:
    """What one detection found and decided: the grasps best first, and ``info``: the mode (``grasp``, ``push``,
    ``contact-fallback``), the point and candidate counts, the motion summary and the timings (JSON-able values)."""

    grasps: list[Grasp]
    info: dict[str, Any]


class AntipodalGraspDetector(GraspDetector):
    """GPD-style antipodal grasps (or push contacts) on a part cloud, checked against the scene with python-fcl.

    :meth:`detect_with_report` also says what the detection decided and counted (a :class:`DetectionReport`).
    """

    def __init__(self, params: AntipodalParams | None = None) -> None:
        super().__init__(params if params is not None else AntipodalParams())

    # ------------------------------------------------------------------------------------------------------------------
    # public API

    def detect(self, part_points: np.ndarray, scene_points: np.ndarray, gripper: GripperModel,
               part_motion: np.ndarray | None = None, *,
               viewpoint: tuple[float, float, float] | np.ndarray | None = None,
               body_points: np.ndarray | None = None) -> list[Grasp]:
        """Grasps (or one push contact) best first: :meth:`detect_with_report`'s grasps."""
        return self.detect_with_report(part_points, scene_points, gripper, part_motion, viewpoint=viewpoint,
                                       body_points=body_points).grasps

    def detect_with_report(self, part_points: np.ndarray, scene_points: np.ndarray, gripper: GripperModel,
                           part_motion: np.ndarray | None = None, *,
                           viewpoint: tuple[float, float, float] | np.ndarray | None = None,
                           body_points: np.ndarray | None = None) -> DetectionReport:
        """Grasps (or one push contact) best first, as world poses of the canonical gripper frame, with the report.

        ``part_points``/``scene_points`` are world-frame (M, 3) clouds (the scene may include the part);
        ``part_motion`` the part's displacements from frame 0 (N+1, 4, 4); ``viewpoint`` (optional, else
        ``params.viewpoint``) the camera position, used to orient normals of single-view clouds; ``body_points``
        (optional) the whole rigid body the part belongs to (a wrench whose handle is the part): when the motion
        lifts it, grasps near the body's centroid (its centre of mass, for a uniform body) are preferred, so that it
        does not turn out of the fingers under its own weight.
        Raises :class:`InputError` for empty/non-finite/misshaped inputs and :class:`PlanningError` when no
        collision-free grasp or contact exists.
        """
        p: AntipodalParams = self.params
        t0 = time.perf_counter()
        part = check_cloud("part_points", part_points)
        scene = check_cloud("scene_points", scene_points)
        geometry = GripperGeometry.from_model(gripper)
        motion = None if part_motion is None else check_motion(part_motion)
        if viewpoint is None:
            viewpoint = p.viewpoint
        if viewpoint is not None:
            viewpoint = np.asarray(viewpoint, dtype=np.float64)
            if viewpoint.shape != (3,) or not np.all(np.isfinite(viewpoint)):
                raise InputError(f"viewpoint must be 3 finite coordinates, got {viewpoint!r}")
        diag: dict[str, Any] = {"part_points": len(part), "scene_points": len(scene)}

        # every candidate origin lies within a finger length + depth of a contact line, itself within half the opening
        # of a part point; the boxes lie within `reach` of the origin: farther scene points cannot matter
        reach = (geometry.reach + (geometry.pad_z[1] - geometry.pad_z[0]) + max(p.depths) + geometry.max_width / 2
                 + p.collision_voxel_size)
        bounds = (part.min(axis=0) - reach, part.max(axis=0) + reach)
        collider = VoxelCollider(np.vstack([scene, part]), p.collision_voxel_size, bounds)
        diag["scene_voxels"] = collider.num_voxels
        surface = self.estimate_surface(part, collider, viewpoint)
        diag["surface_points"] = len(surface.points)
        t1 = time.perf_counter()

        summary = None if motion is None else summarize_motion(motion, np.median(part, axis=0))
        if summary is not None:
            diag["motion"] = {"travel_m": summary.travel, "max_rotation_deg": summary.max_rotation_deg,
                              "lateral_m": summary.lateral}
        if is_push(summary, surface.normals, p, surface.points, scene):
            diag["mode"] = "push"
            grasps = [self._contact(surface, summary.direction, collider, geometry, diag)]
        else:
            balance = self._balance_point(part, body_points, motion)
            if balance is not None:
                diag["balance_point"] = balance.round(4).tolist()
            grasps, stats = self._grasps(part, surface, geometry, collider, balance)
            diag.update(stats)
            if not grasps:  # sparse single views of small parts defeat pair sampling: grasp through the centre
                grasps = self._centre_grasps(part, geometry, collider)
                diag["centre_grasps"] = len(grasps)
            if grasps:
                diag["mode"] = "grasp"
            else:
                thickness = self._thickness(surface.points)
                diag["thickness_m"] = thickness
                if stats["fitting"] > 0 and thickness >= p.flat_thickness:
                    raise PlanningError(
                        f"no collision-free grasp: sampled {stats['sampled']} candidates on {stats['seeds']} surface "
                        f"points ({stats['paired_seeds']} with an observed antipodal partner); {stats['fitting']} fit "
                        f"within the {geometry.max_width:.3f} m opening; all {stats['checked']} checked collided with "
                        f"the scene (the rest were near-duplicates or too wide on the raw points)")
                diag["mode"] = "contact-fallback"
                diag["fallback_reason"] = "too wide" if stats["fitting"] == 0 else "flat, no collision-free grasp"
                grasps = [self._contact(surface, self._fallback_direction(surface, summary), collider, geometry, diag)]
        diag["timings_s"] = {"surface": t1 - t0, "total": time.perf_counter() - t0}
        return DetectionReport(grasps, diag)

    def estimate_surface(self, part: np.ndarray, collider: VoxelCollider | None = None,
                         viewpoint: np.ndarray | None = None) -> Surface:
        """Downsample ``part``, estimate normals (open3d) and curvature, and turn the normals outward."""
        p: AntipodalParams = self.params
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(part))
        down = cloud.voxel_down_sample(p.voxel_size)
        if len(down.points) < 10 and len(part) > len(down.points):
            down = cloud  # a tiny part: keep every point
        points = np.asarray(down.points)
        if len(np.unique(np.round(points / 1e-5), axis=0)) < 3:
            raise InputError(f"part_points has fewer than 3 distinct points ({len(part)} given); a surface needs more")
        search = o3d.geometry.KDTreeSearchParamHybrid(radius=self._normal_radius(down), max_nn=p.max_neighbors)
        down.estimate_covariances(search)
        down.estimate_normals(search)
        normals = _unit(np.asarray(down.normals).copy())
        evals = np.linalg.eigvalsh(np.asarray(down.covariances))
        curvature = evals[:, 0] / np.maximum(evals.sum(axis=1), 1e-18)
        if viewpoint is not None:
            sign = np.where(np.einsum("ij,ij->i", normals, viewpoint - points) < 0, -1.0, 1.0)
        else:
            sign = self._outward_sign(points, normals, collider)
        return Surface(points, normals * sign[:, None], curvature)

    # ------------------------------------------------------------------------------------------------------------------
    # normals

    def _normal_radius(self, cloud: o3d.geometry.PointCloud) -> float:
        """``normal_radius``, or twice the cloud's median point spacing where that radius holds fewer than
        ``min_normal_neighbours`` points around the median point (a part far from the camera: a kitchen knob seen from
        1.5 m has its points 8.5 mm apart, so an 8 mm radius holds each point alone and open3d leaves every normal at
        its default +z)."""
        p: AntipodalParams = self.params
        if p.min_normal_neighbours == 0:
            return p.normal_radius
        tree = o3d.geometry.KDTreeFlann(cloud)
        counts = [tree.search_radius_vector_3d(q, p.normal_radius)[0] for q in np.asarray(cloud.points)]
        if np.median(counts) >= p.min_normal_neighbours:
            return p.normal_radius
        return max(p.normal_radius, 2.0 * float(np.median(np.asarray(cloud.compute_nearest_neighbor_distance()))))

    def _outward_sign(self, points: np.ndarray, normals: np.ndarray, collider: VoxelCollider | None) -> np.ndarray:
        """+1/-1 per normal so that the normals point out of the part.

        Local votes: a free-space test (probes 2 voxels to 8 cm along +n and -n into the voxelised scene; the side with
        more occupied probes is inside) plus a weaker vote away from the part centroid. Votes alone fail where a face
        is far from the centroid sideways, so signs are made consistent first: along a minimum spanning tree of the
        k-nearest-neighbour graph, whose edge cost grows with the angle between neighbouring normals and with how far
        the edge leaves their tangent planes (so it stays on one face, crosses edges through their blended normals, and
        does not jump between the two sides of a thin wall). Each connected patch then takes the sign its votes favour.
        """
        p: AntipodalParams = self.params
        away = points - points.mean(axis=0)
        vote = 0.5 * np.einsum("ij,ij->i", normals, _unit(away))
        if collider is not None and collider.num_voxels:
            v = collider.voxel_size
            tree = collider.tree
            steps = np.arange(2, max(3, int(round(0.08 / v))) + 1) * v  # probes 2 voxels .. 8 cm from the surface
            probes = points[:, None, None, :] + np.array([1.0, -1.0])[None, :, None, None] * \
                steps[None, None, :, None] * normals[:, None, None, :]
            dist, _ = tree.query(probes.reshape(-1, 3), k=1, distance_upper_bound=0.75 * v)
            hit = np.isfinite(dist).reshape(len(points), 2, len(steps)).sum(axis=2)
            plus, minus = hit[:, 0], hit[:, 1]
            vote = vote + (minus - plus) / np.maximum(plus + minus, 1)
        relative = self._consistent_signs(points, normals, 3 * p.normal_radius)
        labels = relative[1]
        sign = relative[0].copy()
        for comp in np.unique(labels):
            members = labels == comp
            if np.sum(sign[members] * vote[members]) < 0:
                sign[members] *= -1
        return sign

    @staticmethod
    def _consistent_signs(points: np.ndarray, normals: np.ndarray, max_edge: float) -> tuple[np.ndarray, np.ndarray]:
        """Relative signs that make neighbouring normals agree (MST propagation) and the patch label of each point."""
        m = len(points)
        k = min(9, m)
        dist, idx = cKDTree(points).query(points, k=k)
        rows = np.repeat(np.arange(m), k - 1)
        cols, d = idx[:, 1:].ravel(), dist[:, 1:].ravel()
        keep = np.isfinite(d) & (d > 0) & (d <= max_edge)
        rows, cols, d = rows[keep], cols[keep], d[keep]
        step = (points[cols] - points[rows]) / d[:, None]
        ni, nj = normals[rows], normals[cols]
        cost = (1 - np.abs(np.einsum("ij,ij->i", ni, nj)) + 0.5 * np.abs(np.einsum("ij,ij->i", ni, step))
                + 0.5 * np.abs(np.einsum("ij,ij->i", nj, step)) + 1e-6)
        graph = coo_matrix((cost, (rows, cols)), shape=(m, m)).tocsr()
        tree = minimum_spanning_tree(graph.maximum(graph.T))
        tree = tree + tree.T
        _, labels = connected_components(tree, directed=False)
        sign = np.ones(m)
        for comp in np.unique(labels):
            root = int(np.flatnonzero(labels == comp)[0])
            order, pred = breadth_first_order(tree, root, directed=False, return_predecessors=True)
            flips = np.where(np.einsum("ij,ij->i", normals[order[1:]], normals[pred[order[1:]]]) < 0, -1.0, 1.0)
            for node, parent, f in zip(order[1:], pred[order[1:]], flips):
                sign[node] = sign[parent] * f
        return sign, labels

    # ------------------------------------------------------------------------------------------------------------------
    # grasps

    def _seeds(self, surface: Surface) -> np.ndarray:
        p: AntipodalParams = self.params
        smooth = np.flatnonzero(surface.curvature <= p.max_curvature)
        pool = smooth if len(smooth) >= min(p.num_samples, len(surface.points)) // 2 and len(smooth) else \
            np.arange(len(surface.points))
        return pool[farthest_point_sampling(surface.points[pool], p.num_samples)]

    def _closing_axes(self, surface: Surface, seeds: np.ndarray, shape: _Shape,
                      gap0: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Closing axis (pointing to the seed's side), window centre and pair flag per seed.

        Every seed gets the axis of its best antipodal partner, or its own normal when it has none (one-sided). On an
        elongated part every other seed also gets the axis across the part (normal x long axis: in the seed's tangent
        plane, across the first principal axis), centred on the seed: the one axis a face seen head-on offers.
        """
        p: AntipodalParams = self.params
        pts, nrm = surface.points, surface.normals
        ps, ns = pts[seeds], nrm[seeds]
        diff = ps[:, None, :] - pts[None, :, :]  # p - q
        dist = np.linalg.norm(diff, axis=2)
        line = diff / np.maximum(dist, 1e-12)[:, :, None]
        cos_p = np.einsum("sc,smc->sm", ns, line)
        cos_q = -np.einsum("mc,smc->sm", nrm, line)
        cone = math.cos(math.radians(p.friction_cone_deg))
        ok = (dist > p.voxel_size) & (dist <= gap0 - 2 * p.collision_margin) & (cos_p >= cone) & (cos_q >= cone)
        quality = np.where(ok, np.minimum(cos_p, cos_q), -np.inf)
        best = np.argmax(quality, axis=1)
        paired = np.isfinite(quality[np.arange(len(seeds)), best])
        axes = np.where(paired[:, None], line[np.arange(len(seeds)), best], ns)
        centre_pair = 0.5 * (ps + pts[best])
        centre_one = ps - ns * (gap0 / 2 - p.collision_margin)
        centres = np.where(paired[:, None], centre_pair, centre_one)
        keep = paired | p.allow_one_sided
        axes, centres, paired = _unit(axes[keep]), centres[keep], paired[keep]
        if p.allow_one_sided and shape.elongation >= 0.3:
            sub, nsub = ps[::2], ns[::2]
            cross = np.cross(nsub, shape.axes[:, 0])  # in the tangent plane, across the long axis
            good = np.linalg.norm(cross, axis=1) >= 0.3
            axes = np.vstack([axes, _unit(cross[good])])
            centres = np.vstack([centres, sub[good]])
            paired = np.concatenate([paired, np.zeros(int(good.sum()), dtype=bool)])
        return axes, centres, paired

    def _frames(self, axes: np.ndarray, mean_normal: np.ndarray) -> np.ndarray:
        """(S, J, 3, 3) frames [x, y, z]: x the closing axis, z approach directions around it."""
        p: AntipodalParams = self.params
        prefer = np.asarray(p.approach_direction, dtype=np.float64)
        prefer /= np.linalg.norm(prefer)
        refs = [prefer, -mean_normal, np.array([1.0, 0, 0]), np.array([0, 1.0, 0])]
        e1 = np.zeros_like(axes)
        todo = np.ones(len(axes), dtype=bool)
        for ref in refs:
            proj = ref[None, :] - (axes @ ref)[:, None] * axes
            good = todo & (np.linalg.norm(proj, axis=1) > 0.2)
            e1[good] = _unit(proj[good])
            todo &= ~good
        e2 = np.cross(axes, e1)
        phi = 2 * np.pi * np.arange(p.num_approaches) / p.num_approaches
        z = np.cos(phi)[None, :, None] * e1[:, None, :] + np.sin(phi)[None, :, None] * e2[:, None, :]
        x = np.broadcast_to(axes[:, None, :], z.shape)
        y = np.cross(z, x)
        return np.stack([x, y, z], axis=-1)

    def _sphere(self, points: np.ndarray, geometry: GripperGeometry) -> np.ndarray | None:
        """The centre of the sphere the part's surface fits within ``sphere_tolerance`` x its radius, when the sphere
        fits between the fingers and the points cover at least a cap of it; else None."""
        p: AntipodalParams = self.params
        if p.sphere_tolerance <= 0 or len(points) < 20:
            return None
        centre, radius, residual = fit_sphere(points)
        if not (0.005 < radius < 0.5 * geometry.max_width) or residual > p.sphere_tolerance * radius:
            return None
        spread = np.linalg.norm(points - points.mean(axis=0), axis=1).max()
        return centre if spread > 0.5 * radius else None

    def _balance_point(self, part: np.ndarray, body_points: np.ndarray | None,
                       motion: np.ndarray | None) -> np.ndarray | None:
        """The point ``balance_blend`` of the way from the part's centre to the part point nearest the body's
        centroid, when the predicted motion lifts the body by more than ``lift_height`` (None otherwise: a hinged or
        pushed part hangs on its joint, not in the fingers)."""
        p: AntipodalParams = self.params
        if body_points is None or motion is None or p.lift_height <= 0:
            return None
        body = check_cloud("body_points", body_points)
        centroid = np.median(body, axis=0)
        rise = (np.einsum("nij,j->ni", motion[:, :3, :3], centroid) + motion[:, :3, 3])[:, 2] - centroid[2]
        if rise.max() < p.lift_height:
            return None
        nearest = part[int(np.argmin(np.linalg.norm(part - centroid, axis=1)))]
        # halfway: the part's end nearest a heavy head (a hammer's) is where the fingers would meet the head
        centre = _shape(part).centre
        return centre + p.balance_blend * (nearest - centre)

    def _grasps(self, part: np.ndarray, surface: Surface, geometry: GripperGeometry,
                collider: VoxelCollider, balance: np.ndarray | None = None) -> tuple[list[Grasp], dict[str, int]]:
        p: AntipodalParams = self.params
        gap_lo, gap_hi = geometry.gap(geometry.max_width)
        gap0 = gap_hi - gap_lo
        depths = np.array(sorted({min(d, 0.95 * geometry.finger_depth) for d in p.depths}))
        seeds = self._seeds(surface)
        shape = _shape(surface.points)
        axes, centres, paired = self._closing_axes(surface, seeds, shape, gap0)
        stats = {"seeds": len(seeds), "paired_seeds": int(paired.sum()), "sampled": 0, "fitting": 0, "checked": 0,
                 "collided": 0, "too_wide_refined": 0, "duplicates": 0}
        if len(axes) == 0:
            return [], stats
        frames = self._frames(axes, surface.mean_normal)
        # the part-centre term pulls toward the balance point of a lifted body instead of the part's own centre; a
        # round part (a ball) seen from one side has its visible box centre ~r/2 toward the camera: its sphere's
        # centre is where the closing line must pass, or the fingers squeeze it out
        scored_shape = shape if balance is None else replace(shape, centre=np.asarray(balance, dtype=np.float64))
        sphere = self._sphere(surface.points, geometry)
        if sphere is not None and balance is None:
            scored_shape = replace(shape, centre=sphere)
            stats["sphere_centre"] = sphere.round(4).tolist()
        cands = self._score(surface, scored_shape, frames, centres, depths, geometry, gap0)
        stats["sampled"] = frames.shape[0] * frames.shape[1] * len(depths)
        stats["fitting"] = len(cands.score)

        grasps: list[Grasp] = []
        accepted: list[np.ndarray] = []
        cos_nms = math.cos(math.radians(p.nms_angle_deg))
        batch = 32
        for b0 in range(0, len(cands.score), batch):
            fitted = []  # (candidate index, pose, width) of the batch's candidates that fit on the raw points
            for i in range(b0, min(b0 + batch, len(cands.score))):
                rot, offset = cands.rotation[i], cands.offset[i]
                fit = self._fit_width(part, rot, cands.window_centre[i], offset, cands.hidden[i], geometry, gap0)
                if fit is None:
                    stats["too_wide_refined"] += 1
                    continue
                pose = np.eye(4)
                pose[:3, :3] = rot
                # the part's middle where the fingers' middle is at this opening (it moves when they close unequally)
                pose[:3, 3] = (cands.window_centre[i] + rot[:, 0] * (fit[1] - geometry.gap_centre(fit[0]))
                               + rot[:, 2] * offset)
                fitted.append((i, pose, fit[0]))
            if not fitted:
                continue
            sure = collider.certain_hits(np.array([f[1] for f in fitted]), np.array([f[2] for f in fitted]),
                                         geometry)
            for (i, pose, width), hit in zip(fitted, sure):
                rot = pose[:3, :3]
                if any(np.linalg.norm(pose[:3, 3] - a[:3, 3]) < p.nms_distance and rot[:, 2] @ a[:3, 2] >= cos_nms
                       and abs(rot[:, 0] @ a[:3, 0]) >= cos_nms for a in accepted):
                    stats["duplicates"] += 1
                    continue
                stats["checked"] += 1
                if hit or collider.gripper_collides(pose, width, geometry):
                    stats["collided"] += 1
                    continue
                accepted.append(pose)
                grasps.append(Grasp(pose=pose, width=width, score=float(cands.score[i]), kind="grasp",
                                    source=SOURCE))
                if len(grasps) >= p.max_grasps:
                    return grasps, stats
        return grasps, stats

    def _region(self, local: np.ndarray, geometry: GripperGeometry, gap0: float, pad: float) -> np.ndarray:
        """Points (local coordinates, window-centred x, z relative to the gripper origin) in the closing region."""
        (y0, y1), (z0, z1) = geometry.pad_y, geometry.pad_z
        x, y, z = local[..., 0], local[..., 1], local[..., 2]
        return ((np.abs(x) <= gap0 / 2) & (y >= y0 - pad) & (y <= y1 + pad) & (z >= z0 - pad) & (z <= z1 + pad))

    def _score(self, surface: Surface, shape: _Shape, frames: np.ndarray, centres: np.ndarray, depths: np.ndarray,
               geometry: GripperGeometry, gap0: float) -> _Candidates:
        """Closing regions and scores of every (seed, approach, depth) candidate; keeps those that fit, best first."""
        p: AntipodalParams = self.params
        pts, nrm = surface.points, surface.normals
        num_s, num_j = frames.shape[:2]
        num_m = len(pts)
        cos_cone = math.cos(math.radians(p.friction_cone_deg))
        tol = 0.6 * p.voxel_size  # the contact at each extreme: points within this of it along the closing axis
        prefer = _unit(np.asarray(p.approach_direction, dtype=np.float64))
        mean_normal = surface.mean_normal
        (y0, y1), (z0, z1) = geometry.pad_y, geometry.pad_z
        half_y, mid_y = 0.5 * (y1 - y0), 0.5 * (y1 + y0)
        # contact normals are averaged over smooth points only: edge normals blend two faces
        weighted = (nrm * (surface.curvature <= p.max_curvature)[:, None]).astype(np.float32)
        out: dict[str, list[np.ndarray]] = {k: [] for k in ("rot", "ctr", "offset", "hidden", "terms")}
        pts32 = pts.astype(np.float32)
        wall_sin = math.sin(math.radians(2 * p.unobserved_angle_deg))
        edge = math.radians(p.unobserved_angle_deg)
        chunk = max(1, int(2e6 // max(1, num_j * num_m)))
        for s0 in range(0, num_s, chunk):
            fr = frames[s0:s0 + chunk].reshape(-1, 3, 3)  # (A, 3, 3), A = seeds x approaches
            ctr = np.repeat(centres[s0:s0 + chunk], num_j, axis=0)  # (A, 3)
            local = (pts32[None, :, :] - ctr[:, None, :].astype(np.float32)) @ fr.astype(np.float32)  # (A, M, 3)
            across = (np.abs(local[..., 0]) <= gap0 / 2) & (local[..., 1] >= y0) & (local[..., 1] <= y1)
            across &= np.abs(local[..., 2]) <= 2 * (z1 - z0)  # the slab any depth's closing region lies in
            # gather each candidate's slab points into a padded (A, L) table: the rest can never be between the fingers
            per_row = across.sum(axis=1)
            width_l = int(per_row.max()) if len(per_row) else 0
            if width_l == 0:
                continue
            rows, cols = np.nonzero(across)
            pos = np.arange(len(rows)) - np.repeat(np.cumsum(per_row) - per_row, per_row)
            idx = np.zeros((len(fr), width_l), dtype=np.int64)
            valid = np.zeros((len(fr), width_l), dtype=bool)
            idx[rows, pos], valid[rows, pos] = cols, True
            g = np.take_along_axis(local, idx[..., None], axis=1)  # (A, L, 3)
            lx, ly, lz = g[..., 0], g[..., 1], g[..., 2]
            # depth is measured from the part's front along the approach (the first point the fingertips meet, within
            # a finger length of the contact line): the tips reach d past it...
            front = np.where(valid & (np.abs(lz) <= z1 - z0), lz, np.inf).min(axis=1)
            front = np.where(np.isfinite(front), front, 0.0)
            # ...but never less than min_contact_depth past the contact line, lest the contacts sit at the fingertips
            tips = np.maximum(front[:, None] + depths[None, :], p.min_contact_depth)
            offset = tips - geometry.tip_z  # (A, K): origin = centre + z_axis * offset
            zk = lz[:, None, :] - offset[:, :, None].astype(np.float32)  # (A, K, L) z in the gripper frame
            inside = valid[:, None, :] & (zk >= z0) & (zk <= z1)  # (A, K, L)
            count = inside.sum(axis=2)
            xs = np.broadcast_to(lx[:, None, :], inside.shape)
            xmax = np.where(inside, xs, -np.inf).max(axis=2)
            xmin = np.where(inside, xs, np.inf).min(axis=2)
            extent = np.where(count > 0, xmax - xmin, 0.0)
            # antipodality: the mean outward normal of the points at each extreme against the closing direction
            wg = weighted[idx]  # (A, L, 3)
            at_plus = (inside & (xs >= (xmax - tol)[..., None])).astype(np.float32)  # (A, K, L)
            at_minus = (inside & (xs <= (xmin + tol)[..., None])).astype(np.float32)
            n_plus, n_minus = _unit(at_plus @ wg), _unit(at_minus @ wg)  # (A, K, 3)
            # how deep the contacts sit in the pads (the shallower side counts): half a finger length is full marks
            z_plus = (at_plus * zk).sum(axis=2) / np.maximum(at_plus.sum(axis=2), 1)
            z_minus = (at_minus * zk).sum(axis=2) / np.maximum(at_minus.sum(axis=2), 1)
            contact_depth = np.clip((geometry.tip_z - np.maximum(z_plus, z_minus)) / (0.5 * (z1 - z0)), 0, 1)
            xaxis = fr[:, None, :, 0].astype(np.float32)  # (A, 1, 3)
            cos_plus = np.clip((n_plus * xaxis).sum(axis=2), -1, 1)
            cos_minus = np.clip(-(n_minus * xaxis).sum(axis=2), -1, 1)
            ang_plus, ang_minus = np.arccos(cos_plus), np.arccos(cos_minus)
            q_plus = np.clip((cos_plus - cos_cone) / (1 - cos_cone), 0, 1)  # 1 on the axis, 0 at the cone's edge
            q_minus = np.clip((cos_minus - cos_cone) / (1 - cos_cone), 0, 1)
            both = np.minimum(q_plus, q_minus)
            antipodal = np.where(both > 0, 0.5 + 0.5 * both, 0.0)
            if p.allow_one_sided:  # the far side may be unobserved rather than opposed
                edge_plus = np.abs(ang_plus - np.pi / 2) <= edge
                edge_minus = np.abs(ang_minus - np.pi / 2) <= edge
                # a side wall (normals across the closing axis) seen along most of the extent, like the front of a
                # bar, means the part ends where the view does: a flat face ending at an edge
                side_normal = np.abs((nrm[idx] * fr[:, None, :, 0]).sum(axis=2)) <= wall_sin  # (A, L)
                side = inside & side_normal[:, None, :]
                side_span = np.where(side, xs, -np.inf).max(axis=2) - np.where(side, xs, np.inf).min(axis=2)
                walled = side_span >= p.one_sided_wall_fraction * extent
                # otherwise the far side is a convex surface seen up to its limb (a can, a round bar): its hidden
                # rest is extrapolated as a circle through the contacts, extent x tan^2(angle / 2) past the limb
                far_minus = (q_plus > 0) & (q_minus == 0) & (ang_minus <= np.pi / 2 + edge)
                far_plus = (q_minus > 0) & (q_plus == 0) & (ang_plus <= np.pi / 2 + edge)
                circle_minus = np.tan(np.minimum(ang_minus, np.pi / 2) / 2) ** 2
                circle_plus = np.tan(np.minimum(ang_plus, np.pi / 2) / 2) ** 2
                hidden_minus = np.where(far_minus & ~(edge_minus & walled), extent * circle_minus, 0.0)
                hidden_plus = np.where(far_plus & ~(edge_plus & walled), extent * circle_plus, 0.0)
                # the whole part is no larger than ~its largest observed extent: a sphere seen from one side shows its
                # full diameter, so a sparse view must not extrapolate a hidden half on top of it
                room = np.maximum(1.25 * shape.max_extent - extent, 0.0)
                scale = np.minimum(1.0, room / np.maximum(hidden_minus + hidden_plus, 1e-9))
                hidden_minus, hidden_plus = hidden_minus * scale, hidden_plus * scale
                head_on = edge_plus & edge_minus & walled  # a face seen head-on: both contacts edge-on
                one = (np.where(far_minus, 0.5 + 0.5 * q_plus, 0.0) + np.where(far_plus, 0.5 + 0.5 * q_minus, 0.0)
                       + np.where(head_on, 0.5, 0.0))
                share = (hidden_minus + hidden_plus) / np.maximum(extent + hidden_minus + hidden_plus, 1e-9)
                certainty = 1 - 0.5 * share
                antipodal = np.where(both > 0, antipodal, p.one_sided_weight * one * certainty)
            else:
                hidden_minus = hidden_plus = np.zeros_like(extent)
            fits = (count > 0) & (extent + hidden_minus + hidden_plus + 2 * p.collision_margin <= gap0)
            ymean = (inside.astype(np.float32) @ ly[..., None])[..., 0] / np.maximum(count, 1)
            centring = np.clip(1 - np.abs(ymean - mid_y) / half_y, 0, 1)
            z_axis = fr[:, :, 2]
            approach = 0.5 * (1 + z_axis @ prefer)
            visible = 0.5 * (1 - z_axis @ mean_normal)
            mid = 0.5 * np.where(fits, xmin - hidden_minus + xmax + hidden_plus, 0.0)
            grasp_centre = ctr[:, None, :] + mid[..., None] * fr[:, None, :, 0]  # on the contact line, mid-contacts
            part_centre = np.clip(1 - np.linalg.norm(grasp_centre - shape.centre, axis=2) / shape.radius, 0, 1)
            cross = 1 - shape.elongation * np.maximum(np.abs(fr[:, :, 0] @ shape.axes[:, 0]),
                                                      np.abs(fr[:, :, 2] @ shape.axes[:, 0]))
            keep = fits & (antipodal > 0)
            a_idx, k_idx = np.nonzero(keep)
            out["rot"].append(fr[a_idx])
            out["ctr"].append(ctr[a_idx])
            out["offset"].append(offset[a_idx, k_idx])
            out["hidden"].append(np.stack([hidden_minus[a_idx, k_idx], hidden_plus[a_idx, k_idx]], axis=1))
            out["terms"].append(np.stack([antipodal[a_idx, k_idx], centring[a_idx, k_idx],
                                          count[a_idx, k_idx].astype(np.float64), approach[a_idx],
                                          visible[a_idx], part_centre[a_idx, k_idx], cross[a_idx],
                                          contact_depth[a_idx, k_idx]], axis=1))
        if not out["rot"] or sum(len(r) for r in out["rot"]) == 0:
            return _Candidates(np.zeros((0, 3, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros((0, 2)), np.zeros(0),
                               np.zeros((0, 8)))
        terms = np.concatenate(out["terms"])
        pad_area = (y1 - y0) * (z1 - z0)
        terms[:, 2] = np.minimum(1.0, terms[:, 2] / max(1.0, 0.5 * pad_area / p.voxel_size**2))
        weights = np.array([p.weight_centring, p.weight_points, p.weight_approach, p.weight_visible_side,
                            p.weight_part_centre, p.weight_across, p.weight_contact_depth])
        score = terms[:, 0] * (terms[:, 1:] @ (weights / weights.sum()))
        order = np.argsort(-score, kind="stable")
        return _Candidates(np.concatenate(out["rot"])[order], np.concatenate(out["ctr"])[order],
                           np.concatenate(out["offset"])[order], np.concatenate(out["hidden"])[order], score[order],
                           terms[order])

    def _fit_width(self, part: np.ndarray, rot: np.ndarray, window_centre: np.ndarray, offset: float,
                   hidden: np.ndarray, geometry: GripperGeometry, gap0: float) -> tuple[float, float] | None:
        """Opening and recentring offset from the raw part points; None if they do not fit between the fingers.

        The closing region is grown by a collision voxel's half diagonal across the pads, so that every point whose
        voxel cube could reach a finger is accounted for in the opening; ``hidden`` (-x, +x) widens it by the
        extrapolated unseen extent.
        """
        p: AntipodalParams = self.params
        local = (part - window_centre) @ rot
        local[:, 2] -= offset
        inside = self._region(local, geometry, gap0, 0.5 * math.sqrt(3) * p.collision_voxel_size)
        if not inside.any():
            return None
        lo, hi = float(local[inside, 0].min() - hidden[0]), float(local[inside, 0].max() + hidden[1])
        if hi - lo + 2 * p.collision_margin > gap0:
            return None
        width = hi - lo + 2 * p.collision_margin + (geometry.max_width - gap0)
        return min(width, geometry.max_width), 0.5 * (lo + hi)

    # ------------------------------------------------------------------------------------------------------------------
    # contacts

    def _contact(self, surface: Surface, direction: np.ndarray, collider: VoxelCollider,
                 geometry: GripperGeometry, diag: dict[str, Any]) -> Grasp:
        p: AntipodalParams = self.params
        u = direction / np.linalg.norm(direction)
        pose, n_face, proud = contact_frame(surface.points, surface.normals, u, face_angle_deg=p.push_face_angle_deg,
                                            slab=max(3 * p.voxel_size, 0.005),
                                            footprint=max(abs(geometry.pad_y[0]), abs(geometry.pad_y[1])))
        check = pose.copy()  # the closed fingertips just short of the face: clear of its own voxels, not of the scene
        check[:3, 3] -= u * (p.collision_margin + proud)
        diag["contact_face_points"] = n_face
        if collider.gripper_collides(check, 0.0, geometry):
            raise PlanningError(
                f"the push contact at {np.round(pose[:3, 3], 3).tolist()} (approach {np.round(u, 3).tolist()}) "
                f"collides with the scene: the closed fingers or the palm do not fit in front of the pushed face")
        return Grasp(pose=pose, width=0.0, score=float(n_face / len(surface.points)), kind="contact", source=SOURCE)

    def _centre_grasps(self, part: np.ndarray, geometry: GripperGeometry, collider: VoxelCollider) -> list[Grasp]:
        """Grasps of a compact part along the preferred approach through its robust centre, the fingers closing
        across it at 8 headings; for parts seen by too few points for antipodal pairs (a ball, a block from afar).
        Collision-checked like every candidate; narrower openings first."""
        p: AntipodalParams = self.params
        a = _unit(np.asarray(p.approach_direction, dtype=np.float64))
        lo, hi = np.percentile(part, 2, axis=0), np.percentile(part, 98, axis=0)
        centre = 0.5 * (lo + hi)
        along = part @ a
        reach = 0.3 * float(np.percentile(along, 98) - np.percentile(along, 2))
        helper = np.array([1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        e1 = _unit(np.cross(a, helper))
        e2 = np.cross(a, e1)
        out: list[tuple[float, Grasp]] = []
        for angle in np.arange(8) * np.pi / 8:
            x = np.cos(angle) * e1 + np.sin(angle) * e2
            s_ = (part - centre) @ x
            width = float(np.percentile(s_, 98) - np.percentile(s_, 2)) + 2 * p.collision_margin
            if width > geometry.max_width:
                continue
            pose = np.eye(4)
            pose[:3, :3] = np.column_stack([x, np.cross(a, x), a])
            pose[:3, 3] = centre + reach * a - geometry.gap_centre(width) * x
            if collider.gripper_collides(pose, width, geometry):
                continue
            out.append((width, Grasp(pose=pose, width=width, score=0.1, kind="grasp", source=f"{SOURCE}/centre")))
        return [g for _, g in sorted(out, key=lambda t: t[0])]

    def _fallback_direction(self, surface: Surface, summary: MotionSummary | None) -> np.ndarray:
        """Push direction of a part too flat or wide to grasp: its motion if it moves, else into its main face."""
        p: AntipodalParams = self.params
        if summary is not None and summary.direction is not None and summary.travel >= p.push_min_travel:
            return summary.direction
        pts = surface.points - surface.points.mean(axis=0)
        axis = np.linalg.eigh(pts.T @ pts)[1][:, 0]
        return -axis if axis @ surface.normals.sum(axis=0) >= 0 else axis

    @staticmethod
    def _thickness(points: np.ndarray) -> float:
        """Robust extent (2nd-98th percentile) of ``points`` along their thinnest principal axis."""
        centred = points - points.mean(axis=0)
        axis = np.linalg.eigh(centred.T @ centred)[1][:, 0]
        s = centred @ axis
        return float(np.percentile(s, 98) - np.percentile(s, 2))
