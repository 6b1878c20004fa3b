"""Training examples for text-seg: frames with their ground-truth part mask and, where known, the tracked body's mask.

Two sources:

* the suite itself (:func:`suite_examples`): each task x camera x seed is reset and frame 0 rendered with the
  simulator's segmentation, which gives both the part (``Scene.part_ids``) and the body the tracker follows
  (``Scene.tracked_ids``, united with the part as ``sim-mask`` returns it). Recorded clips hold only the part's mask,
  hence this step;
* recorded clips (:func:`clip_examples`, ``partflow record``): later frames of each demonstration, the part moved
  (the scenes a replan sees), with the part's mask only (the track channel is not trained on them); optionally only
  the first clips (lowest seeds) of each task x camera, for a big folder.

Several suites' examples are joined with :meth:`Examples.concat`; :func:`dedupe` drops repeated frames (a suite whose
frame 0 does not depend on the seed, as Franka Kitchen's, gives the same picture for every seed).

The evaluation seeds (0-24) and the held-out seg-report seeds (25-29) are refused: they are never read for training.
Examples are stored at the net's resolution: RGB uint8, depth float16 (raw metres), soft masks uint8 (area fraction
x 255).
"""

from __future__ import annotations

from collections.abc import Collection, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from partflow.errors import ConfigError, DatasetError

FORBIDDEN_SEEDS = range(0, 30)
"""0-24: partflow eval's seeds; 25-29: seg-report's held-out seeds."""


@dataclass
class Examples:
    """N examples at the net's resolution, with the task and source of each."""

    rgb: np.ndarray          # (N, h, w, 3) uint8
    depth: np.ndarray        # (N, h, w) float16 metres, 0 = none
    part: np.ndarray         # (N, h, w) uint8 soft mask (x255)
    track: np.ndarray        # (N, h, w) uint8 soft mask (x255)
    has_track: np.ndarray    # (N,) bool: whether ``track`` is known
    suites: list[str]
    tasks: list[str]
    sources: list[str]

    def __len__(self) -> int:
        return len(self.tasks)

    @staticmethod
    def concat(parts: Sequence[Examples]) -> Examples:
        parts = [p for p in parts if len(p)]
        if not parts:
            raise DatasetError("no training example was found")
        return Examples(*(np.concatenate([getattr(p, k) for p in parts])
                          for k in ("rgb", "depth", "part", "track", "has_track")),
                        [s for p in parts for s in p.suites], [t for p in parts for t in p.tasks],
                        [s for p in parts for s in p.sources])


def check_training_seeds(seeds: Collection[int]) -> None:
    bad = sorted(int(s) for s in seeds if int(s) in FORBIDDEN_SEEDS)
    if bad:
        raise ConfigError(f"seeds {bad} are evaluation (0-24) or held-out seg-report (25-29) seeds and are never used "
                          "for training text-seg; use seeds from 100 on")


def shrink(image: np.ndarray, height: int, width: int) -> np.ndarray:
    """Area-average an ``H x W [x C]`` array to ``height x width`` (float32)."""
    import torch

    from partflow_textseg.model import resize

    a = np.asarray(image, dtype=np.float32)
    t = torch.from_numpy(a[None, None] if a.ndim == 2 else np.ascontiguousarray(a.transpose(2, 0, 1))[None])
    out = resize(t, height, width)[0].numpy()
    return out[0] if a.ndim == 2 else out.transpose(1, 2, 0)


def shrink_depth(depth: np.ndarray, height: int, width: int) -> np.ndarray:
    """Depth shrunk over valid pixels only (a missing pixel does not pull its neighbours to 0)."""
    d = np.asarray(depth, np.float32)
    ok = (np.isfinite(d) & (d > 0)).astype(np.float32)
    num = shrink(np.where(ok > 0, d, 0.0), height, width)
    den = shrink(ok, height, width)
    return np.where(den > 0.25, num / np.maximum(den, 1e-6), 0.0).astype(np.float16)


def make_example(rgb: np.ndarray, depth: np.ndarray, part: np.ndarray, track: np.ndarray | None,
                 height: int, width: int) -> tuple[np.ndarray, ...]:
    """One example's arrays at the net's resolution."""
    small_rgb = np.clip(np.rint(shrink(rgb, height, width)), 0, 255).astype(np.uint8)
    small_part = np.rint(shrink(part.astype(np.float32), height, width) * 255).astype(np.uint8)
    small_track = (np.rint(shrink(track.astype(np.float32), height, width) * 255).astype(np.uint8)
                   if track is not None else np.zeros_like(small_part))
    return small_rgb, shrink_depth(depth, height, width), small_part, small_track


def _pack(rows: list[tuple], suites: list[str], tasks: list[str], sources: list[str], has: list[bool]) -> Examples:
    if not rows:
        return Examples(np.zeros((0, 1, 1, 3), np.uint8), np.zeros((0, 1, 1), np.float16),
                        np.zeros((0, 1, 1), np.uint8), np.zeros((0, 1, 1), np.uint8), np.zeros(0, bool), [], [], [])
    return Examples(np.stack([r[0] for r in rows]), np.stack([r[1] for r in rows]), np.stack([r[2] for r in rows]),
                    np.stack([r[3] for r in rows]), np.asarray(has, bool), suites, tasks, sources)


def ground_truth(scene, observation) -> tuple[np.ndarray, np.ndarray]:
    """The part mask and the tracked-body mask (part included) of ``observation`` from the scene's segmentation."""
    if observation.segmentation is None:
        raise DatasetError(f"camera '{observation.camera}' gives no segmentation; cannot label it")
    part = np.isin(observation.segmentation, scene.part_ids())
    track = np.isin(observation.segmentation, scene.tracked_ids()) | part
    return part, track


def suite_examples(suite, suite_name: str, seeds: Collection[int], height: int, width: int,
                   tasks: Collection[str] = (), cameras: Collection[str] = (), progress: bool = True) -> Examples:
    """Frame 0 of every task x camera x seed of a built ``suite`` with its part and tracked-body masks."""
    check_training_seeds(seeds)
    rows, suites, names, sources, has = [], [], [], [], []
    todo = [t for t in suite.tasks if not tasks or t in tasks]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(todo) * len(seeds), desc=f"label {suite_name} frames", unit="reset", dynamic_ncols=True)
    try:
        for task in todo:
            scene = suite.make_scene(task)
            try:
                for seed in seeds:
                    scene.reset(int(seed))
                    for camera in scene.cameras:
                        if cameras and camera not in cameras:
                            continue
                        obs = scene.observe(camera)
                        part, track = ground_truth(scene, obs)
                        if not part.any():
                            continue
                        rows.append(make_example(obs.rgb, obs.depth, part, track, height, width))
                        suites.append(suite_name)
                        names.append(task)
                        sources.append(f"{suite_name}/{task}/{camera}/seed {seed}/frame 0")
                        has.append(True)
                    if bar is not None:
                        bar.update(1)
            finally:
                scene.close()
    finally:
        if bar is not None:
            bar.close()
    return _pack(rows, suites, names, sources, has)


def first_clips(paths: Sequence[Path], per_camera: int) -> list[Path]:
    """The first ``per_camera`` clips (in sorted order: lowest seeds first) of each ``<task>/<camera>`` folder of
    ``paths``; ``0`` keeps every clip."""
    if per_camera <= 0:
        return list(paths)
    kept: dict[Path, int] = {}
    out = []
    for path in sorted(paths):
        if kept.get(path.parent, 0) < per_camera:
            kept[path.parent] = kept.get(path.parent, 0) + 1
            out.append(path)
    return out


def clip_examples(data_dir: str | Path, height: int, width: int, frames: Sequence[int] = (4, 8, 12, 16),
                  tasks: Collection[str] = (), progress: bool = True, per_camera: int = 0) -> Examples:
    """Frames ``frames`` of the recorded clips under ``data_dir`` (part mask only; with ``per_camera`` > 0 only the
    first that many of each task x camera); clips of forbidden seeds are refused."""
    from partflow.dataset import list_clips, read_clip, read_clip_header

    paths = first_clips(list_clips(Path(data_dir)), per_camera)
    if not paths:
        raise DatasetError(f"{data_dir} holds no recorded clip (<task>/<camera>/seed_*.h5)")
    rows, suites, names, sources, has = [], [], [], [], []
    bar = paths
    if progress:
        from tqdm import tqdm

        bar = tqdm(paths, desc="read clips", unit="clip", dynamic_ncols=True)
    for path in bar:
        header = read_clip_header(path)
        seed = int(header["seed"])
        check_training_seeds([seed])
        if tasks and header["task"] not in tasks:
            continue
        clip = read_clip(path)
        for t in frames:
            if t >= clip.num_frames or not clip.masks[t].any():
                continue
            rows.append(make_example(clip.rgb[t], clip.depth[t], clip.masks[t], None, height, width))
            suites.append(str(clip.suite))
            names.append(str(clip.task))
            sources.append(f"{path}#frame {t}")
            has.append(False)
    return _pack(rows, suites, names, sources, has)


def dedupe(ex: Examples) -> Examples:
    """``ex`` without repeated frames: a frame whose suite, task, image, depth and masks equal an earlier one's is
    dropped (the first, with its source, is kept)."""
    import hashlib

    seen: set[str] = set()
    keep = []
    for i in range(len(ex)):
        h = hashlib.sha256(f"{ex.suites[i]}/{ex.tasks[i]}/{bool(ex.has_track[i])}".encode())
        for a in (ex.rgb, ex.depth, ex.part, ex.track):
            h.update(np.ascontiguousarray(a[i]).tobytes())
        if h.hexdigest() not in seen:
            seen.add(h.hexdigest())
            keep.append(i)
    if len(keep) == len(ex):
        return ex
    k = np.asarray(keep, int)
    return Examples(ex.rgb[k], ex.depth[k], ex.part[k], ex.track[k], ex.has_track[k], [ex.suites[i] for i in keep],
                    [ex.tasks[i] for i in keep], [ex.sources[i] for i in keep])
