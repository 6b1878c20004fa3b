"""Pictures of a plan: the frames with the tracked part points, the 3D scene flow, the grasp and the trajectory."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from partflow.geometry.camera import project
from partflow.types import Plan


def _pick_frames(n: int, count: int = 4) -> list[int]:
    return sorted(set(np.linspace(0, n - 1, min(count, n)).round().astype(int).tolist()))


def save_plan_figure(plan: Plan, path: str | Path, title: str = "") -> Path:
    """Write a PNG: top row, video frames with tracks (and the grasp on frame 0); bottom, the 3D scene flow with the
    fitted end-effector trajectory, and the per-frame survivors and fit residuals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    video, tracks = plan.video, plan.tracks
    frames = _pick_frames(video.num_frames)
    cols = len(frames) + 1
    fig = plt.figure(figsize=(3.2 * cols, 7.4), dpi=90)
    grid = fig.add_gridspec(2, cols, height_ratios=[1, 1.15])
    colours = plt.cm.viridis(np.linspace(0, 1, video.num_frames))

    for col, i in enumerate(frames):
        ax = fig.add_subplot(grid[0, col])
        ax.imshow(video.rgb[i])
        if i == 0:
            ax.contour(plan.mask.mask, levels=[0.5], colors="red", linewidths=0.8)
        vis = tracks.visible[i]
        ax.scatter(tracks.points[i, vis, 0], tracks.points[i, vis, 1], s=3, c=[colours[i]], edgecolors="none")
        if plan.grasp is not None and i == 0:
            _draw_frame_2d(ax, plan.trajectory[0], video)
        label = "frame 0 (input)" if i == 0 else f"frame {i}"
        ax.set_title(f"{label}: {int(vis.sum())}/{tracks.num_points} tracked", fontsize=8)
        ax.axis("off")

    ax = fig.add_subplot(grid[0, -1])
    _draw_zoom(ax, plan)

    ax3 = fig.add_subplot(grid[1, : max(1, cols - 2)], projection="3d")
    flow = plan.scene_flow
    for i in range(flow.num_frames):
        pts = flow.points[i][flow.valid[i]]
        if len(pts) > 400:
            pts = pts[:: len(pts) // 400]
        ax3.scatter(pts[:, 0], pts[:, 1], pts[:, 2], s=1.5, color=colours[i], alpha=0.6)
    traj = plan.trajectory[:, :3, 3]
    ax3.plot(traj[:, 0], traj[:, 1], traj[:, 2], "-o", color="crimson", ms=3, lw=1.5, label="end effector P_n")
    scale = 0.03
    for pose in plan.trajectory[:: max(1, len(plan.trajectory) // 6)]:
        for axis, c in zip(range(3), ("r", "g", "b")):
            end = pose[:3, 3] + scale * pose[:3, axis]
            ax3.plot(*zip(pose[:3, 3], end), color=c, lw=1)
    _equal_axes(ax3, np.concatenate([traj, flow.points[flow.valid]]))
    ax3.set_title("part scene flow (colour = frame) and fitted trajectory", fontsize=9)
    ax3.legend(loc="upper left", fontsize=7)

    ax = fig.add_subplot(grid[1, -1])
    n = np.arange(1, len(plan.fits) + 1)
    ax.plot(n, [f.num_points for f in plan.fits], "o-", label="points in fit")
    ax.plot(n, [f.num_inliers for f in plan.fits], "s--", label="inliers")
    ax.set_xlabel("frame")
    ax.set_ylabel("points")
    ax2 = ax.twinx()
    ax2.plot(n, [1000 * f.rmse for f in plan.fits], "r^:", label="rmse (mm)")
    ax2.set_ylabel("fit rmse (mm)", color="r")
    ax.legend(loc="lower left", fontsize=7)
    ax.set_title("fit evidence" + ("" if plan.reliable else " (UNRELIABLE)"), fontsize=9)

    oracle = " [ORACLE video]" if video.oracle else ""
    fig.suptitle(f"{title or plan.task}{oracle}  -  video: {video.source}, tracks: {tracks.source}", fontsize=10)
    return save_figure(fig, path)


def save_figure(fig, path: str | Path) -> Path:
    """Lay out, write atomically (temporary file + rename) and close a matplotlib figure."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp)
    plt.close(fig)
    tmp.replace(path)
    return path


def _draw_zoom(ax, plan: Plan) -> None:
    """Frame 0 cropped around the part: its mask, the grasp (or contact) axes and the first waypoints."""
    video = plan.video
    ys, xs = np.nonzero(plan.mask.tracked)
    h, w = video.depth.shape[1:]
    half = max(20, int(0.75 * max(np.ptp(xs), np.ptp(ys))))
    cx, cy = int(xs.mean()), int(ys.mean())
    x0, x1 = max(0, cx - half), min(w, cx + half)
    y0, y1 = max(0, cy - half), min(h, cy + half)
    ax.imshow(video.rgb[0], extent=(-0.5, w - 0.5, h - 0.5, -0.5))
    ax.contour(plan.mask.mask, levels=[0.5], colors="red", linewidths=1.0)
    if plan.grasp is not None:
        _draw_frame_2d(ax, plan.trajectory[0], video, scale=0.05)
        kind = f"{plan.grasp.kind}, width {100 * plan.grasp.width:.1f} cm"
    else:
        kind = "no grasp detector: part centre"
    path, z = project(plan.trajectory[:, :3, 3], video.intrinsics, video.world_from_camera)
    if np.all(z > 0):
        ax.plot(path[:, 0], path[:, 1], "-", color="orange", lw=1.2)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y1, y0)
    ax.set_title(f"part (red), P_0 axes x/y/z=r/g/b, path\n{kind}", fontsize=8)
    ax.axis("off")


def _draw_frame_2d(ax, pose: np.ndarray, video, scale: float = 0.04) -> None:
    """Project a pose's axes into the image (x red = closing, y green, z blue = approach)."""
    origin = pose[:3, 3]
    pts = np.stack([origin] + [origin + scale * pose[:3, k] for k in range(3)])
    px, z = project(pts, video.intrinsics, video.world_from_camera)
    if np.any(z <= 0):
        return
    for k, c in zip(range(1, 4), ("r", "g", "b")):
        ax.plot([px[0, 0], px[k, 0]], [px[0, 1], px[k, 1]], color=c, lw=2)


def _equal_axes(ax, points: np.ndarray) -> None:
    if len(points) == 0:
        return
    centre = (points.max(0) + points.min(0)) / 2
    half = max(float((points.max(0) - points.min(0)).max()) / 2, 0.02)
    for setter, c in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), centre):
        setter(c - half, c + half)



class ExecutionRecorder:
    """Films an execution: every ``every`` control steps, :meth:`Scene.render_view` (robot shown). Pass
    :meth:`on_step` to the closed loop; a scene that renders no view is simply not filmed."""

    def __init__(self, scene, camera: str, every: int = 10) -> None:
        self.scene, self.camera, self.every = scene, camera, max(1, every)
        self.frames: list[tuple[int, np.ndarray]] = []
        self._count = 0
        self.enabled = True

    def on_step(self, _step: int) -> None:
        self._count += 1
        if self.enabled and (self._count % self.every == 1 or self.every == 1):
            self._grab()

    def snapshot(self) -> None:
        """Grab a picture now (the end state of an episode)."""
        if self.enabled:
            self._grab()

    def _grab(self) -> None:
        image = self.scene.render_view(self.camera)
        if image is None:
            self.enabled = False
        else:
            self.frames.append((self._count, image))

    def detach(self) -> None:
        self.enabled = False

    def save(self, path: str | Path, title: str = "", max_frames: int = 24) -> Path | None:
        if not self.frames:
            return None
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        if self.enabled:
            self._grab()
        pick = np.unique(np.linspace(0, len(self.frames) - 1, min(max_frames, len(self.frames))).round().astype(int))
        cols = min(6, len(pick))
        rows = int(np.ceil(len(pick) / cols))
        fig, axes = plt.subplots(rows, cols, figsize=(2.6 * cols, 2.1 * rows + 0.4), dpi=80, squeeze=False)
        for ax in axes.flat:
            ax.axis("off")
        for ax, i in zip(axes.flat, pick):
            step, image = self.frames[i]
            ax.imshow(image)
            ax.set_title(f"step {step}", fontsize=8)
        fig.suptitle(title, fontsize=10)
        return save_figure(fig, path)
