"""The ``retrieval`` video generator: a recorded demonstration moved onto the current part (a baseline for learned
generators).

Among the clips of a dataset recorded by ``partflow record`` (:mod:`partflow.dataset`), those of the same task (the
``task`` sentence against the clip's ``sentence`` attribute, or its task name) and the same camera
(``observation.camera``) are candidates; the one whose frame-0 part centroid (3D, world frame, from its mask and depth)
lies nearest to the current part's centroid (``mask.mask`` and ``observation.depth``) is taken, a yaw difference
between the surfaces the two parts are mounted on costing ``yaw_weight_m`` per radian. Its part is then moved onto
the current part by a rigid transform A (:mod:`partflow_registration.align`): a yaw about the vertical through the
demo's frame-0 centroid (the yaw between the vertical faces behind the two parts, a cabinet front turned with its
cabinet; none for a part standing on the table, unless a goal turns the demo's travel toward it) and the translation
between the two frame-0 centroids, so the demo's part motion T_k becomes A T_k A^-1. For each demo frame k, the demo's
part points as recorded in frame k (mask + depth -> world; they carry the demo's own part motion relative to its
frame 0) moved by A are splatted into a copy of the current observation with a z-buffer (colour from the demo's RGB),
replacing rgb and depth where they land (see :class:`~partflow_registration.params.RetrievalParams` ``composite``),
and the frame's mask is the covered pixels. With ``appearance = "current"`` the current part's own frame-0 points are
splatted instead, carried by the demo's recorded part motion (A T_k T_0^-1 A^-1), so a part of another size keeps
its own shape. Frame 0 of the output is the current observation with the given mask.

A goal (given, or, for a part on the table that the demo carries to something, found by registering the demo's
target into the current scene: :mod:`partflow_registration.scene_goal`) bends the motion: a demo that turns about one
fixed axis (a door) by scaling its angle, any other by a straight shift growing with the path travelled.

What it cannot do: the current part's frame-0 pixels stay where they were (a ghost of the part at its start, outside
the masks: what lies behind it was never seen); the hinge of a door stands where the demo's stood relative to its
handle (a wider door keeps the demo's radius); occluders that differ between the demo and the current scene are
ignored.
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from partflow.dataset import list_clips, numeric_dataset, read_clip, read_clip_header
from partflow.errors import ConfigError, DatasetError, InputError
from partflow.geometry.camera import depth_to_points, project
from partflow.interfaces import VideoGenerator
from partflow.types import CameraIntrinsics, Observation, PartMask, RGBDVideo
from partflow_registration.align import (
    Hinge,
    YawAlignment,
    hinge_bend,
    hinge_of,
    hinge_scale,
    hinge_turns,
    is_horizontal,
    moved_hinge,
    normal_yaw,
    support_normal,
    support_yaw,
    travel_yaw,
    wrap,
)
from partflow_registration.hinge_edge import edge_distance, scene_hinge
from partflow_registration.params import RetrievalParams
from partflow_registration.scene_goal import SceneView, scene_goal, support_height


def _norm(text: str) -> str:
    return " ".join(str(text).lower().split())


@dataclass
class _Entry:
    path: Path
    task: str
    sentence: str
    camera: str
    mtime: float
    centroid: np.ndarray | None = None
    """World centroid of the frame-0 part (None until computed; NaN where the mask holds no valid depth)."""
    yaw: float | None = None
    """Yaw of the surface the frame-0 part is mounted on (:func:`~partflow_registration.align.support_yaw`; None
    when there is none or until computed)."""


def part_centroid(depth: np.ndarray, mask: np.ndarray, intrinsics: CameraIntrinsics,
                  world_from_camera: np.ndarray) -> np.ndarray:
    """World-frame centroid of the valid depth pixels inside ``mask`` (NaN when there are none)."""
    points = depth_to_points(depth, intrinsics, world_from_camera, mask=mask)
    return points.mean(axis=0) if len(points) else np.full(3, np.nan)


def clip_centroids(clip: Any, frames: Sequence[int] | None = None) -> np.ndarray:
    """(len(frames), 3) world part centroids of a recorded clip's ``frames`` (all by default): the centroid of each
    frame's valid depth inside its mask; where the part is hidden (the handle of a door swung open, seen from the
    front), frame 0's centroid carried by the clip's recorded part motion (``part_poses``: T_k T_0^-1) when it has
    one, else NaN."""
    frames = list(range(clip.num_frames)) if frames is None else list(frames)
    cents = np.stack([part_centroid(clip.depth[j], clip.masks[j], clip.intrinsics, clip.world_from_camera)
                      for j in frames])
    hidden = ~np.all(np.isfinite(cents), axis=1)
    if not hidden.any() or clip.part_poses is None:
        return cents
    start = part_centroid(clip.depth[0], clip.masks[0], clip.intrinsics, clip.world_from_camera)
    if np.all(np.isfinite(start)):
        poses = np.asarray(clip.part_poses, dtype=np.float64)[np.asarray(frames)[hidden]]
        cents[hidden] = (poses @ np.linalg.inv(clip.part_poses[0]) @ np.append(start, 1.0))[:, :3]
    return cents


def splat(points: np.ndarray, colours: np.ndarray, rgb: np.ndarray, depth: np.ndarray, intrinsics: CameraIntrinsics,
          world_from_camera: np.ndarray, composite: str = "always", fill_holes: bool = True) -> np.ndarray:
    """Z-buffer splat of world ``points`` (M, 3) with ``colours`` (M, 3) uint8 into ``rgb``/``depth`` (in place): the
    nearest point per pixel; ``composite = "nearer"`` writes only where it is nearer than the depth already there.
    Returns the covered pixels (H, W bool)."""
    h, w = depth.shape
    covered = np.zeros((h, w), dtype=bool)
    if len(points) == 0:
        return covered
    px, z = project(points, intrinsics, world_from_camera)
    ok = np.all(np.isfinite(px), axis=1) & (z > 1e-6)
    xi = np.rint(np.where(ok, px[:, 0], -1)).astype(np.int64)
    yi = np.rint(np.where(ok, px[:, 1], -1)).astype(np.int64)
    ok &= (xi >= 0) & (xi < w) & (yi >= 0) & (yi < h)
    lin, z, col = yi[ok] * w + xi[ok], z[ok], colours[ok]
    order = np.lexsort((z, lin))  # by pixel, nearest first
    first = np.ones(len(order), dtype=bool)
    first[1:] = lin[order][1:] != lin[order][:-1]
    sel = order[first]
    zbuf = np.full(h * w, np.inf)
    cbuf = np.zeros((h * w, 3))
    zbuf[lin[sel]] = z[sel]
    cbuf[lin[sel]] = col[sel]
    zbuf, cbuf = zbuf.reshape(h, w), cbuf.reshape(h, w, 3)
    if fill_holes:  # one pass: a pixel with >= 5 of its 8 neighbours covered takes their mean (no growth at edges)
        hit = np.isfinite(zbuf)
        pz = np.pad(np.where(hit, zbuf, 0.0), 1)
        pc = np.pad(cbuf * hit[..., None], ((1, 1), (1, 1), (0, 0)))
        ph = np.pad(hit, 1).astype(np.int64)
        count = np.zeros((h, w), dtype=np.int64)
        zsum = np.zeros((h, w))
        csum = np.zeros((h, w, 3))
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                if dy == dx == 0:
                    continue
                sl = (slice(1 + dy, 1 + dy + h), slice(1 + dx, 1 + dx + w))
                count += ph[sl]
                zsum += pz[sl]
                csum += pc[sl]
        fill = ~hit & (count >= 5)
        zbuf[fill] = zsum[fill] / count[fill]
        cbuf[fill] = csum[fill] / count[fill][:, None]
    covered = np.isfinite(zbuf)
    if composite == "nearer":
        existing = np.where(np.isfinite(depth) & (depth > 0), depth, np.inf)
        covered &= zbuf < existing
    depth[covered] = zbuf[covered].astype(np.float32)
    rgb[covered] = np.clip(np.rint(cbuf[covered]), 0, 255).astype(np.uint8)
    return covered


class RetrievalGenerator(VideoGenerator):
    """The nearest recorded demonstration of the task and camera, its part moved onto the current one (see the module
    docstring). The returned :attr:`RGBDVideo.info` says which demo it used (``demo``), the ``offset`` and the ``frames``
    taken, and with a goal the ``goal_correction``."""

    hybrid = True  # it reads recorded demonstrations at inference: results label it HYBRID

    def __init__(self, params: RetrievalParams | None = None) -> None:
        if params is None:
            raise ConfigError("the retrieval video generator needs its parameters: at least `data`, the folder of "
                              "demonstrations recorded by `partflow record`")
        super().__init__(params)
        self._index: dict[Path, _Entry] = {}

    # ------------------------------------------------------------------------------------------------------------------
    # the dataset

    def _root(self) -> Path:
        root = Path(self.params.data).expanduser()
        if not root.is_dir():
            raise DatasetError(f"retrieval: dataset folder {root} does not exist; record demonstrations into it with "
                               f"`partflow record --suite SUITE --out {root}` or point video_generator.data at one")
        return root

    def _entries(self, root: Path) -> list[_Entry]:
        """The clips under ``root`` with their attributes (read once per file and modification time, checked as
        :func:`~partflow.dataset.read_clip` checks them)."""
        out = []
        for path in list_clips(root):
            mtime = path.stat().st_mtime
            entry = self._index.get(path)
            if entry is None or entry.mtime != mtime:
                attrs = read_clip_header(path)
                entry = _Entry(path, attrs["task"], attrs["sentence"], attrs["camera"], mtime)
                self._index[path] = entry
            out.append(entry)
        return out

    def _centroid(self, entry: _Entry) -> np.ndarray:
        if entry.centroid is None:
            import h5py

            k = read_clip_header(entry.path)["intrinsics"]
            where = str(entry.path)
            try:
                with h5py.File(entry.path, "r") as f:     # frame 0 only; numbers only (no object or opaque types)
                    depth = np.asarray(numeric_dataset(f, where, "depth")[0], dtype=np.float32)
                    mask = np.asarray(numeric_dataset(f, where, "masks")[0], dtype=bool)
                    wfc = np.asarray(numeric_dataset(f, where, "world_from_camera")[()], dtype=np.float64)
            except (OSError, KeyError, ValueError, IndexError) as exc:
                raise DatasetError(f"{entry.path}: cannot read frame 0 of the clip ({type(exc).__name__}: {exc})") from exc
            entry.centroid = part_centroid(depth, mask, k, wfc)
            entry.yaw = support_yaw(depth, mask, k, wfc)
        return entry.centroid

    @staticmethod
    def _describe(entries: list[_Entry]) -> str:
        cams: dict[tuple[str, str], set[str]] = {}
        for e in entries:
            cams.setdefault((e.sentence, e.task), set()).add(e.camera)
        return "; ".join(f"'{s}' ({t}) from {', '.join(sorted(c))}" for (s, t), c in sorted(cams.items()))

    def _candidates(self, root: Path, task: str, camera: str) -> list[_Entry]:
        entries = self._entries(root)
        if not entries:
            raise DatasetError(f"retrieval: {root} holds no recorded clip (<task>/<camera>/seed_*.h5); record some with "
                               f"`partflow record --suite SUITE --out {root}`")
        want = _norm(task)
        same_task = [e for e in entries if want in (_norm(e.sentence), _norm(e.task))]
        found = [e for e in same_task if e.camera == camera]
        if not found:
            if same_task:
                cams = sorted({e.camera for e in same_task})
                raise DatasetError(f"retrieval: no recorded clip of task '{task}' from camera '{camera or '(unnamed)'}' "
                                   f"in {root}; that task was recorded from {', '.join(cams)}. The dataset holds: "
                                   f"{self._describe(entries)}")
            raise DatasetError(f"retrieval: no recorded clip of task '{task}' in {root}. The dataset holds: "
                               f"{self._describe(entries)}")
        return found

    @staticmethod
    def _goal_correction(cents: np.ndarray, clip: Any, goal: np.ndarray) -> np.ndarray:
        """(n + 1, 3) extra shift per output frame that takes the moved demo's last centroid (``cents``: the moved
        demo's centroids of the output frames) onto ``goal``."""
        picks = list(range(len(cents)))
        good = np.all(np.isfinite(cents), axis=1)
        if not good[0] or not good[-1]:
            raise DatasetError(f"retrieval: the demo {clip.path} shows its part without valid depth in its first or "
                               "last frame, so its motion cannot be bent onto a goal")
        cents = cents[good]
        path = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(cents, axis=0), axis=1))])
        travelled = np.interp(np.arange(len(picks)), np.flatnonzero(good), path)
        fraction = travelled / travelled[-1] if travelled[-1] > 1e-6 else np.linspace(0.0, 1.0, len(picks))
        remaining = goal - cents[-1]
        return fraction[:, None] * remaining[None]

    def _choose(self, candidates: list[_Entry], here: np.ndarray, here_yaw: float | None) -> tuple[_Entry, float]:
        """The candidate whose frame-0 part starts nearest (centroid distance plus ``yaw_weight_m`` per radian of
        yaw between the mounting surfaces, where both are known), and its centroid distance."""
        p: RetrievalParams = self.params
        costs, dists = [], []
        for e in candidates:
            d = float(np.linalg.norm(self._centroid(e) - here))
            d = d if np.isfinite(d) else np.inf
            turn = abs(wrap(here_yaw - e.yaw)) if (here_yaw is not None and e.yaw is not None
                                                   and p.align == "yaw") else 0.0
            dists.append(d)
            costs.append(d + p.yaw_weight_m * turn)
        if not np.isfinite(min(dists)):
            raise DatasetError(f"retrieval: none of the {len(candidates)} clips of this task and camera shows its "
                               "part with valid depth in frame 0")
        best = int(np.argmin(costs))
        return candidates[best], dists[best]

    @staticmethod
    def _scene_goal(clip: Any, observation: Observation, mask: np.ndarray, min_fit: float,
                    refine: bool = False) -> tuple[np.ndarray | None, float]:
        """The demo's final part position carried onto its target found again in the current scene, or None when
        the demo's part ends near where it started (it is not carried to anything) or the target fits worse than
        ``min_fit``; and the fit."""
        ends = clip_centroids(clip, [0, clip.num_frames - 1])
        if not np.all(np.isfinite(ends)) or np.linalg.norm((ends[1] - ends[0])[:2]) < 0.05:
            return None, 0.0
        demo = SceneView(clip.depth[0], clip.masks[0], clip.intrinsics, clip.world_from_camera,
                         support_height(clip.depth[0], clip.masks[0], clip.intrinsics, clip.world_from_camera))
        here = SceneView(observation.depth, mask, observation.intrinsics, observation.world_from_camera,
                         support_height(observation.depth, mask, observation.intrinsics, observation.world_from_camera))
        goal, fit = scene_goal(demo, ends[1], here, refine)
        return (goal if fit >= min_fit else None), fit

    def _alignment(self, entry: _Entry, clip: Any, here: np.ndarray, normal: np.ndarray | None,
                   goal: np.ndarray | None) -> tuple[YawAlignment, str]:
        """How the demo moves onto the current part (``here``; ``normal``: its support's, or None), and where its yaw
        came from: 'surface' (both parts mounted on vertical faces), 'goal' (the current part stands on a horizontal
        surface: the demo's travel turned toward the goal) or 'none'."""
        here_yaw = normal_yaw(normal)
        centre = self._centroid(entry)
        if self.params.align == "yaw" and here_yaw is not None and entry.yaw is not None:
            return YawAlignment(wrap(here_yaw - entry.yaw), centre, here), "surface"
        if self.params.align == "yaw" and goal is not None and is_horizontal(normal):
            ends = clip_centroids(clip, [0, clip.num_frames - 1])
            if np.all(np.isfinite(ends)):
                return YawAlignment(travel_yaw(ends[0], ends[1], here, goal), centre, here), "goal"
        return YawAlignment(0.0, centre, here), "none"

    # ------------------------------------------------------------------------------------------------------------------
    # the role

    def generate(self, observation: Observation, task: str, mask: PartMask) -> RGBDVideo:
        return self.retrieve(observation, task, mask)

    def retrieve(self, observation: Observation, task: str, mask: PartMask,
                 exclude: Collection[str | Path] = (), goal: np.ndarray | None = None) -> RGBDVideo:
        """:meth:`generate`, with the clip files in ``exclude`` left out of the candidates (a training clip's own
        file, when a model learns to refine the retrieved demonstration of the other clips).

        ``goal`` (a world point) bends the demo's motion to end there: the part's last centroid is moved onto
        ``goal``, and each frame k is moved by the alignment plus the fraction of the demo's centroid path travelled
        by frame k times the remaining correction (``goal`` minus the aligned demo's last centroid), so the part
        leaves as the demo did and the correction grows as it moves (a demo whose part does not move spreads it evenly
        over the frames). A demo whose part turns about one fixed axis (``hinge_bend``) is bent instead by scaling
        its angle about that axis, so that the part ends nearest ``goal`` on its arc (0.5 to 1.5 times the demo's
        angle). Without ``goal``, ``scene_goal`` may supply one (see the module docstring); ``info`` then holds
        ``scene_fit`` and ``scene_goal``."""
        p: RetrievalParams = self.params
        if mask.mask.shape != observation.shape:
            raise InputError(f"part mask is {mask.mask.shape[1]}x{mask.mask.shape[0]} but the observation is "
                             f"{observation.shape[1]}x{observation.shape[0]}")
        root = self._root()
        candidates = self._left_in(self._candidates(root, task, observation.camera), exclude, root, task,
                                   observation.camera)
        here = part_centroid(observation.depth, mask.mask, observation.intrinsics, observation.world_from_camera)
        if not np.all(np.isfinite(here)):
            raise InputError("retrieval: the part mask holds no pixel with valid depth, so the part's position is "
                             "unknown")
        if goal is not None:
            goal = np.asarray(goal, dtype=np.float64)
            if goal.shape != (3,) or not np.all(np.isfinite(goal)):
                raise InputError(f"retrieval: the goal must be a finite world point (3,), got {goal!r}")
        normal = support_normal(observation.depth, mask.mask, observation.intrinsics, observation.world_from_camera)
        best, distance = self._choose(candidates, here, normal_yaw(normal))
        clip = read_clip(best.path)
        # a goal found from the demo's own target keeps the demo's pose relative to it (a pour from the side it was
        # poured from): no yaw toward it, which would turn the pour but not the demo's offset from the target
        align, yaw_from = self._alignment(best, clip, here, normal, goal)
        scene_fit = None
        if goal is None and p.scene_goal and is_horizontal(normal):
            goal, scene_fit = self._scene_goal(clip, observation, mask.mask, p.min_scene_fit, p.scene_goal_refine)

        demo_n = clip.num_frames - 1
        n = demo_n if p.num_frames is None else p.num_frames
        picks = [int(round(i * demo_n / n)) for i in range(n + 1)]
        shifts = np.zeros((n + 1, 3))
        hinge, scale, hinge_shift = None, 1.0, None
        if clip.part_poses is not None and ((goal is not None and p.hinge_bend) or p.hinge_from_scene):
            hinge = hinge_of(clip.part_poses)
        if hinge is not None:
            demo_hinge, hinge = hinge, moved_hinge(hinge, align)
            if p.hinge_from_scene and normal is not None:
                hinge, hinge_shift = self._hinge_in_scene(demo_hinge, hinge, clip, observation, mask.mask, normal,
                                                          here)
            if goal is not None and p.hinge_bend:
                scale = hinge_scale(hinge, here, goal)
        if goal is not None and not (hinge is not None and p.hinge_bend):
            shifts += self._goal_correction(align.apply(clip_centroids(clip, picks)), clip, goal)

        def bend(points: np.ndarray, i: int, j: int) -> np.ndarray:
            return (hinge_bend(points, hinge, j, scale) if hinge is not None else points) + shifts[i]

        rgb, depth, masks = self._splat_frames(observation, mask, clip, picks, align, bend,
                                               hinge if p.hinge_from_scene else None)
        try:
            rel = best.path.relative_to(root).as_posix()
        except ValueError:
            rel = str(best.path)
        info: dict[str, Any] = {"demo": str(best.path), "distance_m": distance,
                                "offset": (align.here - align.demo_centre).tolist(), "yaw_deg": float(np.degrees(align.yaw)),
                                "yaw_from": yaw_from, "frames": picks, "candidates": len(candidates)}
        if scene_fit is not None:
            info["scene_fit"] = scene_fit
            if goal is not None:
                info["scene_goal"] = goal.tolist()
        if goal is not None:
            info["goal_correction"] = shifts[-1].tolist()
            if hinge is not None:
                info["hinge_scale"] = scale
        if hinge_shift is not None:
            info["hinge_shift_m"] = hinge_shift
        return RGBDVideo(rgb=rgb, depth=depth, intrinsics=observation.intrinsics,
                         world_from_camera=observation.world_from_camera, masks=masks, source=f"retrieval (demo {rel})",
                         oracle=False, info=info)

    @staticmethod
    def _left_in(candidates: list[Any], exclude: Collection[str | Path], root: Path, task: str,
                 camera: str) -> list[Any]:
        """``candidates`` less the clip files in ``exclude``; none left is a named error."""
        if not exclude:
            return candidates
        left_out = {Path(e).resolve() for e in exclude}
        kept = [e for e in candidates if e.path.resolve() not in left_out]
        if not kept:
            raise DatasetError(f"retrieval: no clip of task '{task}' from camera '{camera}' in {root} "
                               f"is left once {len(left_out)} excluded file(s) are set aside")
        return kept

    @staticmethod
    def _hinge_in_scene(demo_hinge: Hinge, hinge: Hinge, clip: Any, observation: Observation, mask: np.ndarray,
                        normal: np.ndarray, here: np.ndarray) -> tuple[Hinge, float]:
        """``hinge`` (the demo's ``demo_hinge`` moved onto the current part) shifted across the current door by the
        difference of the handle-to-edge distances of the two doors (:mod:`partflow_registration.hinge_edge`)."""
        demo_normal = support_normal(clip.depth[0], clip.masks[0], clip.intrinsics, clip.world_from_camera)
        demo_edge = None if demo_normal is None else edge_distance(
            clip.depth[0], clip.masks[0], clip.intrinsics, clip.world_from_camera, demo_normal, demo_hinge.point)
        here_edge = edge_distance(observation.depth, mask, observation.intrinsics, observation.world_from_camera,
                                  normal, hinge.point)
        return scene_hinge(hinge, demo_edge, here_edge, normal, here)

    @staticmethod
    def _carried_region(observation: Observation, region: np.ndarray, clip: Any, align: YawAlignment,
                        hinge: Hinge | None = None, why: str = "appearance = 'current'",
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The demo's part displacements moved by ``align`` (A T_k T_0^-1 A^-1, one 4x4 per demo frame), or with
        ``hinge`` the turns about it by the demo's angles; the frame-0 world points of the observation's ``region``
        (valid depth only) and their colours. ``why`` names the option that needs the demo's part poses."""
        if clip.part_poses is None:
            raise DatasetError(f"retrieval: {why} carries the current frame by the demo's recorded part motion, but "
                               f"{clip.path} holds no part poses; record the demos again or turn {why} off")
        poses = np.asarray(clip.part_poses, dtype=np.float64)
        a = align.matrix
        motions = a @ poses @ np.linalg.inv(poses[0]) @ np.linalg.inv(a) if hinge is None else hinge_turns(hinge)
        keep = region & np.isfinite(observation.depth) & (observation.depth > 0)
        points = depth_to_points(observation.depth, observation.intrinsics, observation.world_from_camera, mask=keep)
        return motions, points, observation.rgb[keep]

    def _splat_frames(self, observation: Observation, mask: PartMask, clip: Any, picks: list[int],
                      align: YawAlignment, bend: Callable[[np.ndarray, int, int], np.ndarray],
                      hinge: Hinge | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The video: frame 0 is the observation; frame i splats the demo's part of its frame ``picks[i]`` (moved by
        ``align``, then by ``bend(points, i, picks[i])``) into the observation, over the carried rest of the tracked
        region with ``carry_tracked``. The masks are the part's covered pixels."""
        p: RetrievalParams = self.params
        n = len(picks) - 1
        h, w = observation.shape
        rgb = np.empty((n + 1, h, w, 3), dtype=np.uint8)
        depth = np.empty((n + 1, h, w), dtype=np.float32)
        masks = np.zeros((n + 1, h, w), dtype=bool)
        rgb[0], depth[0], masks[0] = observation.rgb, observation.depth, mask.mask
        carried = (self._carried_region(observation, mask.mask, clip, align, hinge)
                   if p.appearance == "current" else None)
        body = None
        if p.carry_tracked and mask.track_mask is not None and (mask.track_mask & ~mask.mask).any():
            body = self._carried_region(observation, mask.track_mask & ~mask.mask, clip, align, hinge,
                                        why="carry_tracked")
        for i, j in enumerate(picks[1:], start=1):
            rgb[i], depth[i] = observation.rgb, observation.depth
            if body is not None:
                motion = body[0][j]
                splat(bend(body[1] @ motion[:3, :3].T + motion[:3, 3], i, j), body[2], rgb[i], depth[i],
                      observation.intrinsics, observation.world_from_camera, "always", p.fill_holes)
            if carried is not None:
                motion, here, colours = carried[0][j], carried[1], carried[2]
                points = bend(here @ motion[:3, :3].T + motion[:3, 3], i, j)
            else:
                keep = clip.masks[j] & np.isfinite(clip.depth[j]) & (clip.depth[j] > 0)
                points = bend(align.apply(depth_to_points(clip.depth[j], clip.intrinsics, clip.world_from_camera,
                                                          mask=keep)), i, j)
                colours = clip.rgb[j][keep]  # depth_to_points keeps the same pixels in the same (row-major) order
            masks[i] = splat(points, colours, rgb[i], depth[i], observation.intrinsics, observation.world_from_camera,
                             p.composite, p.fill_holes)
        return rgb, depth, masks
