"""``partflow video-report``: how close each video generator's future is to the simulator's, without a robot.

For every task x camera x seed the suite's scene is reset and observed; the part mask comes from each config's
segmenter and the *oracle future* from the ``oracle-rollout`` generator (the scripted expert with the robot hidden, its
part poses and masks from the simulator). Each config's video generator then generates a future from the same
observation, and is measured against the oracle future at the time of its last generated frame:

* **pose error** (cm, deg): the part motion the config's tracker and the planner's rigid fit read from the generated
  video, at its last frame, against the simulator's displacement of the part (translation compared at the part's
  frame-0 centre). A plan cut short (the part could not be followed to the end) is compared at its last planned pose,
  so stopping early costs what the robot would miss; a plan that raises counts as failed.
* **depth error** (cm): the median absolute difference of the generated and the oracle depth over the oracle part's
  pixels at that frame where both are valid.
* **mask IoU** of the generated part mask with the oracle's at that frame (videos without masks: none).

Outputs in ``--out``: ``video_report.json`` (every measurement), ``video_report.md`` (tables per generator x task) and
picture grids ``grid_<task>.png`` (rows: the oracle and each generator; columns: the condition frame, generated frames,
the oracle's last frame; the part's mask outlined) for the first camera and seed of each task. Seeds 0-24 are the
evaluation seeds of the Meta-World protocol and are refused: a report on them would leak into the benchmark.
"""

from __future__ import annotations

import json
import statistics
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from partflow.config import ResolvedConfig, atomic_write_text
from partflow.errors import ConfigError, PartflowError
from partflow.formatting import number, percent
from partflow.geometry.camera import depth_to_points
from partflow.geometry.rigid import pose_error
from partflow.interfaces import Scene, Segmenter, VideoGenerator
from partflow.planner import Planner, segmenter_view
from partflow.registry import BackendRegistry
from partflow.session import build_backends
from partflow.types import Observation, PartMask, RGBDVideo

EVALUATION_SEEDS = range(0, 25)
ORACLE_FRAMES = 16
"""Future frames of the oracle video; a generator's frame k of N is compared with oracle frame round(k 16 / N)."""


class FixedSegmenter(Segmenter):
    """Returns the mask it was given (so that several trackers or videos are measured on one mask)."""

    def __init__(self, mask: PartMask) -> None:
        super().__init__()
        self.mask = mask

    def segment(self, observation: Observation, task: str) -> PartMask:
        return self.mask


class FixedVideo(VideoGenerator):
    """Returns the video it was given (the planner then only tracks and fits)."""

    def __init__(self, video: RGBDVideo) -> None:
        super().__init__()
        self.video = video

    def generate(self, observation: Observation, task: str, mask: PartMask) -> RGBDVideo:
        return self.video


@dataclass
class Generator:
    """One row of the report: a label and the resolved config whose segmenter, generator, tracker and planner it uses."""

    label: str
    config: ResolvedConfig


def oracle_index(k: int, frames: int, oracle_frames: int = ORACLE_FRAMES) -> int:
    """The oracle frame at the time of a generator's frame ``k`` of ``frames`` (both count from frame 0 = now)."""
    return int(np.floor(k * oracle_frames / frames + 0.5))


def depth_error_cm(depth: np.ndarray, truth: np.ndarray, mask: np.ndarray) -> float | None:
    """Median |depth - truth| (cm) over ``mask``'s pixels where both depths are valid; None if there are none."""
    ok = mask & np.isfinite(depth) & (depth > 0) & np.isfinite(truth) & (truth > 0)
    return float(100.0 * np.median(np.abs(depth[ok] - truth[ok]))) if ok.any() else None


def mask_iou(a: np.ndarray, b: np.ndarray) -> float:
    """Intersection over union of two bool masks (1.0 when both are empty)."""
    union = np.logical_or(a, b).sum()
    return float(np.logical_and(a, b).sum() / union) if union else 1.0


def measure(observation: Observation, task: str, mask: PartMask, oracle: RGBDVideo, video: RGBDVideo,
            planner: Planner) -> dict[str, Any]:
    """The errors of one generated ``video`` against the ``oracle`` future (see the module)."""
    n = video.num_frames - 1
    last = oracle_index(n, n, oracle.num_frames - 1)
    record: dict[str, Any] = {"frames": n, "oracle_frame": last}
    record["depth_cm"] = depth_error_cm(video.depth[-1], oracle.depth[last], oracle.masks[last]) \
        if oracle.masks is not None else None
    record["mask_iou"] = mask_iou(video.masks[-1], oracle.masks[last]) \
        if video.masks is not None and oracle.masks is not None else None
    record["mask_px"] = int(video.masks[-1].sum()) if video.masks is not None else None
    record["oracle_mask_px"] = int(oracle.masks[last].sum()) if oracle.masks is not None else None
    truth = oracle.part_poses[last] @ np.linalg.inv(oracle.part_poses[0])
    centre = np.median(depth_to_points(observation.depth, observation.intrinsics, observation.world_from_camera,
                                       mask.mask), axis=0)
    motion_m, record["motion_deg"] = pose_error(np.eye(4), truth, centre)
    record["motion_cm"] = 100.0 * motion_m
    solver = Planner(FixedSegmenter(mask), FixedVideo(video), planner.tracker, options=planner.options)
    try:
        plan = solver.plan(observation, task)
    except PartflowError as exc:
        record.update(status="failed", error=f"{type(exc).__name__}: {exc}"[:300])
        return record
    dt, dr = pose_error(plan.part_poses[-1], truth, centre)
    record.update(status="ok" if plan.reliable else "unreliable", pose_cm=100.0 * dt, pose_deg=dr,
                  frames_planned=len(plan.part_poses) - 1, cut=len(plan.part_poses) < video.num_frames,
                  track_s=plan.timings.get("track"))
    return record


# ----------------------------------------------------------------------------------------------------------------------
# the run


def check_seeds(seeds: Sequence[int]) -> None:
    """Refuse the Meta-World protocol's evaluation seeds (0-24)."""
    bad = sorted(set(seeds) & set(EVALUATION_SEEDS))
    if bad:
        raise ConfigError(f"seeds {bad[:5]}{'...' if len(bad) > 5 else ''} are evaluation seeds of the benchmark "
                          f"(0-24); report on others, e.g. --seeds 30-32")
    if not seeds:
        raise ConfigError("no seeds to report on")


def _episodes(scene_of, tasks, cameras, seeds) -> Iterator[tuple[str, str, int, Scene]]:
    for task in tasks:
        scene = scene_of(task)
        try:
            for seed in seeds:
                for camera in cameras:
                    yield task, camera, seed, scene
        finally:
            scene.close()


def video_report(generators: Sequence[Generator], registry: BackendRegistry, tasks: Sequence[str] | None,
                 cameras: Sequence[str] | None, seeds: Sequence[int], out_dir: str | Path,
                 progress: bool = True) -> dict[str, Any]:
    """Run the report (see the module) and write its outputs into ``out_dir``; returns the results dict."""
    if not generators:
        raise ConfigError("video-report needs at least one --config")
    check_seeds(seeds)
    suites = {g.config.backends["suite"].name if "suite" in g.config.backends else None for g in generators}
    if len(suites) != 1 or None in suites:
        raise ConfigError(f"every config must name the same [suite]; got {sorted(map(str, suites))}")
    labels = [g.label for g in generators]
    if len(set(labels)) != len(labels):
        raise ConfigError(f"generator labels must differ, got {labels}")
    built = {g.label: build_backends(g.config, registry) for g in generators}
    suite = built[labels[0]].suite
    tasks = list(tasks or suite.tasks)
    unknown = [t for t in tasks if t not in suite.tasks]
    if unknown:
        raise ConfigError(f"unknown task(s) {', '.join(unknown)}; the suite has {', '.join(suite.tasks)}")
    oracle_gen = registry.get("video_generator", "oracle-rollout").build({"num_frames": ORACLE_FRAMES})
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    records: list[dict[str, Any]] = []
    pictured: set[str] = set()
    first_scene = suite.make_scene(tasks[0])
    cams = list(cameras or first_scene.cameras)
    first_scene.close()
    total = len(tasks) * len(cams) * len(seeds)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=total, desc="video report", unit="episode", dynamic_ncols=True)
    try:
        for task, camera, seed, scene in _episodes(suite.make_scene, tasks, cams, seeds):
            if camera not in scene.all_cameras:
                raise ConfigError(f"unknown camera '{camera}'; this scene has {', '.join(scene.all_cameras)}")
            rows: dict[str, RGBDVideo] = {}
            oracle = None
            for label in labels:
                backends = built[label]
                scene.reset(seed)
                backends.bind_scene(scene)
                backends.tracker.bind_scene(None)      # the tracker sees only the video (an oracle one: its poses)
                observation = scene.observe(camera)
                mask = backends.segmenter.segment(segmenter_view(observation, backends.segmenter), scene.task)
                record: dict[str, Any] = {"generator": label, "task": task, "camera": camera, "seed": seed}
                start = time.perf_counter()
                try:
                    video = backends.video_generator.generate(observation, scene.task, mask)
                except PartflowError as exc:
                    record.update(status="failed", error=f"{type(exc).__name__}: {exc}"[:300])
                    records.append(record)
                    continue
                record["generate_s"] = time.perf_counter() - start
                if oracle is None:                      # one oracle future per episode (it runs the scripted expert)
                    scene.reset(seed)
                    oracle_gen.bind_scene(scene)
                    oracle = oracle_gen.generate(observation, scene.task, mask)
                record.update(measure(observation, scene.task, mask, oracle, video,
                                      backends.planner(generators[labels.index(label)].config)))
                records.append(record)
                rows[label] = video
            if task not in pictured and oracle is not None:
                pictured.add(task)
                save_grid(out_dir / f"grid_{task}.png", f"{task} / {camera} / seed {seed}", oracle, rows)
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    results = {"tasks": tasks, "cameras": cams, "seeds": list(seeds), "oracle_frames": ORACLE_FRAMES,
               "generators": {g.label: {"config": g.config.to_dict()} for g in generators},
               "summary": summarise(records, labels, tasks), "records": records}
    atomic_write_text(out_dir / "video_report.json", json.dumps(results, indent=1, default=float) + "\n")
    atomic_write_text(out_dir / "video_report.md", markdown(results))
    return results


# ----------------------------------------------------------------------------------------------------------------------
# summaries


def _median(values: list[float]) -> float | None:
    return float(statistics.median(values)) if values else None


def summarise_records(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Medians and fractions over one generator's measurements."""
    done = [r for r in records if r.get("status") in ("ok", "unreliable")]
    n = len(records)
    return {
        "episodes": n,
        "pose_cm_median": _median([r["pose_cm"] for r in done]),
        "pose_deg_median": _median([r["pose_deg"] for r in done]),
        "depth_cm_median": _median([r["depth_cm"] for r in records if r.get("depth_cm") is not None]),
        "mask_iou_median": _median([r["mask_iou"] for r in records if r.get("mask_iou") is not None]),
        "motion_cm_median": _median([r["motion_cm"] for r in records if "motion_cm" in r]),
        "failed": sum(r.get("status") == "failed" for r in records) / n if n else None,
        "cut": sum(bool(r.get("cut")) for r in records) / n if n else None,
        "generate_s_median": _median([r["generate_s"] for r in records if "generate_s" in r]),
    }


def summarise(records: list[dict[str, Any]], labels: Sequence[str], tasks: Sequence[str]) -> dict[str, Any]:
    """Per generator: overall and per task (see :func:`summarise_records`)."""
    out: dict[str, Any] = {}
    for label in labels:
        mine = [r for r in records if r["generator"] == label]
        out[label] = {"overall": summarise_records(mine),
                      "per_task": {t: summarise_records([r for r in mine if r["task"] == t]) for t in tasks}}
    return out


def markdown(results: dict[str, Any]) -> str:
    """The report's tables."""
    labels = list(results["generators"])
    seeds = results["seeds"]
    lines = [f"# Generated futures against the oracle future (seeds {seeds[0]}-{seeds[-1]}, cameras "
             f"{', '.join(results['cameras'])})", "",
             "At each generator's last frame: the part's pose error (the config's tracker + the planner's rigid fit "
             "on the generated video, against the simulator's displacement, at the part's frame-0 centre; a plan cut "
             "short is compared at its last pose), the median depth error on the oracle part's pixels, and the part "
             "mask's IoU with the oracle's. Medians over episodes; *failed*: no plan could be read from the video; "
             "*cut*: the plan stops before the last frame; *moves*: the true motion (what predicting no motion "
             "would miss). Regenerate with `partflow video-report`.", "",
             "| task | generator | pose cm | pose deg | depth cm | mask IoU | failed | cut | moves cm | generate s |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for task in [*results["tasks"], "all"]:
        for label in labels:
            s = results["summary"][label]["overall" if task == "all" else "per_task"]
            s = s if task == "all" else s[task]
            name = f"**{task}**" if task == "all" else task
            lines.append(f"| {name} | {label} | {number(s['pose_cm_median'])} | {number(s['pose_deg_median'])} | "
                         f"{number(s['depth_cm_median'])} | {number(s['mask_iou_median'], 2)} | {percent(s['failed'])} | "
                         f"{percent(s['cut'])} | {number(s['motion_cm_median'])} | {number(s['generate_s_median'], 2)} |")
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------------------------------------------------
# pictures


def _box(videos: list[RGBDVideo], shape: tuple[int, int], pad: int = 12) -> tuple[int, int, int, int]:
    """A square-ish window around every part mask of ``videos`` (y0, y1, x0, x1), the whole frame without masks."""
    h, w = shape
    masks = [v.masks for v in videos if v.masks is not None]
    union = np.any(np.concatenate(masks), axis=0) if masks else np.ones(shape, dtype=bool)
    if not union.any():
        return 0, h, 0, w
    ys, xs = np.nonzero(union)
    side = max(ys.max() - ys.min(), xs.max() - xs.min()) + 2 * pad
    cy, cx = (ys.min() + ys.max()) // 2, (xs.min() + xs.max()) // 2
    y0, x0 = int(np.clip(cy - side // 2, 0, max(0, h - side))), int(np.clip(cx - side // 2, 0, max(0, w - side)))
    return y0, min(h, y0 + side), x0, min(w, x0 + side)


def save_grid(path: Path, title: str, oracle: RGBDVideo, rows: dict[str, RGBDVideo], columns: int = 4) -> Path:
    """Rows: the oracle future and each generated one; columns: frame 0, ``columns - 1`` generated frames spread to
    the last, and the oracle at the last one's time. The part mask is outlined in each frame."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from partflow.viz import save_figure

    y0, y1, x0, x1 = _box([oracle, *rows.values()], oracle.rgb.shape[1:3])
    all_rows = {"oracle (simulator)": oracle, **rows}
    ncols = columns + 1
    fig, axes = plt.subplots(len(all_rows), ncols, figsize=(1.7 * ncols, 1.8 * len(all_rows) + 0.4), squeeze=False,
                             dpi=72)                                    # small PNGs: they are committed with results
    for r, (label, video) in enumerate(all_rows.items()):
        n = video.num_frames - 1
        picks = [0] + [int(round(n * (i + 1) / (columns - 1))) for i in range(columns - 1)]
        for c, k in enumerate(picks):
            ax = axes[r][c]
            ax.imshow(video.rgb[k][y0:y1, x0:x1])
            if video.masks is not None and video.masks[k].any():
                ax.contour(video.masks[k][y0:y1, x0:x1].astype(float), levels=[0.5], colors="yellow", linewidths=0.8)
            ax.set_title(f"{label if c == 0 else ''}\nframe {k}/{n}" if c == 0 else f"frame {k}/{n}", fontsize=7)
        ax = axes[r][columns]
        last = oracle_index(n, n, oracle.num_frames - 1)
        ax.imshow(oracle.rgb[last][y0:y1, x0:x1])
        if oracle.masks is not None and oracle.masks[last].any():
            ax.contour(oracle.masks[last][y0:y1, x0:x1].astype(float), levels=[0.5], colors="cyan", linewidths=0.8)
        ax.set_title(f"oracle frame {last}/{oracle.num_frames - 1}", fontsize=7)
        for ax in axes[r]:
            ax.set_xticks([])
            ax.set_yticks([])
    fig.suptitle(title, fontsize=9)
    return save_figure(fig, path)
