"""Recorded clips (a ``partflow record`` folder) -> part-centred training examples for the video model.

For each clip (frame 0 and N future frames, see ``docs/dataset.md``):

* ``T = ModelConfig.frames`` future frames are taken evenly along the clip: frames ``round(k N / T)``, k = 1..T (the last
  is always the clip's last frame, the goal; ``T`` must not exceed ``N``), see :func:`frame_indices`;
* the crop side is a constant per task x camera: ``margin`` (1.1) times the part's largest extent over all frames of all
  of that task x camera's clips, measured from the frame-0 part's centre (:func:`~partflow_videomodel.views.covering_side`,
  maximised over the clips), see :func:`crop_sides`. It is saved with the model, so inference crops alike;
* frame 0 and the chosen future frames are cropped around the frame-0 part mask (:func:`~partflow_videomodel.views.crop_box`,
  border "shift") and resized to ``size`` pixels, then encoded into five channels with a
  :class:`~partflow_videomodel.normalize.ChannelCodec` (depth relative to the median depth of the cropped frame-0 part).

Task ids are rows of ``ModelConfig.task_names``: the suite's task names (``door-open``), whose sentences are kept
beside them (the generator is handed the sentence). Clips whose frame-0 part mask is empty are skipped (and listed).
Every clip is read with :func:`partflow.dataset.read_clip`, so an unreadable one is a :class:`DatasetError` naming it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from partflow.dataset import list_clips, read_clip
from partflow.errors import DatasetError
from partflow.types import CameraIntrinsics
from partflow_videomodel.config import ModelConfig
from partflow_videomodel.normalize import ChannelCodec
from partflow_videomodel.views import CropBox, covering_side, crop_box, crop_depth, crop_mask, crop_rgb

CROP_MARGIN = 1.1
"""Crop side = this times the part's largest extent over a task x camera's training clips."""
CROP_BORDER = "shift"
"""How a crop box that reaches past the image is placed (see :func:`~partflow_videomodel.views.crop_box`)."""

CropSides = dict[str, dict[str, int]]
"""task name -> camera -> crop side (full-image pixels)."""


def frame_indices(num_future: int, frames: int) -> np.ndarray:
    """Indices (1..N) of ``frames`` future frames spread evenly over a clip's ``num_future`` future frames: ``round(k N /
    T)`` for k = 1..T, so the last one is the clip's last frame."""
    if frames < 1:
        raise ValueError(f"frames must be >= 1, got {frames}")
    if num_future < frames:
        raise DatasetError(f"a clip has {num_future} future frames, fewer than the model's {frames}; record clips with "
                           f"--frames {frames} or more, or train a model with fewer frames")
    k = np.arange(1, frames + 1)
    return np.floor(k * num_future / frames + 0.5).astype(np.int64)


@dataclass
class ClipInfo:
    """What a training example came from."""

    path: str
    task: str
    sentence: str
    camera: str
    seed: int
    num_future: int
    width: int
    height: int


@dataclass
class Example:
    """One clip encoded for the network: ``cond`` (5, S, S) frame 0, ``frames`` (5, T, S, S) the chosen future frames,
    and how they were made (the crop box, its intrinsics and the codec)."""

    cond: torch.Tensor
    frames: torch.Tensor | None
    box: CropBox
    intrinsics: CameraIntrinsics
    codec: ChannelCodec


def encode_frames(rgb: np.ndarray, depth: np.ndarray, masks: np.ndarray, intrinsics: CameraIntrinsics, side: int,
                  config: ModelConfig, mask0: np.ndarray | None = None) -> Example:
    """Crop and encode frames of one clip: ``rgb`` (F, H, W, 3) uint8, ``depth`` (F, H, W) metres, ``masks`` (F, H, W)
    bool with frame 0 first (F = 1 gives only ``cond``). The box is centred on ``mask0`` (default ``masks[0]``)."""
    mask0 = masks[0] if mask0 is None else mask0
    box = crop_box(np.asarray(mask0, dtype=bool), side, size=config.size, border=CROP_BORDER)
    crop_r = crop_rgb(np.asarray(rgb), box)
    crop_d = crop_depth(np.asarray(depth, dtype=np.float32), box)
    crop_m = crop_mask(np.asarray(masks, dtype=bool), box)
    codec = ChannelCodec.from_frame0(crop_d[0], crop_m[0], depth_scale=config.depth_scale)
    x = codec.encode(crop_r, crop_d, crop_m)                                  # (5, F, S, S)
    return Example(cond=x[:, 0].contiguous(), frames=x[:, 1:].contiguous() if x.shape[1] > 1 else None, box=box,
                   intrinsics=box.crop_intrinsics(intrinsics), codec=codec)


def crop_sides(masks_by_clip: Sequence[tuple[str, str, np.ndarray]], margin: float = CROP_MARGIN) -> CropSides:
    """Crop side per task x camera from ``(task, camera, masks (N+1, H, W))`` of the training clips: the largest
    :func:`covering_side` (with ``margin``) over that task x camera's clips."""
    sides: CropSides = {}
    for task, camera, masks in masks_by_clip:
        side = covering_side(np.asarray(masks, dtype=bool), margin=margin)
        per_task = sides.setdefault(task, {})
        per_task[camera] = max(per_task.get(camera, 0), side)
    return {t: dict(sorted(c.items())) for t, c in sorted(sides.items())}


@dataclass
class TrainingData:
    """The encoded examples of a dataset folder and what the model needs to crop alike at inference."""

    config: ModelConfig
    """The model config, with ``task_names``/``num_tasks`` set to the tasks trained on."""
    cond: torch.Tensor
    """(M, 5, S, S) frame 0 of every clip."""
    frames: torch.Tensor
    """(M, 5, T, S, S) the chosen future frames of every clip."""
    task: torch.Tensor
    """(M,) long task rows."""
    clips: list[ClipInfo]
    crop_sides: CropSides
    sentences: dict[str, str]
    """task name -> task sentence (the first clip's)."""
    other_sentences: dict[str, list[str]]
    """task name -> the other sentences its clips were recorded with, sorted (a task worded alike has no entry)."""
    image_sizes: dict[str, dict[str, list[int]]]
    """task name -> camera -> [width, height] of the training frames."""
    skipped: list[str] = field(default_factory=list)
    """Clips left out (their frame-0 part mask is empty), with the reason."""
    data_dir: str = ""
    margin: float = CROP_MARGIN
    reference: torch.Tensor | None = None
    """(M, 5, T, S, S) each clip's retrieved reference (``ModelConfig.reference = "retrieval"``: the nearest other
    clip of its task and camera, moved onto its part; see :mod:`partflow_videomodel.reference`), else None."""

    def __len__(self) -> int:
        return int(self.cond.shape[0])

    def summary(self) -> dict[str, Any]:
        """A JSON-ready description of the training data (saved in the model's ``config.json``)."""
        counts: dict[str, dict[str, int]] = {}
        for c in self.clips:
            counts.setdefault(c.task, {}).setdefault(c.camera, 0)
            counts[c.task][c.camera] += 1
        return {"data_dir": self.data_dir, "clips": len(self.clips),
                "per_task_camera": {t: dict(sorted(v.items())) for t, v in sorted(counts.items())},
                "seeds": sorted({c.seed for c in self.clips}),
                "future_frames_in_clips": sorted({c.num_future for c in self.clips}),
                "crop_margin": self.margin, "skipped": list(self.skipped),
                "files": [c.path for c in self.clips]}


class ClipDataset(torch.utils.data.Dataset):
    """The examples of :class:`TrainingData` as a torch Dataset of ``(cond, frames, task)``."""

    def __init__(self, data: TrainingData) -> None:
        self.data = data

    def __len__(self) -> int:
        return len(self.data)

    def __getitem__(self, i: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        return self.data.cond[i], self.data.frames[i], self.data.task[i]


def load_training_data(data_dir: str | Path, config: ModelConfig, *, sides: CropSides | None = None,
                       margin: float = CROP_MARGIN, progress: bool = False) -> TrainingData:
    """Read every clip under ``data_dir`` and encode it for ``config`` (see the module).

    ``config.task_names`` empty: every task found is trained on (sorted by name); else only those tasks, each of which
    must have clips. ``sides`` (task -> camera -> side) replaces the measured crop sides (resuming a run).
    """
    data_dir = Path(data_dir)
    if not data_dir.is_dir():
        raise DatasetError(f"{data_dir}: dataset folder does not exist")
    wanted = list(config.task_names) or None
    paths = list_clips(data_dir, tasks=wanted)
    if not paths:
        found = sorted({p.parent.parent.name for p in list_clips(data_dir)})
        what = f" of task(s) {', '.join(wanted)} (the folder has {', '.join(found) or 'none'})" if wanted else ""
        raise DatasetError(f"{data_dir}: no clips{what}; expected <task>/<camera>/seed_NNNNN.h5 files as "
                           f"`partflow record --out {data_dir}` writes them")
    if not isinstance(margin, int | float) or not margin >= 1:
        raise ValueError(f"crop margin must be a number >= 1, got {margin!r}")

    # pass 1: validate every clip, find the tasks, the sentences and the crop sides (only masks are kept)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=2 * len(paths), desc=f"read {data_dir.name}", unit="clip", dynamic_ncols=True)
    infos: list[ClipInfo] = []
    masks_by_clip: list[tuple[str, str, np.ndarray]] = []
    sentences: dict[str, str] = {}
    other_sentences: dict[str, set[str]] = {}
    image_sizes: dict[str, dict[str, list[int]]] = {}
    skipped: list[str] = []
    try:
        for path in paths:
            clip = read_clip(path)
            rel = path.relative_to(data_dir).as_posix()
            if (path.parent.parent.name, path.parent.name) != (clip.task, clip.camera):
                raise DatasetError(f"{path}: the file says task {clip.task!r}, camera {clip.camera!r} but lies in "
                                   f"{path.parent.parent.name}/{path.parent.name}/")
            # a task may be worded per seed (the tabletop's pour names a cup or a mug): the first sentence names it,
            # the others are kept beside it so that a generator asked with any of them finds the task
            if clip.sentence and sentences.setdefault(clip.task, clip.sentence) != clip.sentence:
                other_sentences.setdefault(clip.task, set()).add(clip.sentence)
            size = [clip.intrinsics.width, clip.intrinsics.height]
            if image_sizes.setdefault(clip.task, {}).setdefault(clip.camera, size) != size:
                raise DatasetError(f"{path}: frames are {size[0]}x{size[1]}, other {clip.task}/{clip.camera} clips are "
                                   f"{image_sizes[clip.task][clip.camera][0]}x{image_sizes[clip.task][clip.camera][1]}")
            frame_indices(clip.num_frames - 1, config.frames)            # enough future frames?
            if not clip.masks[0].any():
                skipped.append(f"{rel}: the part is not visible in frame 0")
            else:
                infos.append(ClipInfo(path=rel, task=clip.task, sentence=clip.sentence, camera=clip.camera,
                                      seed=clip.seed, num_future=clip.num_frames - 1, width=size[0], height=size[1]))
                masks_by_clip.append((clip.task, clip.camera, clip.masks))
            if bar is not None:
                bar.update(1)
        if not infos:
            raise DatasetError(f"{data_dir}: none of the {len(paths)} clips shows the part in frame 0")
        tasks = sorted({i.task for i in infos}) if wanted is None else wanted
        missing = [t for t in tasks if t not in {i.task for i in infos}]
        if missing:
            raise DatasetError(f"{data_dir}: no usable clips of task(s) {', '.join(missing)}")
        measured = crop_sides(masks_by_clip, margin)
        if config.view == "scene":                                     # the whole frame: the image's longer side
            measured = {t: {c: max(image_sizes[t][c]) for c in cams} for t, cams in measured.items()}
        del masks_by_clip
        if sides is not None:
            absent = [f"{i.task}/{i.camera}" for i in infos if i.camera not in sides.get(i.task, {})]
            if absent:
                raise DatasetError(f"{data_dir}: no crop side is known for {', '.join(sorted(set(absent)))}")
            measured = {t: {c: int(s) for c, s in cams.items()} for t, cams in sides.items()}
        config = dataclasses.replace(config, task_names=tuple(tasks), num_tasks=len(tasks))

        # pass 2: crop and encode the chosen frames (and, for a retrieval-conditioned model, each clip's reference)
        retriever = None
        if config.reference == "retrieval":
            from partflow_videomodel.reference import clip_observation, make_retriever, reference_frames

            retriever = make_retriever(data_dir, config.frames, config.retrieval_options())
        conds, futures, task_ids, references = [], [], [], []
        for info in infos:
            path = data_dir / info.path
            clip = read_clip(path)
            idx = np.concatenate([[0], frame_indices(info.num_future, config.frames)])
            try:
                ex = encode_frames(clip.rgb[idx], clip.depth[idx], clip.masks[idx], clip.intrinsics,
                                   measured[info.task][info.camera], config)
            except ValueError as exc:
                raise DatasetError(f"{path}: cannot make a training example: {exc}") from exc
            if retriever is not None:
                obs = clip_observation(clip.rgb[0], clip.depth[0], clip.intrinsics, clip.world_from_camera, clip.camera)
                try:
                    ref, _ = reference_frames(retriever, obs, info.task, clip.masks[0], measured[info.task][info.camera],
                                              config, exclude=[path])
                except DatasetError as exc:
                    raise DatasetError(f"{path}: no reference for a retrieval-conditioned model: {exc} (it needs at "
                                       "least two clips of every task and camera)") from exc
                references.append(ref)
            conds.append(ex.cond)
            futures.append(ex.frames)
            task_ids.append(config.task_index(info.task))
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return TrainingData(config=config, cond=torch.stack(conds), frames=torch.stack(futures),
                        task=torch.tensor(task_ids, dtype=torch.long), clips=infos, crop_sides=measured,
                        sentences={t: sentences.get(t, "") for t in tasks},
                        other_sentences={t: sorted(other_sentences[t]) for t in tasks if t in other_sentences},
                        image_sizes={t: image_sizes[t] for t in tasks}, skipped=skipped, data_dir=str(data_dir),
                        margin=float(margin), reference=torch.stack(references) if references else None)
