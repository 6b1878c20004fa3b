"""The ``registration`` tracker: the part followed by registering its point cloud frame to frame (open3d ICP).

Image texture is what optical flow and photometric alignment follow, and simulator parts (and generated frames) often
have none. The geometry is there instead: the video's depth inside its per-frame part mask (``RGBDVideo.masks``: the
oracle rollout, the retrieval generator and the learned video model all fill it) is the part's point cloud in each
frame, and the part moves rigidly by the planner's contract. So per frame n:

1. the part cloud of frame n is the depth inside ``masks[n]``, lifted to the camera frame, voxel down-sampled (to at
   most ``max_points``), with normals estimated by open3d (radius and correspondence distance raised to the point
   spacing of frame 0's cloud where that is coarse);
2. the source cloud (frame 0's part cloud with ``reference = "first"``, frame n-1's with ``"previous"``) is
   registered onto it by open3d ICP (``registration_generalized_icp`` by default; ``registration_icp`` point-to-plane
   or point-to-point, or coloured ICP, by parameter), from the previous frame's motion carried on (constant velocity)
   and from the translation-only alignment below, the better of the two kept; a coarse stage with a wider
   correspondence distance runs first only where no velocity is known yet or the fine stage matched under half the
   source (a wide distance lets the points hidden since frame 0 pull a flat part along its own plane);
3. the rotation guard: the frame is also aligned with the rotation held at the previous frame's (a centroid shift,
   refined by an ICP that solves for the translation alone). ICP's rotation is kept only where it lowers the inlier
   RMSE by more than ``rotation_margin_m`` (see :class:`~partflow_registration.params.RegistrationParams` for how the
   RMSE is measured); thin and round parts fit about as well turned as not, and plain ICP turns them;
4. a frame whose registration matches less than ``fitness_threshold`` of the source points, or whose mask holds fewer
   than ``min_points`` valid depth pixels, is lost: every query is invisible from there on (the planner cuts its plan
   at the last good frame).

The queries are lifted with frame-0 depth, carried with the accumulated rigid motion and projected into every frame.
A query is visible where it lands inside the image, in front of the camera, on the frame's mask dilated by
``mask_margin_px`` (for queries that started on frame 0's mask; a tracked region larger than the part is carried
along with it) and where the video's depth there agrees with its own within ``occlusion_tolerance_m`` (not hidden).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import open3d as o3d
import open3d.core as o3c

from partflow.errors import ConfigError, InputError, PlanningError
from partflow.geometry.camera import backproject, project, sample_valid_depth, transform_points
from partflow.interfaces import Tracker
from partflow.types import CameraIntrinsics, PartMask, RGBDVideo, Tracks
from partflow_registration.params import RegistrationParams

reg = o3d.pipelines.registration


# ----------------------------------------------------------------------------------------------------------------------
# small helpers


def dilate(mask: np.ndarray, radius: int) -> np.ndarray:
    """Binary dilation of ``mask`` by a (2 radius + 1) square (numpy only)."""
    if radius <= 0:
        return mask.copy()
    h, w = mask.shape
    pad = np.pad(mask, radius)
    out = np.zeros_like(mask)
    for dy in range(2 * radius + 1):
        for dx in range(2 * radius + 1):
            out |= pad[dy:dy + h, dx:dx + w]
    return out


def rotation_angle_deg(r: np.ndarray) -> float:
    """Angle (degrees) of a 3x3 rotation."""
    return float(np.degrees(np.arccos(np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0))))


def part_cloud(rgb: np.ndarray, depth: np.ndarray, mask: np.ndarray,
               intrinsics: CameraIntrinsics) -> tuple[np.ndarray, np.ndarray]:
    """Camera-frame points (M, 3) of the valid depth pixels inside ``mask`` and their colours (M, 3) in [0, 1]."""
    keep = mask & np.isfinite(depth) & (depth > 0)
    ys, xs = np.nonzero(keep)
    pixels = np.stack([xs, ys], axis=1).astype(np.float64)
    points = backproject(pixels, depth[ys, xs].astype(np.float64), intrinsics)
    return points, rgb[ys, xs].astype(np.float64) / 255.0


class _Cloud:
    """A part cloud (down-sampled, with open3d normals) and, built on first use, a nearest-neighbour index."""

    def __init__(self, pcd: o3d.geometry.PointCloud | None, points: np.ndarray | None = None) -> None:
        self.pcd = pcd
        self.points = np.asarray(pcd.points).copy() if points is None else points
        self.normals = np.asarray(pcd.normals).copy() if pcd is not None else np.zeros_like(self.points)
        self._nns: Any = None

    def __len__(self) -> int:
        return len(self.points)

    def nearest_other(self) -> tuple[np.ndarray, np.ndarray]:
        """For each point, the index of and the distance to its nearest other point of the cloud."""
        if len(self.points) < 2:
            return np.zeros(0, dtype=np.int64), np.zeros(0)
        if self._nns is None:
            self._nns = o3c.nns.NearestNeighborSearch(o3c.Tensor(self.points))
            self._nns.knn_index()
        idx, dist2 = self._nns.knn_search(o3c.Tensor(self.points), 2)
        return idx.numpy()[:, 1].astype(np.int64), np.sqrt(dist2.numpy()[:, 1])

    def nearest(self, queries: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Index of the nearest point of this cloud to each query and the distance to it."""
        if self._nns is None:
            self._nns = o3c.nns.NearestNeighborSearch(o3c.Tensor(self.points))
            self._nns.knn_index()
        idx, dist2 = self._nns.knn_search(o3c.Tensor(np.ascontiguousarray(queries, dtype=np.float64)), 1)
        return idx.numpy()[:, 0].astype(np.int64), np.sqrt(dist2.numpy()[:, 0])


@dataclass
class _Alignment:
    transform: np.ndarray
    fitness: float
    rmse: float


# ----------------------------------------------------------------------------------------------------------------------
# the tracker


class RegistrationTracker(Tracker):
    """Point-cloud registration (open3d ICP) of the video's part masks frame by frame, with a rotation guard; see the
    module docstring. The returned :attr:`Tracks.info` holds per-frame diagnostics (``frames``), the frame the part was lost
    at (``lost_at``), the camera-frame poses (``poses_camera``) and the scale used."""

    def __init__(self, params: RegistrationParams | None = None) -> None:
        super().__init__(params or RegistrationParams())
        self._radius = self.params.normal_radius_m
        """Normal radius and correspondence distance of the video being tracked (see :meth:`_set_scale`)."""
        self._dist = self.params.max_correspondence_m

    # ------------------------------------------------------------------------------------------------------------------
    # clouds

    def _downsample(self, points: np.ndarray, colours: np.ndarray) -> o3d.geometry.PointCloud:
        """The cloud voxel down-sampled (``voxel_m``, grown until at most ``max_points`` remain)."""
        p: RegistrationParams = self.params
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
        pcd.colors = o3d.utility.Vector3dVector(colours)
        voxel = p.voxel_m
        while voxel > 0:
            down = pcd.voxel_down_sample(voxel)
            if len(down.points) < p.min_points:
                break
            pcd = down
            if len(down.points) <= p.max_points:
                break
            voxel *= max(1.1, float(np.sqrt(len(down.points) / p.max_points)))  # a surface: count ~ 1 / voxel^2
        return pcd

    def _cloud(self, points: np.ndarray, colours: np.ndarray) -> _Cloud:
        pcd = self._downsample(points, colours)
        pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=self._radius, max_nn=self.params.normal_max_nn))
        pcd.orient_normals_towards_camera_location(np.zeros(3))
        return _Cloud(pcd)

    def _set_scale(self, points: np.ndarray, colours: np.ndarray) -> float:
        """Normal radius and correspondence distance for this video: the parameters, raised to 3 and 2.5 times the
        point spacing of frame 0's (down-sampled) cloud where that is coarser (a small part far from the camera is
        sampled every 5-10 mm); returns the spacing."""
        p: RegistrationParams = self.params
        down = np.asarray(self._downsample(points, colours).points)
        _, dist = _Cloud(None, down).nearest_other()
        spacing = float(np.median(dist)) if len(dist) else 0.0
        self._radius = max(p.normal_radius_m, 3.0 * spacing)
        self._dist = max(p.max_correspondence_m, 2.5 * spacing)
        return spacing

    # ------------------------------------------------------------------------------------------------------------------
    # alignment of one frame

    def _icp(self, source: _Cloud, target: _Cloud, init: np.ndarray, coarse: bool = True) -> np.ndarray:
        """open3d ICP, coarse (``coarse_factor`` x the correspondence distance; unless ``coarse`` is False) then fine."""
        p: RegistrationParams = self.params
        criteria = reg.ICPConvergenceCriteria(relative_fitness=1e-7, relative_rmse=1e-7, max_iteration=p.iterations)
        dists = [self._dist * p.coarse_factor] if p.coarse_factor > 1 and coarse else []
        dists.append(self._dist)
        t = np.asarray(init, dtype=np.float64)
        for d in dists:
            try:
                if p.use_colour:
                    res = reg.registration_colored_icp(
                        source.pcd, target.pcd, d, t,
                        reg.TransformationEstimationForColoredICP(lambda_geometric=p.colour_lambda_geometric), criteria)
                elif p.method == "point-to-plane":
                    res = reg.registration_icp(source.pcd, target.pcd, d, t, reg.TransformationEstimationPointToPlane(),
                                               criteria)
                elif p.method == "point-to-point":
                    res = reg.registration_icp(source.pcd, target.pcd, d, t, reg.TransformationEstimationPointToPoint(),
                                               criteria)
                else:
                    res = reg.registration_generalized_icp(source.pcd, target.pcd, d, t,
                                                           reg.TransformationEstimationForGeneralizedICP(), criteria)
            except RuntimeError:  # open3d refuses clouds without enough correspondences: keep the estimate
                continue
            if len(res.correspondence_set) >= 3:
                t = np.asarray(res.transformation).copy()
        return t

    @staticmethod
    def _residuals(source: _Cloud, target: _Cloud, transform: np.ndarray, dist: float) -> np.ndarray:
        """Point-to-plane residual (target normals) of every source point under ``transform``; ``inf`` where the
        nearest target point is farther than ``dist`` (no correspondence)."""
        moved = transform_points(transform, source.points)
        idx, d = target.nearest(moved)
        resid = np.abs(np.einsum("ij,ij->i", target.points[idx] - moved, target.normals[idx]))
        resid[d > dist] = np.inf
        return resid

    def _translation_icp(self, source: _Cloud, target: _Cloud, rotation: np.ndarray,
                         translation: np.ndarray) -> np.ndarray:
        """ICP over the translation alone, ``rotation`` held: point-to-plane residuals plus a light point-to-point
        term that decides the directions the planes leave free (a plate sliding in its own plane)."""
        p: RegistrationParams = self.params
        t = np.eye(4)
        t[:3, :3] = rotation
        t[:3, 3] = translation
        dists = [self._dist * p.coarse_factor] if p.coarse_factor > 1 else []
        dists.append(self._dist)
        w_point = 0.05
        for d in dists:
            for _ in range(p.translation_iterations):
                moved = transform_points(t, source.points)
                idx, dist = target.nearest(moved)
                keep = dist <= d
                if keep.sum() < 3:
                    break
                diff = target.points[idx[keep]] - moved[keep]
                nrm = target.normals[idx[keep]]
                a = nrm.T @ nrm + w_point * len(diff) * np.eye(3)
                b = nrm.T @ np.einsum("ij,ij->i", nrm, diff) + w_point * diff.sum(axis=0)
                step = np.linalg.solve(a, b)
                t[:3, 3] += step
                if np.linalg.norm(step) < 1e-5:
                    break
        return t

    def _evaluate(self, source: _Cloud, target: _Cloud, transform: np.ndarray) -> _Alignment:
        resid = self._residuals(source, target, transform, self._dist)
        ok = np.isfinite(resid)
        rmse = float(np.sqrt(np.mean(resid[ok] ** 2))) if ok.any() else float("inf")
        return _Alignment(transform, float(ok.mean()), rmse)

    @staticmethod
    def _explained(source: _Cloud, target: _Cloud, transform: np.ndarray, dist: float, plane: bool = True) -> np.ndarray:
        """Residual of every target point against the source moved by ``transform``: point-to-plane (its nearest moved
        source point, that point's rotated normal), or the distance to that point; ``inf`` where it is farther than
        ``dist``."""
        moved = transform_points(transform, source.points)
        idx, d = _Cloud(None, moved).nearest(target.points)
        if plane:
            normals = source.normals @ transform[:3, :3].T
            resid = np.abs(np.einsum("ij,ij->i", target.points - moved[idx], normals[idx]))
        else:
            resid = d.copy()
        resid[d > dist] = np.inf
        return resid

    def _compare_rmse(self, source: _Cloud, target: _Cloud, a: np.ndarray, b: np.ndarray,
                      plane: bool = True) -> tuple[float, float]:
        """RMSE of alignments ``a`` and ``b`` on the same points (point-to-plane, or point-to-point with ``plane``
        False): the points of the frame (the target) that either alignment explains, i.e. that lie within the
        correspondence distance of the moved source; a point that only the other explains counts at ``guard_cap_m``,
        and every residual is capped there. Measured on the target, not on the source, so that the source's points
        that turned out of view (a face of a box that turned away from frame 0) do not count against the alignment
        that turned them away; capped, so that the points no alignment explains well (a newly seen face, a mask's
        stray pixels) do not drown the millimetres the rotation is judged on."""
        d = self._dist
        ra, rb = (self._explained(source, target, t, d, plane) for t in (a, b))
        union = np.isfinite(ra) | np.isfinite(rb)
        if not union.any():
            return float("inf"), float("inf")
        cap = min(self.params.guard_cap_m, d)
        return tuple(float(np.sqrt(np.mean(np.minimum(r[union], cap) ** 2))) for r in (ra, rb))

    def _better(self, source: _Cloud, target: _Cloud, a: _Alignment, b: _Alignment) -> _Alignment:
        """The alignment with the lower RMSE (:meth:`_compare_rmse`, point-to-point: unlike point-to-plane it sees a
        flat part slid in its own plane)."""
        rmse_a, rmse_b = self._compare_rmse(source, target, a.transform, b.transform, plane=False)
        return a if rmse_a <= rmse_b else b

    def _align(self, source: _Cloud, target: _Cloud, init: np.ndarray, held_rotation: np.ndarray,
               predicted: bool) -> dict[str, Any]:
        """One frame: ICP from ``init`` and from the translation-only alignment (rotation ``held_rotation``), the better
        of the two, then the rotation guard. The coarse ICP stage runs from ``init`` only where ``init`` is no velocity
        prediction (``predicted`` False) or the fine stage from it matches less than half of the source: with a wide
        correspondence distance the source points that have no counterpart (hidden since frame 0) pull a flat part
        along its own plane, where nothing pulls it back."""
        p: RegistrationParams = self.params
        starts = {"centroid": target.points.mean(axis=0) - held_rotation @ source.points.mean(axis=0),
                  "predicted": init[:3, 3] + (init[:3, :3] - held_rotation) @ source.points.mean(axis=0)}
        held = [self._evaluate(source, target, self._translation_icp(source, target, held_rotation, t0))
                for t0 in starts.values()]
        fixed = self._better(source, target, *held)
        full = [self._evaluate(source, target, self._icp(source, target, start, False))
                for start in (init, fixed.transform)]
        if p.coarse_factor > 1 and (not predicted or full[0].fitness < 0.5):
            full[0] = self._better(source, target, full[0],
                                   self._evaluate(source, target, self._icp(source, target, init, True)))
        best = self._better(source, target, *full)
        rmse_full, rmse_fixed = self._compare_rmse(source, target, best.transform, fixed.transform)
        keep = not p.rotation_guard or rmse_full < rmse_fixed - p.rotation_margin_m
        chosen = best if keep else fixed
        return {"transform": chosen.transform, "fitness": chosen.fitness, "rmse_m": chosen.rmse,
                "rotation_kept": bool(keep), "rmse_rotation_m": rmse_full, "rmse_translation_m": rmse_fixed,
                "icp_turn_deg": rotation_angle_deg(held_rotation.T @ best.transform[:3, :3])}

    # ------------------------------------------------------------------------------------------------------------------
    # the role

    def track(self, video: RGBDVideo, queries: np.ndarray, mask: PartMask) -> Tracks:
        p: RegistrationParams = self.params
        t_start = time.perf_counter()
        if video.masks is None:
            raise ConfigError(
                f"the registration tracker needs a video with per-frame part masks (RGBDVideo.masks); the video from "
                f"'{video.source}' has none. Use a video generator that predicts the part's mask (oracle-rollout, "
                "retrieval, the video model), or a tracker that follows image texture (rgbd-rigid, lucas-kanade).")
        queries = np.asarray(queries, dtype=np.float64)
        if queries.ndim != 2 or queries.shape[1] != 2 or len(queries) == 0:
            raise InputError(f"queries must be (M, 2) pixel xy with M >= 1, got shape {queries.shape}")
        k = video.intrinsics
        if not video.masks[0].any():
            raise PlanningError(f"the registration tracker found an empty part mask in frame 0 of the video from "
                                f"'{video.source}': there is no part to register")
        points0, colours0 = part_cloud(video.rgb[0], video.depth[0], video.masks[0], k)
        if len(points0) < p.min_points:
            raise PlanningError(f"the part mask of frame 0 holds {len(points0)} pixels with valid depth (need "
                                f"{p.min_points}): no point cloud to register (is the part's depth missing?)")
        spacing = self._set_scale(points0, colours0)
        clouds: list[_Cloud] = [self._cloud(points0, colours0)]
        poses = [np.eye(4)]  # camera-frame displacement from frame 0: X_n = poses[n] @ X_0
        frames: list[dict[str, Any]] = [{"points": len(clouds[0]), "fitness": 1.0}]
        lost_at = None
        for n in range(1, video.num_frames):
            t_frame = time.perf_counter()
            pts, cols = part_cloud(video.rgb[n], video.depth[n], video.masks[n], k)
            if len(pts) < p.min_points:
                frames.append({"points": len(pts), "lost": f"mask holds {len(pts)} valid depth pixels"})
                lost_at = n
                break
            target = self._cloud(pts, cols)
            clouds.append(target)
            prev = poses[-1]
            predicted = len(poses) > 1 and p.predict == "constant-velocity"
            velocity = prev @ np.linalg.inv(poses[-2]) if predicted else np.eye(4)
            if p.reference == "first":
                out = self._align(clouds[0], target, velocity @ prev, prev[:3, :3], predicted)
                pose = out["transform"]
            else:
                out = self._align(clouds[n - 1], target, velocity, np.eye(3), predicted)
                pose = out["transform"] @ prev
            out["points"] = len(target)
            out["seconds"] = time.perf_counter() - t_frame
            frames.append({key: v for key, v in out.items() if key != "transform"})
            if out["fitness"] < p.fitness_threshold:
                frames[-1]["lost"] = f"fitness {out['fitness']:.2f} < {p.fitness_threshold}"
                lost_at = n
                break
            poses.append(pose)
        while len(poses) < video.num_frames:  # lost: hold the last pose (the points there are invisible anyway)
            poses.append(poses[-1])
        tracks = self._carry(video, queries, np.stack(poses), lost_at)
        tracks.info = {"frames": frames, "lost_at": lost_at, "poses_camera": np.stack(poses), "spacing_m": spacing,
                       "normal_radius_m": self._radius, "max_correspondence_m": self._dist,
                       "seconds": time.perf_counter() - t_start}
        return tracks

    def _carry(self, video: RGBDVideo, queries: np.ndarray, poses: np.ndarray, lost_at: int | None) -> Tracks:
        """Queries lifted with frame-0 depth, carried with ``poses``, projected; visibility as the module says."""
        p: RegistrationParams = self.params
        k = video.intrinsics
        h, w = video.depth.shape[1:]
        d0 = sample_valid_depth(video.depth[0], queries)
        ok0 = np.isfinite(d0)
        lifted = np.zeros((len(queries), 3))
        lifted[ok0] = backproject(queries[ok0], d0[ok0], k)
        dilated = [dilate(m, p.mask_margin_px) for m in video.masks]
        qi = np.clip(np.rint(queries).astype(np.int64), 0, [w - 1, h - 1])
        on_part = ok0 & dilated[0][qi[:, 1], qi[:, 0]]
        out = np.zeros((video.num_frames, len(queries), 2), dtype=np.float32)
        visible = np.zeros((video.num_frames, len(queries)), dtype=bool)
        for n in range(video.num_frames):
            px, z = project(transform_points(poses[n], lifted), k)
            inside = ok0 & (z > 1e-6) & np.all(np.isfinite(px), axis=1)
            inside &= (px[:, 0] >= -0.5) & (px[:, 0] <= w - 0.5) & (px[:, 1] >= -0.5) & (px[:, 1] <= h - 0.5)
            out[n] = np.where(inside[:, None], px, queries).astype(np.float32)
            if lost_at is not None and n >= lost_at:
                continue
            pix = np.where(inside[:, None], px, -1.0)
            depth = sample_valid_depth(video.depth[n], pix)
            vis = inside & np.isfinite(depth) & (np.abs(depth - z) < p.occlusion_tolerance_m)
            cell = np.clip(np.rint(np.where(inside[:, None], px, 0.0)), 0, [w - 1, h - 1]).astype(np.int64)
            on_mask = dilated[n][cell[:, 1], cell[:, 0]]
            vis &= ~on_part | on_mask
            visible[n] = vis
        method = "coloured ICP" if p.use_colour else f"{p.method} ICP"
        return Tracks(points=out, visible=visible, source=f"registration (open3d {method})")
