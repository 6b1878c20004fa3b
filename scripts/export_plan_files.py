"""Export a recorded clip (``partflow record``) to the files ``partflow plan --observation`` plans from.

    .venv/bin/python scripts/export_plan_files.py CLIP.h5 --out DIR [--frames 8] [--no-mask] [--tracked-from-suite]

writes ``DIR/observation.npz`` (frame 0 with the clip's part mask of frame 0, the calibration and the sentence) and
``DIR/future.h5`` (frames 0..N of the clip, subsampled evenly to ``--frames`` future frames, with the part masks),
compressed (npz; HDF5 with gzip + shuffle, which packs depth about twice as well), in the format of
docs/observation-files.md. A clip stores the part's masks only; with
``--tracked-from-suite`` the clip's suite (its parameters from the recording's manifest.json) is reset with the clip's
seed, its frame 0 is checked to be the clip's, and the simulator's segmentation of the rigid body that carries the
part becomes ``track_mask`` (what the ``sim-mask`` oracle hands the tracker). Regenerates ``examples/plan-from-files/``:

    MUJOCO_GL=egl .venv/bin/partflow record --suite metaworld --tasks door-open --cameras corner --seeds 100 \\
        --out /tmp/plan-files-clip
    MUJOCO_GL=egl .venv/bin/python scripts/export_plan_files.py \\
        /tmp/plan-files-clip/door-open/corner/seed_00100.h5 --frames 8 --tracked-from-suite --out examples/plan-from-files
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from partflow.config import resolve_config
from partflow.errors import DatasetError, PartflowError
from partflow.observation_files import write_observation_file
from partflow.video_files import VideoFile, observation_of, read_video_file, write_video_file


def subsample(video: VideoFile, frames: int) -> VideoFile:
    """``video`` with frames 0..last evenly subsampled to ``frames`` future frames (0 or more than it has: all)."""
    last = video.num_frames - 1
    if frames <= 0 or frames >= last:
        return video
    index = np.round(np.linspace(0, last, frames + 1)).astype(int)
    masks = None if video.masks is None else video.masks[index]
    return replace(video, rgb=video.rgb[index], depth=video.depth[index], masks=masks)


def suite_params(clip: Path, suite: str) -> dict:
    """The suite parameters the clip was recorded with (ROOT/manifest.json, ROOT = three folders up), else {}."""
    manifest = clip.resolve().parents[2] / "manifest.json"
    if not manifest.is_file():
        return {}
    data = json.loads(manifest.read_text())
    return dict(data.get("suite_params", {})) if data.get("suite") == suite else {}


def tracked_region(video: VideoFile, clip: Path) -> np.ndarray:
    """The simulator's mask of the body that carries the part in the clip's frame 0 (reset with the clip's seed)."""
    from partflow.plugins import load_plugins

    info = video.clip
    if not info:
        raise DatasetError(f"{clip}: --tracked-from-suite needs a partflow record clip (suite, task, camera, seed)")
    registry = load_plugins().registry
    config = resolve_config({"suite": {"name": info["suite"], **suite_params(clip, str(info["suite"]))}}, registry)
    with config.build(registry, "suite") as suite, suite.make_scene(str(info["task"])) as scene:
        scene.reset(int(info["seed"]))
        observation = scene.observe(str(info["camera"]))
        tracked = np.isin(observation.segmentation, scene.tracked_ids())
    if not np.array_equal(observation.rgb, video.rgb[0]):
        raise DatasetError(f"{clip}: the suite's frame 0 (seed {info['seed']}) is not the clip's; the tracked region "
                           "cannot be taken from it (recorded with other suite parameters?)")
    return tracked


def export(clip: Path, out: Path, frames: int, with_mask: bool = True,
           tracked_from_suite: bool = False) -> tuple[Path, Path]:
    """Write ``out/observation.npz`` and ``out/future.h5`` from ``clip``; returns both paths."""
    video = read_video_file(clip)
    item = observation_of(video, 0, with_mask=with_mask)
    if tracked_from_suite and item.part_mask is not None:
        item.track_mask = tracked_region(video, clip) | item.part_mask
    where = "/".join(str(video.clip[k]) for k in ("suite", "task", "camera")) if video.clip else clip.name
    seed = f" seed {video.clip['seed']}" if video.clip else ""
    item.source = (f"frame 0 of the clip {where}{seed} ({video.source}); part_mask: the clip's mask of frame 0"
                   + ("; track_mask: the simulator's segmentation of the part's body" if item.track_mask is not None
                      else ""))
    future = replace(subsample(video, frames), source=f"{video.source}, clip {where}{seed}")
    return (write_observation_file(out / "observation.npz", item), write_video_file(out / "future.h5", future))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("clip", type=Path, help="a clip written by partflow record (.h5)")
    parser.add_argument("--out", type=Path, required=True, help="folder for observation.npz and future.h5")
    parser.add_argument("--frames", type=int, default=0, help="future frames kept in future.h5 (0: all)")
    parser.add_argument("--no-mask", action="store_true", help="leave the part mask out of observation.npz")
    parser.add_argument("--tracked-from-suite", action="store_true",
                        help="add track_mask: the part's body, from the clip's suite reset with its seed")
    args = parser.parse_args(argv)
    try:
        paths = export(args.clip, args.out, args.frames, with_mask=not args.no_mask,
                       tracked_from_suite=args.tracked_from_suite)
    except PartflowError as exc:
        print(f"error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 2
    for path in paths:
        print(f"wrote {path} ({path.stat().st_size / 1000:.0f} kB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
