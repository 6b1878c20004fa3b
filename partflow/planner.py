"""The planner: runs the roles in the paper's order and returns a plan with its evidence.

segment -> generate -> track -> lift (scene flow) -> fit (per-frame SE(3)) -> grasp (P_0) -> P_n = T_n P_{n-1}
"""

from __future__ import annotations

import dataclasses
import inspect
import time
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.ndimage import binary_erosion

from partflow.errors import InputError, PartLeftFrameError, PlanningError, PluginError, UnreachableError
from partflow.geometry.camera import depth_edges, depth_to_points
from partflow.geometry.reprojection import MIN_POINTS as REPROJECTION_MIN_POINTS
from partflow.geometry.reprojection import fit_rigid_2d
from partflow.geometry.rigid import RigidFitOptions, fit_rigid, rotation_angle_deg
from partflow.geometry.scene_flow import LiftOptions, lift_tracks
from partflow.geometry.trajectory import accumulate, apply_motion, carry_point
from partflow.guard import running
from partflow.interfaces import Embodiment, GraspDetector, GripperModel, Segmenter, Tracker, VideoGenerator
from partflow.params import check_fields, count, fraction, nonnegative, positive, ranged, seed_field
from partflow.reach import Reach
from partflow.robots import RobotPlacement
from partflow.types import Grasp, Observation, PartMask, Plan, PlanEvidence, ReachResult, RGBDVideo, RigidFit, Tracks


@dataclass
class PlannerOptions:
    """The ``[planner]`` section of a config."""

    num_queries: int = count(300, minimum=3, hi=100_000)
    """Query pixels sampled on the tracked part region of frame 0."""
    query_edge_margin_px: int = nonnegative(2, hi=1000)
    """Queries are kept this far from the region's boundary and from depth edges (their depth is unreliable)."""
    drop_depth_edges: bool = True
    edge_threshold_m: float = positive(0.02)
    inlier_threshold_m: float = positive(0.01)
    rotation_evidence_m: float = nonnegative(0.001)
    """A fitted rotation must lower the inlier RMSE by this much over a pure translation to be kept (see
    :class:`~partflow.geometry.rigid.RigidFitOptions`); 0 keeps every fitted rotation."""
    rotation_evidence_fraction: float = fraction(0.4)
    """...and by this fraction of the translation-only RMSE (see :class:`~partflow.geometry.rigid.RigidFitOptions`)."""
    fit_reference: Literal["previous", "first"] = "previous"
    """'previous': fit T_n on frame n-1 -> n (the paper); 'first': fit frame 0 -> n and derive T_n (less drift)."""
    min_plan_frames: int = count(4)
    """When the part can no longer be followed (too few tracks survive), the plan is cut at the last frame it could
    be followed to, provided that is at least this many frames; otherwise planning fails with a named error."""
    min_points: int = count(12, minimum=3)
    """A frame-pair fit on fewer surviving points makes the plan unreliable."""
    min_inlier_fraction: float = ranged(0.5, lo=0, lo_open=True, hi=1)
    max_rmse_m: float = positive(0.01)
    """A fit whose inlier RMSE exceeds this makes the plan unreliable."""
    lost_tracks: Literal["mask-centroid", "cut"] = "mask-centroid"
    """What the fit does from the frame on which too few tracks survive (a part that spins, turns edge-on or is
    lifted fast): 'mask-centroid' follows the translation of the video's own part mask (median of its lifted depth)
    when the video carries masks, and cuts otherwise; 'cut' ends the plan at the last followable frame."""
    reach_budget_s: float = positive(4.0)
    """Time allowed for checking candidate grasps against the embodiment's reach before giving up."""
    reach_accept_fraction: float = ranged(1.0, lo=0, lo_open=True, hi=1)
    """The first candidate grasp whose trajectory the embodiment reaches over at least this fraction of its waypoints
    is taken (1: only a wholly reachable one stops the search). Below 1, a part whose motion ends beyond reach (a
    door opened past the arm's range) costs one candidate's check instead of the whole budget; the plan stops at its
    last reachable waypoint and the closed loop replans from there."""
    skip_near_twins: bool = False
    """Skip a candidate grasp within 1 cm and 10 deg of one already checked (a detector ranks clusters of near twins,
    whose reach is the same): fewer IK checks when the best-ranked cluster is out of reach."""
    grasp_pose_first: bool = False
    """Check that the arm reaches each candidate's grasp pose itself (IK from its own starts) before looking for a
    pre-grasp stand-off: a grasp the arm cannot reach costs one IK solve instead of one per stand-off tried. The
    branch the plan follows is unchanged (it still starts from the pre-grasp); a grasp reached only by a warm start
    from its pre-grasp, not from the IK's own starts, is then rejected."""
    max_step_rotation_deg: float = nonnegative(30.0, hi=180)
    """A fitted rotation above this between two frames is not carried by the gripper (a ball spinning in the hidden
    fingers of the expert's video): the trajectory then carries the grasp point along the part, orientation fixed."""
    grasp_candidates: int = count(80)
    """With an embodiment, the first of this many ranked grasp poses (variants included, see :meth:`Embodiment.grasp_variants`)
    whose whole trajectory is reachable is used."""
    scene_cloud_stride: int = count(2)
    """Pixel stride of the scene cloud handed to the grasp detector for collision checks."""
    border_margin_px: float = nonnegative(3.0)
    """A track lost within this distance of the image border counts as having left the frame."""
    motion_from: Literal["scene-flow", "optical-flow"] = "scene-flow"
    """'scene-flow' (the method): each frame's tracks lifted through that frame's depth and a rigid fit in 3D;
    'optical-flow' (the paper's "w/o scene flow" ablation, as AVDC plans): the points lifted from frame 0's depth only
    and each frame's motion fitted to reproject them onto its 2D tracks."""
    seed: int = seed_field()

    def __post_init__(self) -> None:
        check_fields(self)  # the ranges declared above; each message names its key


def sample_queries(region: np.ndarray, depth: np.ndarray, count: int, margin_px: int, edge_threshold_m: float,
                   seed: int = 0) -> np.ndarray:
    """Up to ``count`` (M, 2) float32 pixel xy inside ``region`` with valid depth, away from the region's boundary and
    from depth edges where enough pixels allow it (depth at silhouettes is unreliable), drawn without replacement."""
    valid = region & np.isfinite(depth) & (depth > 0)
    keep = valid & ~depth_edges(depth, edge_threshold_m)
    if margin_px > 0:
        eroded = binary_erosion(region, iterations=margin_px) & keep
        if eroded.sum() >= max(3, count // 4):
            keep = eroded
    if keep.sum() < 3:
        keep = valid
    ys, xs = np.nonzero(keep)
    if len(xs) < 3:
        raise PlanningError(f"the part region has only {len(xs)} pixels with valid depth; cannot track it")
    if len(xs) > count:
        pick = np.sort(np.random.default_rng(seed).choice(len(xs), count, replace=False))
        xs, ys = xs[pick], ys[pick]
    return np.stack([xs, ys], axis=1).astype(np.float32)


def segmenter_view(observation: Observation, segmenter: Segmenter) -> Observation:
    """What a segmenter is handed: the observation itself for an oracle, else a copy without the simulator's
    ground-truth segmentation (a learned segmenter must find the part from the image and the sentence alone)."""
    if segmenter.oracle or observation.segmentation is None:
        return observation
    return dataclasses.replace(observation, segmentation=None)


def _centre_frame(part_points: np.ndarray) -> np.ndarray:
    """Without a grasp detector the trajectory is the part's own frame: its centre, world-aligned axes."""
    pose = np.eye(4)
    pose[:3, 3] = np.median(part_points, axis=0)
    return pose


@contextmanager
def _timed(timings: dict[str, float], stage: str):
    start = time.perf_counter()
    try:
        yield
    finally:
        timings[stage] = timings.get(stage, 0.0) + time.perf_counter() - start


class Planner:
    """Turns one observation + task sentence into a :class:`~partflow.types.Plan`.

    The grasp detector and the embodiment are optional: without them the trajectory is the part's own frame (its
    centre, world-aligned axes), which is what a planner without a robot can honestly say. ``gripper`` is the finger
    model grasps are detected with when there is no embodiment (planning from files: a part-motion + grasp plan in the
    canonical gripper frame); None (the default) detects no grasp without an embodiment.
    """

    def __init__(self, segmenter: Segmenter, video_generator: VideoGenerator, tracker: Tracker,
                 grasp_detector: GraspDetector | None = None, embodiment: Embodiment | None = None,
                 options: PlannerOptions | None = None, gripper: GripperModel | None = None) -> None:
        self.segmenter = segmenter
        self.video_generator = video_generator
        self.tracker = tracker
        self.grasp_detector = grasp_detector
        self.embodiment = embodiment
        self.options = options or PlannerOptions()
        self.gripper = gripper

    # ------------------------------------------------------------------------------------------------------------------
    def plan(self, observation: Observation, task: str, *, placement: RobotPlacement | None = None,
             grasp_rank_offset: int = 0) -> Plan:
        """Plan ``task`` from ``observation``. ``placement`` says where the embodiment stands (its base pose and
        workspace; default: kinematics in the world frame); ``grasp_rank_offset`` skips that many of the detector's
        best grasps (the closed loop raises it after a grasp failed in execution, so a replan tries the next one)."""
        if not isinstance(observation, Observation):
            raise InputError(f"plan() needs an Observation, got {type(observation).__name__}")
        if not task or not task.strip():
            raise InputError("plan() needs a task sentence")
        opts = self.options
        timings: dict[str, float] = {}
        warnings: list[str] = []
        notes: list[str] = []

        with _timed(timings, "segment"):
            with running(self.segmenter):
                mask = self.segmenter.segment(segmenter_view(observation, self.segmenter), task)
            if mask.mask.shape != observation.shape:
                raise InputError(f"segmenter returned a {mask.mask.shape} mask for a {observation.shape} image")
        with _timed(timings, "generate"):
            with running(self.video_generator):
                video = self.video_generator.generate(observation, task, mask)
            if video.rgb.shape[1:3] != observation.shape:
                raise InputError(f"video generator returned {video.rgb.shape[1:3]} frames for a {observation.shape} image")
        with _timed(timings, "track"):
            queries = sample_queries(mask.tracked, video.depth[0], opts.num_queries, opts.query_edge_margin_px,
                                     opts.edge_threshold_m, opts.seed)
            with running(self.tracker):
                tracks = self.tracker.track(video, queries, mask)
            if tracks.num_frames != video.num_frames or tracks.num_points != len(queries):
                raise PluginError(f"{self.tracker.label} returned {tracks.num_frames}x{tracks.num_points} tracks for "
                                    f"{video.num_frames} frames x {len(queries)} queries")
        with _timed(timings, "lift"):
            flow = lift_tracks(tracks, video, LiftOptions(opts.drop_depth_edges, opts.edge_threshold_m))
        with _timed(timings, "fit"):
            fits, steps = (self._fit_motion_2d(flow.points[0], flow.valid[0], tracks, video, warnings)
                           if opts.motion_from == "optical-flow"
                           else self._fit_motion(flow.points, flow.valid, tracks, video, warnings, notes))
            part_poses = accumulate(steps)
        carry_rotation = all(rotation_angle_deg(t) <= opts.max_step_rotation_deg for t in steps)
        with _timed(timings, "grasp"):
            part_points = depth_to_points(observation.depth, observation.intrinsics, observation.world_from_camera,
                                          mask.mask)
            if len(part_points) == 0:
                raise PlanningError("the part mask covers no pixel with valid depth")
            grasps = self._grasp_candidates(observation, mask, part_points, part_poses)
            if grasps and grasp_rank_offset:
                k = int(grasp_rank_offset) % len(grasps)
                grasps = grasps[k:] + grasps[:k]
            variants = self.embodiment.grasp_variants if self.embodiment is not None else (lambda g: [g.pose])
            candidates = ([(g, pose) for g in grasps for pose in variants(g)] if grasps
                          else [(None, _centre_frame(part_points))])
        follow = apply_motion if carry_rotation else carry_point
        grasp, initial = candidates[0]
        trajectory = follow(initial, steps)
        reach = None
        if self.embodiment is not None:
            with _timed(timings, "ik"):
                grasp, trajectory, reach = self._best_reachable(candidates, steps, follow, Reach(self.embodiment,
                                                                                                 placement))
            grasp = self._preshaped(grasp)
            n = reach.reachable_waypoints
            if not reach.complete and reach.pregrasp_joints is not None and n > opts.min_plan_frames:
                # the arm follows the part part of the way: the plan stops at its last reachable waypoint (the closed
                # loop replans from there), and says so
                notes.append(f"waypoints {n}-{len(trajectory) - 1} of the best of {reach.candidates_tried} grasps "
                             f"leave the embodiment's reach ({reach.failure}); the plan stops at waypoint {n - 1}")
                trajectory, part_poses, steps = trajectory[:n], part_poses[:n], steps[:n - 1]
                reach = dataclasses.replace(reach, joints=reach.joints[:n], failure="")
            elif not reach.complete:
                warnings.append(f"the trajectory of each of the {reach.candidates_tried} best grasps leaves the "
                                f"embodiment's reach ({reach.failure})")
        if not carry_rotation:
            notes.append(f"the part turns more than {opts.max_step_rotation_deg:.0f} deg between two frames: the "
                         "grasp point is carried along its motion, the orientation held")
        evidence = PlanEvidence(
            mask_area_px=mask.area, tracked_region_px=int(mask.tracked.sum()), queries=len(queries),
            visible_per_frame=[int(v) for v in tracks.visible.sum(axis=1)], lifted_per_frame=flow.valid_counts,
            fit_points_per_frame=[f.num_points for f in fits], fit_inliers_per_frame=[f.num_inliers for f in fits],
            fit_rmse_mm_per_frame=[round(1000 * f.rmse, 3) for f in fits], video_source=video.source,
            video_oracle=video.oracle, tracker_source=tracks.source, carries_rotation=carry_rotation,
            frames_planned=len(steps), notes=notes, video_info=dict(video.info), tracker_info=dict(tracks.info))
        return Plan(task=task, part_poses=part_poses, trajectory=trajectory, grasp=grasp, fits=fits, mask=mask,
                    video=video, tracks=tracks, scene_flow=flow, evidence=evidence, reach=reach, timings=timings,
                    reliable=not warnings, warnings=warnings)

    def _best_reachable(self, candidates: list[tuple[Grasp | None, np.ndarray]], steps: list[np.ndarray], follow,
                        reach: Reach) -> tuple[Grasp | None, np.ndarray, ReachResult]:
        """The best-ranked candidate whose whole trajectory the embodiment reaches; if none does, the one that gets
        furthest (for the record). Checks stop after ``reach_budget_s`` once one candidate was checked."""
        opts = self.options
        tried: list[tuple[Grasp | None, np.ndarray, ReachResult]] = []
        deadline = time.perf_counter() + opts.reach_budget_s
        for grasp, initial in candidates[: opts.grasp_candidates]:
            if tried and time.perf_counter() > deadline:
                break
            if opts.skip_near_twins and any(_near(initial, t[1][0]) for t in tried):
                continue  # a near twin of a grasp already checked: its reach is the same (detectors rank clusters)
            trajectory = follow(initial, steps)
            result = self._check_reach(trajectory, reach)
            if grasp is not None and not np.allclose(grasp.pose, initial):  # a symmetric variant was chosen
                grasp = grasp.moved_to(initial)
            tried.append((grasp, trajectory, result))
            if result.complete or (result.pregrasp_joints is not None
                                   and result.reachable_waypoints >= opts.reach_accept_fraction * len(trajectory)):
                break
        grasp, trajectory, result = max(tried, key=lambda t: (t[2].pregrasp_joints is not None,
                                                              t[2].reachable_waypoints))
        return grasp, trajectory, dataclasses.replace(result, candidates_tried=len(tried))

    def _preshaped(self, grasp: Grasp | None) -> Grasp | None:
        """``grasp`` with the embodiment's preshape for it (closing grasps only; None leaves it without)."""
        if grasp is None or not grasp.closes or self.embodiment is None:
            return grasp
        with running(self.embodiment):
            shape = self.embodiment.preshape(grasp)
        if shape is None:
            return grasp
        try:
            return Grasp(grasp.pose, grasp.width, grasp.score, grasp.kind, grasp.source, shape)
        except InputError as exc:
            raise PluginError(f"{self.embodiment.label}: preshape() returned a bad hand configuration ({exc})") from exc

    # ------------------------------------------------------------------------------------------------------------------
    def _fit_motion(self, points: np.ndarray, valid: np.ndarray, tracks: Tracks, video: RGBDVideo,
                    warnings: list[str], notes: list[str]) -> tuple[list[RigidFit], list[np.ndarray]]:
        opts = self.options
        rigid = RigidFitOptions(inlier_threshold_m=opts.inlier_threshold_m, seed=opts.seed,
                                rotation_evidence_m=opts.rotation_evidence_m,
                                rotation_evidence_fraction=opts.rotation_evidence_fraction)
        fits: list[RigidFit] = []
        steps: list[np.ndarray] = []
        previous_disp = np.eye(4)
        centroids: np.ndarray | None = None  # lifted only once tracks are lost (most plans never need them)
        lost_from: int | None = None
        for n in range(1, len(points)):
            ref = n - 1 if opts.fit_reference == "previous" else 0
            both = valid[ref] & valid[n]
            count = int(both.sum())
            if (lost_from is not None or count < 3) and opts.lost_tracks == "mask-centroid" and centroids is None:
                centroids = self._mask_centroids(video)
            if (lost_from is not None or count < 3) and centroids is not None \
                    and np.isfinite(centroids[n - 1:n + 1]).all():
                # the tracks are lost, the video's part mask is not: follow its translation for the rest of the plan
                if lost_from is None:
                    lost_from = n
                    notes.append(f"frames {n}-{len(points) - 1}: too few tracks survive ({count}); the plan follows "
                                 "the translation of the video's part mask (mask centroid) from there")
                step = np.eye(4)
                step[:3, 3] = centroids[n] - centroids[n - 1]
                fits.append(RigidFit(step, count, count, 0.0))
                steps.append(step)
                continue
            if lost_from is not None:
                break  # the mask left the image or lost its depth too
            if count < 3:
                if n - 1 < opts.min_plan_frames:
                    self._raise_lost(n, count, tracks, video)
                warnings.append(f"frame {n}: the part can no longer be followed ({count} points survive); the plan "
                                f"stops at frame {n - 1} of {len(points) - 1}")
                break
            fit = fit_rigid(points[ref][both], points[n][both], rigid)
            if opts.fit_reference == "first":
                step = fit.transform @ np.linalg.inv(previous_disp)
                previous_disp = fit.transform
                fit = RigidFit(step, fit.num_points, fit.num_inliers, fit.rmse)
            fits.append(fit)
            steps.append(fit.transform)
            if count < opts.min_points:
                warnings.append(f"frame {n}: the fit rests on {count} points (< min_points={opts.min_points})")
            if fit.num_inliers < opts.min_inlier_fraction * count:
                warnings.append(f"frame {n}: only {fit.num_inliers}/{count} points agree with the fitted motion")
            if fit.rmse > opts.max_rmse_m:
                warnings.append(f"frame {n}: fit residual {1000 * fit.rmse:.1f} mm > {1000 * opts.max_rmse_m:.1f} mm")
        return fits, steps

    def _fit_motion_2d(self, points0: np.ndarray, valid0: np.ndarray, tracks: Tracks, video: RGBDVideo,
                       warnings: list[str]) -> tuple[list[RigidFit], list[np.ndarray]]:
        """``motion_from = "optical-flow"`` (the paper's "w/o scene flow" ablation): the part's points lifted from
        frame 0's depth only, and each frame's motion from 0 the rigid transform that reprojects them onto that frame's
        2D tracks (:func:`~partflow.geometry.reprojection.fit_rigid_2d`); no future depth is read."""
        opts = self.options
        fits: list[RigidFit] = []
        steps: list[np.ndarray] = []
        previous = np.eye(4)
        for n in range(1, tracks.num_frames):
            both = valid0 & tracks.visible[n]
            count = int(both.sum())
            if count < REPROJECTION_MIN_POINTS:
                if n - 1 < opts.min_plan_frames:
                    self._raise_lost(n, count, tracks, video)
                warnings.append(f"frame {n}: the part can no longer be followed ({count} tracks survive); the plan "
                                f"stops at frame {n - 1} of {tracks.num_frames - 1}")
                break
            fit = fit_rigid_2d(points0[both], tracks.points[n][both], video.intrinsics, video.world_from_camera,
                               initial=previous)
            step = fit.transform @ np.linalg.inv(previous)
            previous = fit.transform
            fits.append(RigidFit(step, fit.num_points, fit.num_inliers, fit.rmse))
            steps.append(step)
            if count < opts.min_points:
                warnings.append(f"frame {n}: the fit rests on {count} points (< min_points={opts.min_points})")
            if fit.num_inliers < opts.min_inlier_fraction * count:
                warnings.append(f"frame {n}: only {fit.num_inliers}/{count} tracks agree with the fitted motion")
        return fits, steps

    def _mask_centroids(self, video: RGBDVideo) -> np.ndarray | None:
        """(N+1, 3) median world point of the video's part mask per frame (NaN where the mask has no valid depth), or
        None when the video carries no masks."""
        if video.masks is None:
            return None
        out = np.full((video.num_frames, 3), np.nan)
        for i in range(video.num_frames):
            pts = depth_to_points(video.depth[i], video.intrinsics, video.world_from_camera, video.masks[i])
            if len(pts) >= 3:
                out[i] = np.median(pts, axis=0)
        return out

    def _check_reach(self, trajectory: np.ndarray, reach: Reach) -> ReachResult:
        """IK for the pre-grasp and every waypoint's flange pose, each warm-started from the one before; the first
        unreachable waypoint ends the check (IK restarts on unreachable poses are the expensive case)."""
        flange = reach.flange_trajectory(trajectory)
        at_grasp = None
        if self.options.grasp_pose_first:
            try:
                at_grasp = reach.solve(flange[0])
            except UnreachableError as exc:
                return ReachResult([None] * len(trajectory), None, 0.0, 1, f"the grasp pose (checked first): {exc}")
        preferred = reach.facts.approach_distance_m
        previous, chosen, error = None, 0.0, ""
        for standoff in (preferred, preferred / 2, preferred / 4, 0.0) if preferred > 0 else (0.0,):
            if standoff == 0.0 and at_grasp is not None:
                previous, chosen = at_grasp, 0.0  # the same cold solve as the check above
                break
            pre = flange[0].copy()  # the pre-grasp comes first: an approach the arm cannot start is no better
            pre[:3, 3] -= standoff * trajectory[0][:3, 2]
            try:
                previous, chosen = reach.solve(pre), standoff  # near the edge of reach: a shorter stand-off
                break
            except UnreachableError as exc:
                error = f"pre-grasp {standoff:.2f} m back: {exc}"
        else:
            return ReachResult([None] * len(trajectory), None, 0.0, 1, error)
        pregrasp = previous
        joints: list[np.ndarray | None] = []
        worst_mm = worst_deg = 0.0
        bound = type(reach.embodiment).waypoint_joint_step_rad
        for n, pose in enumerate(flange):
            try:
                solution = reach.solve(pose, previous)
                jump = float(np.max(np.abs(solution - previous)))
                if bound is not None and n > 0 and jump > bound:
                    raise UnreachableError(f"IK changes branch: a joint moves {jump:.2f} rad from the previous "
                                           f"waypoint (the embodiment allows {bound:.2f})")
            except UnreachableError as exc:
                joints.extend([None] * (len(trajectory) - n))
                error = f"waypoint {n} of {len(trajectory)}: {exc}"
                break
            previous = solution
            joints.append(previous)
            mm, deg = reach.error(pose, previous)
            worst_mm, worst_deg = max(worst_mm, mm), max(worst_deg, deg)
        return ReachResult(joints, pregrasp, chosen, 1, error, worst_mm, worst_deg)

    def _raise_lost(self, n: int, count: int, tracks: Tracks, video: RGBDVideo) -> None:
        h, w = video.depth.shape[1:]
        lost = tracks.visible[n - 1] & ~tracks.visible[n]
        last = tracks.points[n - 1][lost]
        m = self.options.border_margin_px
        near_border = (last[:, 0] < m) | (last[:, 0] > w - 1 - m) | (last[:, 1] < m) | (last[:, 1] > h - 1 - m)
        if lost.any() and near_border.mean() > 0.5:
            raise PartLeftFrameError(f"frame {n}: the part left the image ({int(near_border.sum())} of "
                                     f"{int(lost.sum())} lost tracks were last seen at the border); {count} points remain")
        raise PlanningError(f"frame {n}: only {count} tracked points survive in both frames (need >= 3): "
                            f"{int(tracks.visible[n].sum())} of {tracks.num_points} tracks are still visible")

    def _grasp_candidates(self, observation: Observation, mask: PartMask, part_points: np.ndarray,
                          part_poses: np.ndarray) -> list[Grasp] | None:
        """Ranked grasps from the detector (None without a detector, or without an embodiment and a ``gripper``)."""
        gripper = self.embodiment.gripper_model() if self.embodiment is not None else self.gripper
        if self.grasp_detector is None or gripper is None:
            return None
        scene_points = depth_to_points(observation.depth, observation.intrinsics, observation.world_from_camera,
                                       stride=self.options.scene_cloud_stride)
        extra = {}
        accepts = inspect.signature(self.grasp_detector.detect).parameters
        if "body_points" in accepts and mask.track_mask is not None and (mask.track_mask & ~mask.mask).any():
            extra["body_points"] = depth_to_points(observation.depth, observation.intrinsics,
                                                   observation.world_from_camera, mask.tracked)
        with running(self.grasp_detector):
            grasps = self.grasp_detector.detect(part_points, scene_points, gripper, part_poses,
                                                viewpoint=observation.world_from_camera[:3, 3], **extra)
        if not grasps:
            raise PlanningError("the grasp detector returned no grasp")
        return grasps


NEAR_GRASP_M = 0.01
NEAR_GRASP_DEG = 10.0
"""Two candidate grasp poses closer than this in position and in each axis count as one for the reach check."""


def _near(pose: np.ndarray, other: np.ndarray) -> bool:
    """Whether two 4x4 gripper poses are near twins (see ``NEAR_GRASP_M``)."""
    if np.linalg.norm(pose[:3, 3] - other[:3, 3]) > NEAR_GRASP_M:
        return False
    cos = np.clip(np.sum(pose[:3, :3] * other[:3, :3], axis=0), -1.0, 1.0)
    return bool(np.all(np.rad2deg(np.arccos(cos)) <= NEAR_GRASP_DEG))
