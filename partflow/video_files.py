"""Recorded RGBD videos on disk (the ``recorded`` video generator's input) and exporting clips to files.

A video file is either a clip written by ``partflow record`` (HDF5, docs/dataset.md; read with
:func:`partflow.dataset.read_clip`) or an npz/HDF5 file with the observation file's fields, one frame more per
array (docs/observation-files.md): ``rgb`` (N+1, H, W, 3) uint8, ``depth`` (N+1, H, W) float metres, the intrinsics
``fx``, ``fy``, ``cx``, ``cy``, ``width``, ``height``, ``world_from_camera`` (4, 4), optional ``masks`` (N+1, H, W)
bool (the part in each frame) and optional text ``sentence``, ``source``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from partflow.errors import DatasetError, InputError, InputFileError
from partflow.file_fields import (
    FORMAT_VERSION,
    check_version,
    depth_field,
    file_kind,
    intrinsics_field,
    mask_field,
    pose_field,
    read_fields,
    require,
    rgb_field,
    text_field,
)
from partflow.observation_files import ObservationFile, write_fields
from partflow.types import CameraIntrinsics, Observation

VIDEO_REQUIRED = ("rgb", "depth", "fx", "fy", "cx", "cy", "width", "height", "world_from_camera")
VIDEO_OPTIONAL = ("masks", "sentence", "source", "format_version")
VIDEO_FIELDS = VIDEO_REQUIRED + VIDEO_OPTIONAL
CLIP_ATTRIBUTES = ("suite", "task", "seed")
"""Attributes that mark an HDF5 file as a ``partflow record`` clip (read with the clip reader)."""


@dataclass
class VideoFile:
    """Frames 0..N of a recorded RGBD video read from a file. ``source`` says what made the frames (a clip's
    ``source`` attribute, e.g. ``oracle-rollout (oracle)``, or the npz's ``source``; '' when the file does not say);
    ``clip`` names the episode of a ``partflow record`` clip (suite, task, camera, seed), empty otherwise."""

    rgb: np.ndarray
    depth: np.ndarray
    intrinsics: CameraIntrinsics
    world_from_camera: np.ndarray
    masks: np.ndarray | None
    source: str
    sentence: str
    path: Path
    clip: dict[str, str | int]

    @property
    def num_frames(self) -> int:
        return int(self.rgb.shape[0])


def _is_clip(path: Path) -> bool:
    import h5py

    try:
        with h5py.File(path, "r") as f:
            return all(a in f.attrs for a in CLIP_ATTRIBUTES)
    except OSError as exc:
        raise InputFileError(str(path), "", f"cannot read the HDF5 file, it is truncated or corrupt ({exc})") from None


def read_video_file(path: str | Path) -> VideoFile:
    """Read and check a video file (a ``partflow record`` clip, or npz/HDF5 with the video fields)."""
    path = Path(path)
    if file_kind(path) == "hdf5" and _is_clip(path):
        from partflow.dataset import read_clip

        try:
            clip = read_clip(path)
        except DatasetError as exc:
            raise InputFileError(str(path), "", f"not a valid partflow record clip: {exc}") from None
        return VideoFile(clip.rgb, clip.depth, clip.intrinsics, clip.world_from_camera, clip.masks, clip.source,
                         clip.sentence, path, {"suite": clip.suite, "task": clip.task, "camera": clip.camera,
                                               "seed": clip.seed})
    return _read_field_video(path)


def _read_field_video(path: Path) -> VideoFile:
    fields = read_fields(path)
    check_version(path, fields)
    unknown = sorted(set(fields) - set(VIDEO_FIELDS))
    if unknown:
        raise InputFileError(str(path), unknown[0], f"is not a field of a video file (unknown: {', '.join(unknown)});"
                                                    f" the known fields are {', '.join(VIDEO_FIELDS)}")
    rgb = rgb_field(path, "rgb", require(path, fields, "rgb", VIDEO_FIELDS), ndim=4)
    if rgb.shape[0] < 2:
        raise InputFileError(str(path), "rgb", f"holds {rgb.shape[0]} frame; a video needs frame 0 and at least "
                                               "one future frame")
    depth = depth_field(path, "depth", require(path, fields, "depth", VIDEO_FIELDS), rgb.shape[:3])
    h, w = rgb.shape[1:3]
    intrinsics = intrinsics_field(path, fields, w, h, VIDEO_FIELDS)
    pose = pose_field(path, "world_from_camera", require(path, fields, "world_from_camera", VIDEO_FIELDS))
    masks = mask_field(path, "masks", fields["masks"], rgb.shape[:3]) if "masks" in fields else None
    return VideoFile(rgb, depth, intrinsics, pose, masks, text_field(path, fields, "source"),
                     text_field(path, fields, "sentence"), path, {})


def write_video_file(path: str | Path, video: VideoFile) -> Path:
    """Write ``video``'s frames as a video file (compressed npz, or HDF5 for ``.h5``/``.hdf5``), atomically."""
    path = Path(path)
    k = video.intrinsics
    fields: dict[str, np.ndarray] = {
        "format_version": np.asarray(FORMAT_VERSION), "rgb": video.rgb,
        "depth": np.nan_to_num(video.depth.astype(np.float32), nan=0.0),
        "fx": np.asarray(k.fx), "fy": np.asarray(k.fy), "cx": np.asarray(k.cx), "cy": np.asarray(k.cy),
        "width": np.asarray(k.width), "height": np.asarray(k.height),
        "world_from_camera": np.asarray(video.world_from_camera, dtype=np.float64)}
    if video.masks is not None:
        fields["masks"] = np.asarray(video.masks, dtype=bool)
    for name, text in (("sentence", video.sentence), ("source", video.source)):
        if text:
            fields[name] = np.asarray(text)
    write_fields(path, fields)
    return path


def observation_of(video: VideoFile, frame: int = 0, *, with_mask: bool = True) -> ObservationFile:
    """Frame ``frame`` of a recorded video as an observation file (its mask as the part mask when ``with_mask`` and
    the video has masks): how a clip is exported to files (scripts/export_plan_files.py)."""
    if not 0 <= frame < video.num_frames:
        raise InputError(f"frame {frame} is outside the video's 0..{video.num_frames - 1}")
    observation = Observation(rgb=video.rgb[frame], depth=video.depth[frame], intrinsics=video.intrinsics,
                              world_from_camera=video.world_from_camera, camera=str(video.clip.get("camera", "")))
    mask = video.masks[frame] if with_mask and video.masks is not None else None
    source = f"frame {frame} of {video.path.name}" + (f" ({video.source})" if video.source else "")
    return ObservationFile(observation, mask, None, video.sentence, source)
