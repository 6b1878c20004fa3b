"""Benchmark partflow trackers on robot-less Meta-World futures, against the simulator's ground-truth part motion.

For every task x camera x seed the Meta-World scene is reset, frame 0 is observed, the ground-truth part mask comes from
the ``sim-mask`` oracle and the future from the ``oracle-rollout`` generator (the scripted expert, robot hidden). Each
tracker then runs inside the full :class:`partflow.planner.Planner` on that same mask and video, and the recovered part
motion ``plan.part_poses[n]`` is compared with the ground-truth displacement ``part_poses[n] @ inv(part_poses[0])`` of
the tracked body at the centre of the grasped part (:func:`partflow.geometry.rigid.pose_error`).

Printed and written (``--out``): ``tracking_metaworld.json`` (every plan, per task and per task x camera summaries) and
``tracking_metaworld.md`` (the tables). Seeds 0-24 are the evaluation seeds of the paper's protocol: benchmark on others.

    MUJOCO_GL=egl .venv/bin/python plugins/opencv/benchmarks/tracking_metaworld.py lucas-kanade oracle \\
        --seeds 30-32 --out runs/tracking-metaworld

A tracker is named as registered, optionally with parameters: ``lucas-kanade:window=31,levels=4``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from partflow.errors import DatasetError, PartflowError  # noqa: E402
from partflow.formatting import number, percent  # noqa: E402
from partflow.geometry.camera import depth_to_points  # noqa: E402
from partflow.geometry.rigid import pose_error  # noqa: E402
from partflow.interfaces import Tracker  # noqa: E402
from partflow.params import parse_value  # noqa: E402
from partflow.planner import Planner, PlannerOptions  # noqa: E402
from partflow.plugins import load_plugins  # noqa: E402
from partflow.types import CameraIntrinsics, Observation, PartMask, RGBDVideo, Tracks  # noqa: E402
from partflow.video_report import FixedSegmenter, FixedVideo  # noqa: E402

TASKS = ("door-open", "door-close", "basketball", "shelf-place", "button-press", "button-press-topdown", "faucet-close",
         "faucet-open", "handle-press", "hammer", "assembly")
CAMERAS = ("corner", "corner2", "corner3")
GOOD_CM, GOOD_DEG = 3.0, 10.0
"""A plan counts as *good* when its final part pose is within this of the truth (failed plans are not good)."""


# ----------------------------------------------------------------------------------------------------------------------
# fixed inputs: every tracker sees the same mask and video


class _TimedTracker(Tracker):
    """Delegates to a tracker and records how long its ``track`` call took."""

    def __init__(self, inner: Tracker) -> None:
        super().__init__(inner.params)
        self.inner = inner
        self.seconds = 0.0

    def track(self, video: RGBDVideo, queries: np.ndarray, mask: PartMask) -> Tracks:
        start = time.perf_counter()
        try:
            return self.inner.track(video, queries, mask)
        finally:
            self.seconds = time.perf_counter() - start


@dataclass
class Episode:
    """The inputs of one task x camera x seed."""

    task: str
    camera: str
    seed: int
    sentence: str
    observation: Observation
    mask: PartMask
    video: RGBDVideo


def _save_episode(path: Path, ep: Episode) -> None:
    k = ep.video.intrinsics
    np.savez_compressed(path, sentence=ep.sentence, obs_rgb=ep.observation.rgb, obs_depth=ep.observation.depth,
                        intrinsics=np.array([k.fx, k.fy, k.cx, k.cy, k.width, k.height]),
                        world_from_camera=ep.video.world_from_camera, mask=ep.mask.mask, track_mask=ep.mask.tracked,
                        rgb=ep.video.rgb, depth=ep.video.depth, masks=ep.video.masks, part_poses=ep.video.part_poses)


def _load_episode(path: Path, task: str, camera: str, seed: int) -> Episode:
    try:
        return _read_episode(path, task, camera, seed)
    except (ValueError, KeyError, OSError) as exc:     # numpy refuses an object (pickled) array with a ValueError
        raise DatasetError(f"{path}: not a readable cache file of this benchmark ({exc}); delete it") from exc


def _read_episode(path: Path, task: str, camera: str, seed: int) -> Episode:
    d = np.load(path, allow_pickle=False)  # a cache file is data: never unpickle it
    fx, fy, cx, cy, w, h = d["intrinsics"].tolist()
    k = CameraIntrinsics(fx, fy, cx, cy, int(w), int(h))
    obs = Observation(rgb=d["obs_rgb"], depth=d["obs_depth"], intrinsics=k, world_from_camera=d["world_from_camera"],
                      camera=camera)
    mask = PartMask(mask=d["mask"], source="sim-mask (oracle, cached)", track_mask=d["track_mask"])
    masks = d["masks"] if d["masks"].dtype == bool else None
    video = RGBDVideo(rgb=d["rgb"], depth=d["depth"], intrinsics=k, world_from_camera=d["world_from_camera"], masks=masks,
                      source="oracle-rollout (cached)", oracle=True, part_poses=d["part_poses"])
    return Episode(task, camera, seed, str(d["sentence"]), obs, mask, video)


def episodes(registry: Any, tasks: list[str], cameras: list[str], seeds: list[int], num_frames: int,
             cache: Path | None):
    """Yield the episodes, generating them in the simulator (or reading them from ``cache`` when stored there)."""
    suite = None
    for task in tasks:
        scene = None
        for seed in seeds:
            for camera in cameras:
                path = None if cache is None else cache / f"{task}_{camera}_{seed}_{num_frames}.npz"
                if path is not None and path.is_file():
                    yield _load_episode(path, task, camera, seed)
                    continue
                if scene is None:
                    suite = suite or registry.get("suite", "metaworld").build()
                    scene = suite.make_scene(task)
                scene.reset(seed)
                observation = scene.observe(camera)
                segmenter = registry.get("segmenter", "sim-mask").build()
                generator = registry.get("video_generator", "oracle-rollout").build({"num_frames": num_frames})
                segmenter.bind_scene(scene)
                generator.bind_scene(scene)
                mask = segmenter.segment(observation, scene.task)
                video = generator.generate(observation, scene.task, mask)
                ep = Episode(task, camera, seed, scene.task, observation, mask, video)
                if path is not None:
                    path.parent.mkdir(parents=True, exist_ok=True)
                    _save_episode(path, ep)
                yield ep
        if scene is not None:
            scene.close()


# ----------------------------------------------------------------------------------------------------------------------
# one plan, measured


def part_centre(ep: Episode) -> np.ndarray:
    """Centre of the grasped part in frame 0 (median of its pixels lifted with frame-0 depth), world frame."""
    obs = ep.observation
    points = depth_to_points(obs.depth, obs.intrinsics, obs.world_from_camera, ep.mask.mask)
    return np.median(points, axis=0)


def measure(ep: Episode, tracker: Tracker, options: PlannerOptions) -> dict[str, Any]:
    """Plan with ``tracker`` on the episode's fixed mask and video; errors against the ground-truth displacement."""
    timed = _TimedTracker(tracker)
    planner = Planner(FixedSegmenter(ep.mask), FixedVideo(ep.video), timed, options=options)
    record: dict[str, Any] = {"task": ep.task, "camera": ep.camera, "seed": ep.seed}
    try:
        plan = planner.plan(ep.observation, ep.sentence)
    except PartflowError as exc:
        record.update(status="error", error=f"{type(exc).__name__}: {exc}", track_s=timed.seconds)
        return record
    poses = ep.video.part_poses
    truth = poses @ np.linalg.inv(poses[0])
    centre = part_centre(ep)
    planned = len(plan.part_poses)  # a plan stops early at the last frame the part could be followed to
    errors = [pose_error(plan.part_poses[n], truth[n], centre) for n in range(1, planned)] or [(0.0, 0.0)]
    dt = np.array([e[0] for e in errors]) * 100.0
    dr = np.array([e[1] for e in errors])
    motion_cm, motion_deg = pose_error(np.eye(4), truth[-1], centre)
    full = planned == len(truth)
    record.update(status="ok" if plan.reliable else "unreliable", warnings=plan.warnings[:3],
                  frames_planned=planned - 1, frames=len(truth) - 1, truncated=not full,
                  final_cm=float(dt[-1]), final_deg=float(dr[-1]), frames_mean_cm=float(dt.mean()),
                  frames_mean_deg=float(dr.mean()), frames_max_cm=float(dt.max()), frames_max_deg=float(dr.max()),
                  motion_cm=100.0 * motion_cm, motion_deg=motion_deg, track_s=timed.seconds,
                  visible_last=int(plan.tracks.visible[-1].sum()), queries=plan.tracks.num_points,
                  good=bool(full and dt[-1] <= GOOD_CM and dr[-1] <= GOOD_DEG))
    return record


# ----------------------------------------------------------------------------------------------------------------------
# summaries and tables


def _stat(values: list[float], fn) -> float | None:
    return float(fn(values)) if values else None


def summarise(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Mean/median final errors over the plans that returned a pose; fractions unreliable, failed and good."""
    done = [r for r in records if r["status"] != "error"]
    n = len(records)
    cm = [r["final_cm"] for r in done]
    deg = [r["final_deg"] for r in done]
    return {
        "plans": n,
        "final_cm_mean": _stat(cm, statistics.fmean), "final_cm_median": _stat(cm, statistics.median),
        "final_deg_mean": _stat(deg, statistics.fmean), "final_deg_median": _stat(deg, statistics.median),
        "frames_cm_mean": _stat([r["frames_mean_cm"] for r in done], statistics.fmean),
        "frames_deg_mean": _stat([r["frames_mean_deg"] for r in done], statistics.fmean),
        "unreliable": sum(r["status"] == "unreliable" for r in records) / n if n else None,
        "truncated": sum(bool(r.get("truncated")) for r in records) / n if n else None,
        "failed": sum(r["status"] == "error" for r in records) / n if n else None,
        "good": sum(bool(r.get("good")) for r in records) / n if n else None,
        "track_s_median": _stat([r["track_s"] for r in records], statistics.median),
    }


def markdown(results: dict[str, Any]) -> str:
    trackers = list(results["trackers"])
    planner = ", ".join(f"{k}={v}" for k, v in results["planner"].items()) or "defaults"
    lines = [f"# Tracking on robot-less Meta-World futures ({results['num_frames']} frames, seeds {results['seeds']}, "
             f"cameras {', '.join(results['cameras'])}; planner options: {planner})", "",
             "Final-frame part pose error at the grasped part's centre against the ground-truth displacement "
             f"(mean / median over plans that returned a pose; a plan cut short is compared at its last frame); *good*: "
             f"a plan of every frame whose final error is <= {GOOD_CM:g} cm and <= {GOOD_DEG:g} deg; *unrel.*: plans "
             "flagged unreliable; *cut*: plans that stop before the last frame (the part could not be followed); "
             "*failed*: plans that raised; frames: mean error over the planned frames.", ""]
    lines += ["| task | tracker | final cm (mean / med) | final deg (mean / med) | frames cm | frames deg | good | unrel. | "
              "cut | failed | track s (med) |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for task in [*results["tasks"], "all"]:
        for name in trackers:
            s = results["trackers"][name]["per_task"][task] if task != "all" else results["trackers"][name]["overall"]
            label = f"**{task}**" if task == "all" else task
            lines.append(f"| {label} | {name} | {number(s['final_cm_mean'])} / {number(s['final_cm_median'])} | "
                         f"{number(s['final_deg_mean'])} / {number(s['final_deg_median'])} | {number(s['frames_cm_mean'])} | "
                         f"{number(s['frames_deg_mean'])} | {percent(s['good'])} | {percent(s['unreliable'])} | "
                         f"{percent(s['truncated'])} | {percent(s['failed'])} | {number(s['track_s_median'], 3)} |")
    lines += ["", "Per task x camera: median final error, cm / deg (good fraction).", ""]
    header = "| task | " + " | ".join(f"{name} {cam}" for name in trackers for cam in results["cameras"]) + " |"
    lines += [header, "|---|" + "---|" * (len(trackers) * len(results["cameras"]))]
    for task in results["tasks"]:
        cells = []
        for name in trackers:
            for cam in results["cameras"]:
                s = results["trackers"][name]["per_task_camera"][f"{task}/{cam}"]
                cells.append(f"{number(s['final_cm_median'])} / {number(s['final_deg_median'])} ({percent(s['good'])})")
        lines.append(f"| {task} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


# ----------------------------------------------------------------------------------------------------------------------
# command line


def parse_tracker(spec: str) -> tuple[str, dict[str, Any]]:
    """``name`` or ``name:key=value,key=value`` (values are TOML literals; bare words are strings)."""
    name, _, rest = spec.partition(":")
    params: dict[str, Any] = {}
    for item in filter(None, rest.split(",")):
        key, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"tracker parameter '{item}' in '{spec}' must be key=value")
        params[key.strip()] = parse_value(value.strip())
    return name, params


def parse_seeds(text: str) -> list[int]:
    seeds: list[int] = []
    for part in text.split(","):
        lo, sep, hi = part.partition("-")
        seeds.extend(range(int(lo), int(hi) + 1) if sep else [int(lo)])
    return seeds


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("trackers", nargs="+", help="tracker names, optionally name:key=value,... (e.g. oracle)")
    parser.add_argument("--tasks", default=",".join(TASKS), help="comma-separated tasks (default: all 11)")
    parser.add_argument("--cameras", default=",".join(CAMERAS), help="comma-separated cameras")
    parser.add_argument("--seeds", default="30-32", help="seeds, e.g. 30-32 or 30,35 (0-24 are evaluation seeds)")
    parser.add_argument("--num-frames", type=int, default=16, help="future frames of the oracle video")
    parser.add_argument("--out", type=Path, default=Path("runs/tracking-metaworld"), help="output directory")
    parser.add_argument("--cache", type=Path, default=None,
                        help="keep generated episodes (npz) here and reuse them on later runs")
    parser.add_argument("--planner", action="append", default=[], metavar="KEY=VALUE",
                        help="a planner option (PlannerOptions field), e.g. fit_reference=first; repeatable")
    parser.add_argument("--quiet", action="store_true", help="do not print one line per plan")
    args = parser.parse_args(argv)

    registry = load_plugins().registry
    specs = [parse_tracker(s) for s in args.trackers]
    trackers = {spec: registry.get("tracker", name).build(params) for spec, (name, params) in zip(args.trackers, specs)}
    tasks = [t for t in args.tasks.split(",") if t]
    cameras = [c for c in args.cameras.split(",") if c]
    seeds = parse_seeds(args.seeds)
    planner_options = {}
    for item in args.planner:
        key, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"--planner {item!r} must be KEY=VALUE")
        planner_options[key.strip()] = parse_value(value.strip())
    options = PlannerOptions(**planner_options)
    records: dict[str, list[dict[str, Any]]] = {name: [] for name in trackers}
    for ep in episodes(registry, tasks, cameras, seeds, args.num_frames, args.cache):
        for name, tracker in trackers.items():
            tracker.bind_scene(None)  # no ground truth from the scene: oracle trackers read the video's part poses
            r = measure(ep, tracker, options)
            records[name].append(r)
            if not args.quiet:
                detail = (f"{r['final_cm']:6.2f} cm {r['final_deg']:6.2f} deg (moves {r['motion_cm']:.1f} cm "
                          f"{r['motion_deg']:.0f} deg) vis {r['visible_last']:3d}/{r['queries']}"
                          if r["status"] != "error" else r["error"][:90])
                print(f"{ep.task:21s} {ep.camera:8s} {ep.seed:3d} {name:24s} {r['status']:10s} {detail} "
                      f"{1000 * r['track_s']:6.0f} ms", flush=True)

    results: dict[str, Any] = {"tasks": tasks, "cameras": cameras, "seeds": args.seeds, "num_frames": args.num_frames,
                               "planner": planner_options,
                               "good_cm": GOOD_CM, "good_deg": GOOD_DEG, "trackers": {}}
    for name, recs in records.items():
        results["trackers"][name] = {
            "overall": summarise(recs),
            "per_task": {t: summarise([r for r in recs if r["task"] == t]) for t in tasks},
            "per_task_camera": {f"{t}/{c}": summarise([r for r in recs if r["task"] == t and r["camera"] == c])
                                for t in tasks for c in cameras},
            "plans": recs,
        }
    text = markdown(results)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "tracking_metaworld.json").write_text(json.dumps(results, indent=1))
    (args.out / "tracking_metaworld.md").write_text(text)
    print(text)
    print(f"wrote {args.out / 'tracking_metaworld.json'} and {args.out / 'tracking_metaworld.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
