"""Direct RGB-D alignment of the tracked rigid region, frame by frame, and the query tracks it implies.

The tracked region (:attr:`partflow.types.PartMask.tracked`) moves rigidly by the planner's contract. Instead of
following each query pixel with its own window (Lucas-Kanade, whose windows on a small part are mostly background),
every pixel of the region is lifted to 3D with frame-0 depth and the region's rigid motion in the camera frame is
estimated per frame by Levenberg-Marquardt on three dense residuals, coarse to fine:

* photometric: the grey value where a region point projects in frame n against its grey value in the reference frame
  (frame n-1 by default, where the point was last seen; or frame 0);
* geometric: the depth measured in frame n where the point projects against the point's own depth (the residual of
  Kerl et al.'s dense RGB-D odometry); drift-free, since the model geometry is frame 0's;
* mask: where the video carries per-frame part masks, the blurred mask of frame n against the point's mask value in
  the reference frame (it pulls the part's silhouette onto the mask).

Costs are truncated Huber: an outlier and a point out of view cost the same constant, so that no motion gains by
pushing the region out of the image; a point hidden behind something the depth shows (measured depth well in front of
it) costs between a typical visible point and an outlier, so that a part sliding behind something (a button into its
housing) is not held back by the points it hides. A weak prior keeps each frame's rotation near the previous one where
the images do not decide it (the spin of a ball). Each frame starts from a constant-velocity prediction (and from the
previous pose, when the part may have stopped), improved by an image-shift search (a small part that moved more than
its own size), and, when the aligned frame still disagrees with its reference, from a further start: Lucas-Kanade
tracks of the region's most textured points, lifted with depth and fitted rigidly (a large part that jumped, e.g. a
door swinging on its own before the expert touched it).

The queries are then carried with the fitted motion and projected. A query is visible where it lands in the image and
lifting it as the planner does (its pixel, the depth measured there) lands within a few millimetres of where the motion
carries it: not occluded, not off the part, not on a steep depth slope whose lifted depth would add noise to the fit.
A frame whose alignment matches nothing (score above ``lost_score``) ends the tracks: the part is lost from there on,
and the planner cuts its plan at the last frame it could follow.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from partflow.errors import InputError
from partflow.geometry.camera import sample_valid_depth
from partflow.interfaces import Tracker
from partflow.types import CameraIntrinsics, PartMask, RGBDVideo, Tracks
from partflow_opencv.params import RGBDRigidParams

Intrinsics = tuple[float, float, float, float]
"""fx, fy, cx, cy of one pyramid level."""


# ----------------------------------------------------------------------------------------------------------------------
# SE(3) helpers


def _skew(w: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def se3_exp(xi: np.ndarray) -> np.ndarray:
    """4x4 transform exp(xi) of a twist xi = (v, w), translation part first."""
    v, w = xi[:3], xi[3:]
    theta = float(np.linalg.norm(w))
    k = _skew(w)
    if theta < 1e-6:
        r, vmat = np.eye(3) + k + 0.5 * k @ k, np.eye(3) + 0.5 * k
    else:
        a, b = np.sin(theta) / theta, (1 - np.cos(theta)) / theta**2
        c = (1 - a) / theta**2
        r = np.eye(3) + a * k + b * k @ k
        vmat = np.eye(3) + b * k + c * k @ k
    t = np.eye(4)
    t[:3, :3] = r
    t[:3, 3] = vmat @ v
    return t


def rotvec(r: np.ndarray) -> np.ndarray:
    """Rotation vector (axis times angle, radians) of a 3x3 rotation."""
    theta = float(np.arccos(np.clip((np.trace(r) - 1) / 2, -1.0, 1.0)))
    axis = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    if theta < 1e-6:
        return 0.5 * axis
    if np.pi - theta < 1e-4:  # near a half turn the antisymmetric part vanishes: take the axis from R + I
        col = int(np.argmax(np.diag(r)))
        a = (r[:, col] + np.eye(3)[col]) / np.sqrt(2 * (1 + r[col, col]))
        return a * theta
    return axis * (theta / (2 * np.sin(theta)))


def se3_log(t: np.ndarray) -> np.ndarray:
    """The twist xi with exp(xi) = t."""
    w = rotvec(t[:3, :3])
    theta = float(np.linalg.norm(w))
    k = _skew(w)
    if theta < 1e-4:  # series: 1 - cos(theta) underflows for tiny angles
        vinv = np.eye(3) - 0.5 * k + k @ k / 12.0
    else:
        vinv = np.eye(3) - 0.5 * k + (1 - theta * np.sin(theta) / (2 * (1 - np.cos(theta)))) / theta**2 * k @ k
    return np.concatenate([vinv @ t[:3, 3], w])


def _kabsch(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """Least-squares rigid transforms dst ~ T src of batches (..., M, 3) of correspondences, as (..., 4, 4)."""
    cs, cd = src.mean(axis=-2, keepdims=True), dst.mean(axis=-2, keepdims=True)
    cov = np.swapaxes(src - cs, -1, -2) @ (dst - cd)
    u, _, vt = np.linalg.svd(cov)
    d = np.sign(np.linalg.det(np.swapaxes(vt, -1, -2) @ np.swapaxes(u, -1, -2)))
    fix = np.ones(u.shape[:-2] + (3,))
    fix[..., 2] = d
    r = np.swapaxes(vt, -1, -2) @ (fix[..., :, None] * np.swapaxes(u, -1, -2))
    t = np.zeros(u.shape[:-2] + (4, 4))
    t[..., :3, :3] = r
    t[..., :3, 3] = cd[..., 0, :] - (r @ cs[..., 0, :, None])[..., 0]
    t[..., 3, 3] = 1.0
    return t


def _ransac_rigid(src: np.ndarray, dst: np.ndarray, threshold: float, rng: np.random.Generator,
                  hypotheses: int = 128) -> tuple[np.ndarray, int]:
    """Rigid transform with the largest consensus among ``hypotheses`` minimal samples (vectorised), refitted on its
    inliers twice; returns it and its inlier count."""
    idx = np.stack([rng.choice(len(src), 3, replace=False) for _ in range(hypotheses)])
    cand = _kabsch(src[idx], dst[idx])
    moved = np.einsum("hij,mj->hmi", cand[:, :3, :3], src) + cand[:, None, :3, 3]
    counts = (np.linalg.norm(moved - dst[None], axis=2) < threshold).sum(axis=1)
    best = cand[int(np.argmax(counts))]
    for _ in range(2):
        inl = np.linalg.norm(src @ best[:3, :3].T + best[:3, 3] - dst, axis=1) < threshold
        if inl.sum() < 3:
            break
        best = _kabsch(src[inl], dst[inl])
    inl = np.linalg.norm(src @ best[:3, :3].T + best[:3, 3] - dst, axis=1) < threshold
    return best, int(inl.sum())


# ----------------------------------------------------------------------------------------------------------------------
# images


class _Level:
    """One pyramid level of one frame: grey, depth and optional mask images with their gradients, and intrinsics.

    The images the alignment samples at every iteration are packed in one multi-channel array (one remap per
    iteration): grey, d/dx, d/dy, depth, d/dx, d/dy and, with a mask, the blurred mask, d/dx, d/dy."""

    def __init__(self, grey: np.ndarray, depth: np.ndarray, mask: np.ndarray | None, k: Intrinsics) -> None:
        self.grey, self.depth, self.k = grey, depth, k
        self.h, self.w = grey.shape
        self.mask_raw = mask
        """The part mask at this level (area-averaged, 0..1)."""
        self.mask = None if mask is None else cv2.GaussianBlur(mask, (0, 0), 1.0)
        """The mask blurred further: the residual image, smooth enough to have gradients."""
        channels = [grey, *self._gradients(grey), depth, *self._gradients(depth)]
        if self.mask is not None:
            channels += [self.mask, *self._gradients(self.mask)]
        self.stack = np.ascontiguousarray(np.stack(channels, axis=2))

    @staticmethod
    def _gradients(image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return (cv2.Sobel(image, cv2.CV_32F, 1, 0, ksize=3, scale=1 / 8),
                cv2.Sobel(image, cv2.CV_32F, 0, 1, ksize=3, scale=1 / 8))


def _pyramid(grey: np.ndarray, depth: np.ndarray, mask: np.ndarray | None, k: CameraIntrinsics, levels: int,
             far: float) -> list[_Level]:
    """Levels 0 (full size) .. levels-1, each half the previous one."""
    d = np.where(np.isfinite(depth) & (depth > 0), depth, far).astype(np.float32)
    g = grey.astype(np.float32)
    m = None if mask is None else mask.astype(np.float32)
    fx, fy, cx, cy = k.fx, k.fy, k.cx, k.cy
    out = []
    for level in range(levels):
        if level > 0:
            # depth is subsampled, not blurred: averaging across a silhouette would invent depth between the part and
            # the background, which the robust cost cannot tell from a real surface
            g, d = cv2.pyrDown(g), np.ascontiguousarray(d[::2, ::2])
            m = None if m is None else cv2.pyrDown(m)
            fx, fy, cx, cy = fx / 2, fy / 2, (cx + 0.5) / 2 - 0.5, (cy + 0.5) / 2 - 0.5
        out.append(_Level(g, d, m, (fx, fy, cx, cy)))
    return out


def _sample(image: np.ndarray, u: np.ndarray, v: np.ndarray, nearest: bool = False) -> np.ndarray:
    """Bilinear (or nearest) samples of ``image`` at float pixel coordinates of any shape (border replicated)."""
    shape = np.shape(u)
    mu = np.asarray(u, dtype=np.float32).reshape(1, -1) if np.ndim(u) == 1 else np.asarray(u, dtype=np.float32)
    mv = np.asarray(v, dtype=np.float32).reshape(mu.shape)
    out = cv2.remap(image, mu, mv, cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return out.reshape(shape)


def _project(p: np.ndarray, k: Intrinsics) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    fx, fy, cx, cy = k
    z = np.maximum(p[..., 2], 1e-6)
    return fx * p[..., 0] / z + cx, fy * p[..., 1] / z + cy, z


def _backproject(px: np.ndarray, d: np.ndarray, k: CameraIntrinsics) -> np.ndarray:
    x = (px[:, 0] - k.cx) / k.fx * d
    y = (px[:, 1] - k.cy) / k.fy * d
    return np.stack([x, y, d], axis=1).astype(np.float64)


def _row_median(values: np.ndarray, keep: np.ndarray, empty: float) -> np.ndarray:
    """Median of each row of ``values`` over its ``keep`` entries (``empty`` for a row that keeps none)."""
    count = keep.sum(axis=1)
    ranked = np.sort(np.where(keep, values, np.inf), axis=1)
    mid = np.take_along_axis(ranked, np.maximum(count - 1, 0)[:, None] // 2, axis=1)[:, 0]
    return np.where(count > 0, mid, empty)


def _robust(r: np.ndarray, delta: float = 1.345, cutoff: float = 4.0) -> tuple[np.ndarray, np.ndarray, float]:
    """Truncated Huber: weights and costs of normalised residuals ``r``, and the cost of a residual at the cutoff.

    Beyond ``cutoff`` a residual is an outlier: zero weight and a constant cost, the same as a point that is occluded or
    out of view, so that pushing the region out of the image can never lower the cost."""
    a = np.abs(r)
    cap = delta * (cutoff - 0.5 * delta)
    w = np.where(a <= delta, 1.0, delta / np.maximum(a, 1e-12))
    w[a > cutoff] = 0.0
    cost = np.where(a <= delta, 0.5 * r**2, delta * (a - 0.5 * delta))
    return w, np.minimum(cost, cap), cap


# ----------------------------------------------------------------------------------------------------------------------


@dataclass
class _Reference:
    """What the current frame is compared with at one pyramid level: the usable model points and their values."""

    model: np.ndarray
    grey: np.ndarray
    mask: np.ndarray | None
    """Blurred mask values of the points on the part's mask in the reference frame (None: no mask term)."""
    on_mask: np.ndarray | None = None
    """Which of the points lie on that mask: only they carry the mask term. The mask is the part's own silhouette;
    the mask values of the rest of the region (next to the part, or behind it) change with parallax."""


@dataclass
class _Result:
    motion: np.ndarray
    score: float
    """Mean truncated cost at full resolution with the fixed photometric scale (comparable between starts)."""
    visible: np.ndarray
    """Model points visible in the frame under ``motion`` (in view, measured depth agrees)."""


class RGBDRigidTracker(Tracker):
    """Estimates the tracked region's rigid motion by dense RGB-D alignment and projects the queries with it.

    The returned :attr:`Tracks.info` holds the camera-frame motions per frame (``motions_camera``), the alignment
    ``scores``, the ``restarts`` used, the frame the region was lost at (``lost_at``, None if never), the pyramid
    ``levels`` and the number of ``model_points``."""

    def __init__(self, params: RGBDRigidParams | None = None) -> None:
        super().__init__(params or RGBDRigidParams())

    # ------------------------------------------------------------------------------------------------------------------
    def track(self, video: RGBDVideo, queries: np.ndarray, mask: PartMask) -> Tracks:
        p: RGBDRigidParams = self.params
        k = video.intrinsics
        n = video.num_frames
        h, w = video.depth.shape[1:]
        queries = np.asarray(queries, dtype=np.float32)
        if queries.ndim != 2 or queries.shape[1] != 2:
            raise InputError(f"queries must be (M, 2) pixel xy, got shape {queries.shape}")

        greys = [cv2.cvtColor(f, cv2.COLOR_RGB2GRAY) for f in video.rgb]
        model, texture = self._model_points(video, mask, greys[0])
        # coarse levels only while the region keeps enough pixels there (a small part vanishes in a coarse image)
        area = int(mask.tracked.sum())
        levels = 1
        while levels < p.levels and area / 4**levels >= p.min_level_pixels:
            levels += 1
        masks = video.masks if (p.mask_weight > 0 and video.masks is not None) else None
        pyramids: list[tuple[tuple[int, int, int, int], list[_Level]] | None] = [None] * n
        align = 2 ** (levels - 1)

        def box(hints: list[np.ndarray]) -> tuple[int, int, int, int]:
            """The image window (x0, y0, x1, y1) around the region's projections under ``hints``, with a margin."""
            kk = (k.fx, k.fy, k.cx, k.cy)
            us, vs = [], []
            for m in hints:
                u, v, _ = _project(model @ m[:3, :3].T + m[:3, 3], kk)
                us.append(u)
                vs.append(v)
            u, v = np.concatenate(us), np.concatenate(vs)
            u, v = u[np.isfinite(u)], v[np.isfinite(v)]
            if len(u) == 0:
                return 0, 0, w, h
            margin = p.crop_margin_px + p.search_px + 0.5 * max(np.ptp(u), np.ptp(v))
            x0 = int(np.clip(np.floor((u.min() - margin) / align) * align, 0, w))
            y0 = int(np.clip(np.floor((v.min() - margin) / align) * align, 0, h))
            x1 = int(np.clip(np.ceil(u.max() + margin + 1), x0 + 8 * align, w))
            y1 = int(np.clip(np.ceil(v.max() + margin + 1), y0 + 8 * align, h))
            return x0, y0, x1, y1

        def pyr(i: int, hints: list[np.ndarray]) -> list[_Level]:
            """Frame i's pyramid on a window around the region (built once; rebuilt larger if ``hints`` leave it)."""
            want = box(hints) if p.crop_margin_px > 0 else (0, 0, w, h)
            if pyramids[i] is not None:
                (x0, y0, x1, y1), levels_i = pyramids[i]
                if x0 <= want[0] and y0 <= want[1] and x1 >= want[2] and y1 >= want[3]:
                    return levels_i
                want = (min(x0, want[0]), min(y0, want[1]), max(x1, want[2]), max(y1, want[3]))
            x0, y0, x1, y1 = want
            crop = CameraIntrinsics(k.fx, k.fy, k.cx - x0, k.cy - y0, x1 - x0, y1 - y0)
            levels_i = _pyramid(greys[i][y0:y1, x0:x1], video.depth[i][y0:y1, x0:x1],
                                None if masks is None else masks[i][y0:y1, x0:x1], crop, levels, p.far_depth_m)
            pyramids[i] = (want, levels_i)
            return levels_i

        motions = [np.eye(4)]
        scores: list[float] = []
        restarts: list[int] = []
        ref_visible = np.ones(len(model), dtype=bool)
        velocity = np.eye(4)
        lost_at = n
        for i in range(1, n):
            previous = motions[-1]
            guess = se3_exp(p.velocity_damping * se3_log(velocity)) @ previous \
                if p.predict == "constant-velocity" else previous.copy()
            starts = [guess]
            if self._image_motion(model, guess, previous, k) > p.second_start_px:
                starts.append(previous)  # the part may have stopped (or the first interval was not like the rest)
            # the rotation prior's centre: the previous turn rate, kept in part (a lever keeps turning, the noise in a
            # ball's unobservable spin dies out)
            prior = se3_exp(p.prior_turn_keep * se3_log(velocity)) @ previous
            ref = 0 if p.reference == "first" else i - 1
            usable = np.ones(len(model), dtype=bool) if ref == 0 else ref_visible
            refs = self._references(pyr(ref, [motions[ref]]), motions[ref], model, usable)
            result = self._align(refs, pyr(i, starts), starts, prior, model)
            if p.flow_restart and area >= p.flow_min_region_px and result.score > p.restart_score:
                start = self._flow_start(greys[i - 1], greys[i], video.depth[i], k, model, texture, previous, guess,
                                         ref_visible)
                if start is not None:
                    other = self._align(refs, pyr(i, [*starts, start]), [start], prior, model)
                    if other.score < result.score:
                        result = other
                        restarts.append(i)
            motions.append(result.motion)
            scores.append(result.score)
            if result.score > p.lost_score:  # the region matches nothing any more: the part is lost from here on
                lost_at = i
                break
            velocity = result.motion @ np.linalg.inv(previous)
            ref_visible = result.visible
            if ref != 0:
                pyramids[ref] = None  # the reference moves on; free its pyramid

        points = np.zeros((n, len(queries), 2), dtype=np.float32)
        visible = np.zeros((n, len(queries)), dtype=bool)
        dq = sample_valid_depth(video.depth[0], queries)
        ok0 = np.isfinite(dq)
        xq = _backproject(queries, np.where(ok0, dq, 1.0), k)
        for i in range(min(lost_at, n)):
            m = motions[i]
            pc = xq @ m[:3, :3].T + m[:3, 3]
            u, v, _ = _project(pc, (k.fx, k.fy, k.cx, k.cy))
            uv = np.stack([u, v], axis=1)
            inside = ok0 & (pc[:, 2] > 1e-6) & (u >= 0) & (u <= w - 1) & (v >= 0) & (v <= h - 1)
            # a query is visible where lifting it as the planner will (its pixel, the depth measured there) lands near
            # where the motion carries it: not occluded, not off the part, not on a steep depth slope
            measured = sample_valid_depth(video.depth[i], uv)
            lifted = _backproject(uv, np.where(np.isfinite(measured), measured, 0.0), k)
            error = np.where(inside & np.isfinite(measured), np.linalg.norm(lifted - pc, axis=1), np.inf)
            limit = p.lift_tolerance_m
            if np.sum(error < limit) < p.min_visible:  # keep the best few rather than lose the frame
                limit = min(p.visibility_tolerance_m, float(np.sort(error)[min(p.min_visible, len(error)) - 1]) + 1e-9)
            points[i] = np.where(inside[:, None], uv, 0.0)
            visible[i] = error < limit
        points[0] = queries
        visible[0] = ok0
        motions += [motions[-1]] * (n - len(motions))  # (after a loss: the last estimate, every query invisible)
        info = {"motions_camera": np.stack(motions), "scores": scores, "restarts": restarts,
                "lost_at": lost_at if lost_at < n else None, "levels": levels, "model_points": len(model)}
        return Tracks(points=points, visible=visible, source="rgbd-rigid", info=info)

    # ------------------------------------------------------------------------------------------------------------------
    @staticmethod
    def _image_motion(model: np.ndarray, a: np.ndarray, b: np.ndarray, k: CameraIntrinsics) -> float:
        """Median image distance (pixels) between the region's projections under two motions."""
        kk = (k.fx, k.fy, k.cx, k.cy)
        ua, va, _ = _project(model @ a[:3, :3].T + a[:3, 3], kk)
        ub, vb, _ = _project(model @ b[:3, :3].T + b[:3, 3], kk)
        return float(np.median(np.hypot(ua - ub, va - vb)))

    def _model_points(self, video: RGBDVideo, mask: PartMask, grey0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Camera-frame 3D points of the tracked region's pixels in frame 0 (at most ``max_points``) and their texture
        (the smaller eigenvalue of the local structure tensor: how well Lucas-Kanade can follow them)."""
        p: RGBDRigidParams = self.params
        d0 = video.depth[0]
        region = mask.tracked & np.isfinite(d0) & (d0 > 0)
        ys, xs = np.nonzero(region)
        if len(xs) < 3:
            raise InputError("rgbd-rigid: the tracked region has fewer than 3 pixels with valid depth")
        if len(xs) > p.max_points:
            pick = np.sort(np.random.default_rng(p.seed).choice(len(xs), p.max_points, replace=False))
            xs, ys = xs[pick], ys[pick]
        px = np.stack([xs, ys], axis=1).astype(np.float64)
        texture = cv2.cornerMinEigenVal(grey0, 5)[ys, xs] if p.flow_restart else np.zeros(len(xs))
        return _backproject(px, d0[ys, xs].astype(np.float64), video.intrinsics), texture

    def _references(self, ref_pyr: list[_Level], ref_motion: np.ndarray, model: np.ndarray,
                    usable: np.ndarray) -> list[_Reference]:
        """Per level, the model points seen in the reference frame and their grey (and mask) values there; a coarse
        level keeps a quarter of the points of the level below (at least ``coarse_points``)."""
        p: RGBDRigidParams = self.params
        pr = model @ ref_motion[:3, :3].T + ref_motion[:3, 3]
        out = []
        order = np.random.default_rng(p.seed).permutation(len(model))
        for level, lr in enumerate(ref_pyr):
            ur, vr, _ = _project(pr, lr.k)
            keep = usable & (ur >= 0) & (ur <= lr.w - 1) & (vr >= 0) & (vr <= lr.h - 1)
            if keep.sum() < 6:
                keep = np.ones(len(model), dtype=bool)
            count = max(p.coarse_points, len(model) // 4**level)
            if level > 0 and keep.sum() > count:
                ranked = order[keep[order]][:count]
                keep = np.zeros(len(model), dtype=bool)
                keep[ranked] = True
            ur, vr = ur[keep], vr[keep]
            ref = _Reference(model[keep], _sample(lr.grey, ur, vr), None)
            if lr.mask is not None:
                on = _sample(lr.mask_raw, ur, vr) >= 0.5
                if on.any():
                    ref.on_mask, ref.mask = on, _sample(lr.mask, ur[on], vr[on])
            out.append(ref)
        return out

    def _align(self, refs: list[_Reference], cur_pyr: list[_Level], starts: list[np.ndarray], prior: np.ndarray,
               model: np.ndarray) -> _Result:
        """Coarse-to-fine alignment; the motion maps frame-0 camera points to the current frame's.

        Each start is shifted by the image search; the one with the lowest cost there (at the fixed photometric
        scale) is refined at the coarsest level and then at the finer ones."""
        p: RGBDRigidParams = self.params
        coarsest = len(cur_pyr) - 1
        lc, ref = cur_pyr[coarsest], refs[coarsest]
        best = None
        for start in starts:
            motion = start.copy()
            if p.search_px > 0:
                motion = self._search_shift(lc, motion, ref, max(1, -(-p.search_px // 2**coarsest)))
            cost = self._cost(lc, motion, ref, p.search_grey_sigma)[0] if len(starts) > 1 else 0.0
            if best is None or cost < best[0]:
                best = (cost, motion)
        motion = self._levenberg_marquardt(lc, best[1], ref, prior, p.iterations)
        for level in range(coarsest - 1, -1, -1):
            motion = self._levenberg_marquardt(cur_pyr[level], motion, refs[level], prior, p.fine_iterations)
        score = self._cost(cur_pyr[0], motion, refs[0], p.search_grey_sigma)[0]
        return _Result(motion, score, self._visible(cur_pyr[0], motion, model))

    def _visible(self, lc: _Level, motion: np.ndarray, model: np.ndarray) -> np.ndarray:
        """Which model points are in view under ``motion`` with agreeing measured depth (every point, usable or not)."""
        pc = model @ motion[:3, :3].T + motion[:3, 3]
        u, v, z = _project(pc, lc.k)
        inside = (u >= 0) & (u <= lc.w - 1) & (v >= 0) & (v <= lc.h - 1)
        return inside & (np.abs(_sample(lc.depth, u, v, nearest=True) - z) < self.params.visibility_tolerance_m)

    def _cost(self, lc: _Level, motion: np.ndarray, ref: _Reference, sigma_i: float | None,
              jacobian: bool = False) -> tuple[float, float, np.ndarray | None, np.ndarray | None]:
        """Mean truncated cost of the reference points under ``motion`` (and the normal equations when asked).

        Returns (cost, photometric scale used, H, g); the scale is the residuals' MAD when ``sigma_i`` is None."""
        p: RGBDRigidParams = self.params
        fx, fy, cx, cy = lc.k
        model = ref.model
        r, t = motion[:3, :3], motion[:3, 3]
        px, py, pz = (model @ r[0] + t[0], model @ r[1] + t[1], model @ r[2] + t[2])
        z_inv = 1.0 / np.maximum(pz, 1e-6)
        xz, yz = px * z_inv, py * z_inv
        u, v = fx * xz + cx, fy * yz + cy
        inside = (u >= 0) & (u <= lc.w - 1) & (v >= 0) & (v <= lc.h - 1) & (pz > 1e-6)
        s = cv2.remap(lc.stack, u.astype(np.float32)[None, :], v.astype(np.float32)[None, :], cv2.INTER_LINEAR,
                      borderMode=cv2.BORDER_REPLICATE)[0]
        r_d = s[:, 3] - pz
        occluded = inside & (r_d <= -p.occlusion_tolerance_m)  # something is well in front of the point
        live = inside & ~occluded
        r_i = s[:, 0] - ref.grey
        if sigma_i is None:
            sigma_i = max(p.min_grey_sigma, 1.4826 * float(np.median(np.abs(r_i[live])))) if live.any() else 10.0
        e_i, e_d = r_i / sigma_i, r_d / p.depth_sigma_m
        w_i, c_i, cap_i = _robust(e_i)
        w_d, c_d, cap_d = _robust(e_d)
        terms = c_i + p.depth_weight * c_d
        # out of view costs as much as an outlier; a point hidden behind something the depth shows costs what a typical
        # visible point does (neutral): the points a part hides as it slides into its housing must not hold it back,
        # and hiding the region cannot lower the cost either
        outlier = cap_i + p.depth_weight * cap_d
        typical = float(np.median(terms[live])) if live.any() else outlier
        hidden = typical + p.occlusion_penalty * (outlier - typical)
        cost = float(np.sum(np.where(live, terms, np.where(occluded, hidden, outlier))))
        on = ref.on_mask
        if ref.mask is not None:
            e_m = (s[on, 6] - ref.mask) / p.mask_sigma
            w_m, c_m, cap_m = _robust(e_m)
            cost += p.mask_weight * float(np.sum(np.where(live[on], c_m, cap_m)))
        n = len(model)
        cost /= n
        if not jacobian:
            return cost, sigma_i, None, None

        def jac(gx: np.ndarray, gy: np.ndarray, dz: float = 0.0, sel: np.ndarray | slice = slice(None)) -> np.ndarray:
            # d(residual)/d(xi) for a left-multiplied twist: [w, p x w] with w = J_pi^T grad (minus dz/dp for depth)
            zi, x, y, zz = z_inv[sel], px[sel], py[sel], pz[sel]
            a, b = gx * fx * zi, gy * fy * zi
            c = -(a * xz[sel] + b * yz[sel]) - dz
            return np.stack([a, b, c, y * c - zz * b, zz * a - x * c, x * b - y * a], axis=1)

        j_i = jac(s[:, 1], s[:, 2]) / sigma_i
        j_d = jac(s[:, 4], s[:, 5], 1.0) / p.depth_sigma_m
        w_i, w_d = w_i * live, p.depth_weight * w_d * live
        h_mat = (j_i * w_i[:, None]).T @ j_i + (j_d * w_d[:, None]).T @ j_d
        g_vec = j_i.T @ (w_i * e_i) + j_d.T @ (w_d * e_d)
        if ref.mask is not None:
            j_m = jac(s[on, 7], s[on, 8], sel=on) / p.mask_sigma
            w_m = p.mask_weight * w_m * live[on]
            h_mat += (j_m * w_m[:, None]).T @ j_m
            g_vec += j_m.T @ (w_m * e_m)
        return cost, sigma_i, h_mat / n, g_vec / n

    def _levenberg_marquardt(self, lc: _Level, motion: np.ndarray, ref: _Reference, prior: np.ndarray,
                             iterations: int) -> np.ndarray:
        """Minimise the level's cost from ``motion``. Turning away from ``prior``'s rotation costs
        ``(angle / prior_rotation_deg)^2 / 2`` (against the data's cost summed over the points), which keeps a weakly
        observed rotation (a small or round part) where it was."""
        p: RGBDRigidParams = self.params
        prior_w = 0.0 if p.prior_rotation_deg <= 0 else 1.0 / np.deg2rad(p.prior_rotation_deg) ** 2 / len(ref.model)
        lam = p.damping
        cost, sigma_i, h_mat, g_vec = self._cost(lc, motion, ref, None, jacobian=True)

        def with_prior(m: np.ndarray, c: float, h: np.ndarray, g: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
            rv = rotvec(m[:3, :3] @ prior[:3, :3].T)
            h = h.copy()
            h[3:, 3:] += prior_w * np.eye(3)
            return c + 0.5 * prior_w * float(rv @ rv), h, np.concatenate([g[:3], g[3:] + prior_w * rv])

        cost, h_mat, g_vec = with_prior(motion, cost, h_mat, g_vec)
        for _ in range(iterations):
            a = h_mat + lam * np.diag(np.diag(h_mat)) + 1e-12 * np.eye(6)
            try:
                xi = -np.linalg.solve(a, g_vec)
            except np.linalg.LinAlgError:
                break
            if not np.all(np.isfinite(xi)):
                break
            # a trust region: at most 2 cm and ~6 deg per iteration
            xi *= min(1.0, 0.02 / max(float(np.linalg.norm(xi[:3])), 1e-12), 0.1 / max(float(np.linalg.norm(xi[3:])), 1e-12))
            candidate = se3_exp(xi) @ motion
            c_new, _, h_new, g_new = self._cost(lc, candidate, ref, sigma_i, jacobian=True)
            c_new, h_new, g_new = with_prior(candidate, c_new, h_new, g_new)
            if c_new < cost:
                converged = c_new > (1 - p.tolerance_cost) * cost or (
                    np.linalg.norm(xi[:3]) < p.tolerance_m and np.linalg.norm(xi[3:]) < p.tolerance_rad)
                motion, cost, h_mat, g_vec = candidate, c_new, h_new, g_new
                lam = max(lam / 3.0, 1e-7)
                if converged:
                    break
            else:  # rejected: more damping, unless the cost is flat here (at the minimum, up to the tolerance)
                lam *= 4.0
                if lam > 1e4 or c_new < (1 + p.tolerance_cost) * cost:
                    break
        return motion

    def _search_shift(self, lc: _Level, motion: np.ndarray, ref: _Reference, radius: int) -> np.ndarray:
        """Search of the image shift of the region's projection (within ``radius`` pixels: every other pixel, then the
        neighbours of the best, 1 and 0.5 pixel away) that best matches the reference; a clearly better shift becomes a
        camera-frame translation of the motion. It gives the alignment a start inside its basin when a small part moved
        further than its own size from the prediction."""
        p: RGBDRigidParams = self.params
        model, grey = ref.model, ref.grey
        msk = None
        if ref.mask is not None:
            msk = np.full(len(model), np.nan, dtype=np.float32)
            msk[ref.on_mask] = ref.mask
        if len(model) > p.search_points:
            pick = np.random.default_rng(p.seed).choice(len(model), p.search_points, replace=False)
            model, grey, msk = model[pick], grey[pick], None if msk is None else msk[pick]
        pc = model @ motion[:3, :3].T + motion[:3, 3]
        u, v, z = _project(pc, lc.k)
        on = None if msk is None or not np.isfinite(msk).any() else np.isfinite(msk)

        def score(du: np.ndarray, dv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            """Mean cost of each shift (as in :meth:`_cost`, the depth compared up to the shift's median offset: the
            part may also have moved along depth) and that offset."""
            mu, mv = u[None, :] + du[:, None], v[None, :] + dv[:, None]
            inside = (mu >= 0) & (mu <= lc.w - 1) & (mv >= 0) & (mv <= lc.h - 1)
            _, c_i, cap = _robust((_sample(lc.grey, mu, mv) - grey[None, :]) / p.search_grey_sigma)
            r_d = _sample(lc.depth, mu, mv, nearest=True) - z[None, :]
            offset = _row_median(r_d, inside & (np.abs(r_d) < p.search_depth_m), 0.0)
            r_d = r_d - offset[:, None]
            occluded = inside & (r_d <= -p.occlusion_tolerance_m)
            live = inside & ~occluded
            _, c_d, cap_d = _robust(r_d / p.depth_sigma_m)
            terms = c_i + p.depth_weight * c_d
            cap = cap + p.depth_weight * cap_d
            typical = _row_median(terms, live, cap)
            hidden = typical + p.occlusion_penalty * (cap - typical)
            cost = np.where(live, terms, np.where(occluded, hidden[:, None], cap))
            if on is not None:
                _, c_m, cap_m = _robust((_sample(lc.mask, mu[:, on], mv[:, on]) - msk[on][None, :]) / p.mask_sigma)
                cost[:, on] += p.mask_weight * np.where(live[:, on], c_m, cap_m)
            return cost.mean(axis=1), offset

        coarse = np.arange(-radius, radius + 1, 2 if radius > 2 else 1, dtype=np.float32)
        du, dv = (a.ravel() for a in np.meshgrid(coarse, coarse))
        costs, offsets = score(du, dv)
        j = int(np.argmin(costs))
        bu, bv, best_cost, best_offset = float(du[j]), float(dv[j]), float(costs[j]), float(offsets[j])
        for step in ((1.0, 0.5) if coarse[1] - coarse[0] > 1 else (0.5,)):  # refine around the best
            fine = np.array([-step, 0.0, step], dtype=np.float32)
            fu, fv = (a.ravel() + b for a, b in zip(np.meshgrid(fine, fine), (bu, bv)))
            fine_costs, fine_offsets = score(fu, fv)
            j = int(np.argmin(fine_costs))
            bu, bv, best_cost, best_offset = float(fu[j]), float(fv[j]), float(fine_costs[j]), float(fine_offsets[j])
        centre = score(np.zeros(1, np.float32), np.zeros(1, np.float32))[0][0]
        if best_cost >= (1 - p.search_gain) * centre:  # no clearly better shift: keep the start (sub-pixel precise)
            return motion
        fx, fy, _, _ = lc.k
        zc = float(np.median(z))
        shifted = motion.copy()
        shifted[:3, 3] += np.array([bu * zc / fx, bv * zc / fy, best_offset])
        return shifted

    def _flow_start(self, grey_prev: np.ndarray, grey_cur: np.ndarray, depth_cur: np.ndarray, k: CameraIntrinsics,
                    model: np.ndarray, texture: np.ndarray, motion_prev: np.ndarray, guess: np.ndarray,
                    visible_prev: np.ndarray) -> np.ndarray | None:
        """A second start: Lucas-Kanade from the previous frame for the most textured visible model points, lifted
        with the current depth and fitted rigidly (RANSAC); None when too few tracks agree."""
        p: RGBDRigidParams = self.params
        idx = np.flatnonzero(visible_prev)
        if len(idx) < 6:
            return None
        idx = idx[np.argsort(-texture[idx])[: p.flow_points]]
        kk = (k.fx, k.fy, k.cx, k.cy)
        u0, v0, _ = _project(model[idx] @ motion_prev[:3, :3].T + motion_prev[:3, 3], kk)
        ug, vg, _ = _project(model[idx] @ guess[:3, :3].T + guess[:3, 3], kk)
        prev = np.stack([u0, v0], axis=1).astype(np.float32).reshape(-1, 1, 2)
        init = np.stack([ug, vg], axis=1).astype(np.float32).reshape(-1, 1, 2)
        lk = {"winSize": (p.flow_window, p.flow_window), "maxLevel": p.flow_levels,
              "criteria": (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)}
        nxt, st, _ = cv2.calcOpticalFlowPyrLK(grey_prev, grey_cur, prev, init.copy(), flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
                                              **lk)
        back, st_b, _ = cv2.calcOpticalFlowPyrLK(grey_cur, grey_prev, nxt, prev.copy(),
                                                 flags=cv2.OPTFLOW_USE_INITIAL_FLOW, **lk)
        nxt = nxt.reshape(-1, 2)
        ok = (st.ravel() == 1) & (st_b.ravel() == 1) & (np.linalg.norm(back.reshape(-1, 2) - prev.reshape(-1, 2), axis=1) < 1.0)
        d = sample_valid_depth(depth_cur, nxt)
        ok &= np.isfinite(d)
        if ok.sum() < 6:
            return None
        src, dst = model[idx[ok]], _backproject(nxt[ok].astype(np.float64), d[ok], k)
        transform, inliers = _ransac_rigid(src, dst, p.flow_inlier_m, np.random.default_rng(p.seed))
        if inliers < max(6, 0.3 * ok.sum()):
            return None
        return transform
