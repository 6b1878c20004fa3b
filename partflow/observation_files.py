"""Observation files: one RGBD frame from a calibrated camera, with an optional part mask, on disk (npz or HDF5).

What ``partflow plan --observation FILE`` plans on, with no simulator. The format (docs/observation-files.md):

* ``rgb`` (H, W, 3) uint8; ``depth`` (H, W) float metres (0 or NaN = no measurement);
* ``fx``, ``fy``, ``cx``, ``cy`` (pixels), ``width``, ``height`` (the image size): pinhole intrinsics;
* ``world_from_camera`` (4, 4): the camera-to-world transform, OpenCV camera axes (+z forward, +y down);
* optional ``part_mask`` (H, W) bool: the part to hold (the ``file-mask`` segmenter returns it), ``track_mask``
  (H, W) bool: a larger region that moves rigidly with it; optional text ``sentence``, ``camera``, ``source``;
  optional ``format_version`` (1).

In an npz file every field is a member (scalars and text as 0-d arrays); in an HDF5 file arrays are root datasets and
scalars and text may be datasets or root attributes. Nothing is unpickled. Every problem is an
:class:`~partflow.errors.InputFileError` naming the file and the field (:class:`~partflow.errors.DepthUnitsError` for
depth in millimetres).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from partflow.errors import InputError, InputFileError
from partflow.file_fields import (
    FORMAT_VERSION,
    check_version,
    depth_field,
    intrinsics_field,
    mask_field,
    pose_field,
    read_fields,
    require,
    rgb_field,
    text_field,
)
from partflow.types import Observation, PartMask

REQUIRED_FIELDS = ("rgb", "depth", "fx", "fy", "cx", "cy", "width", "height", "world_from_camera")
OPTIONAL_FIELDS = ("part_mask", "track_mask", "sentence", "camera", "source", "format_version")
KNOWN_FIELDS = REQUIRED_FIELDS + OPTIONAL_FIELDS


@dataclass
class ObservationFile:
    """An observation read from (or to be written to) a file, with the file's optional mask and text."""

    observation: Observation
    part_mask: np.ndarray | None = None
    track_mask: np.ndarray | None = None
    sentence: str = ""
    source: str = ""
    path: Path | None = None

    def mask(self) -> PartMask | None:
        """The file's part mask as a :class:`PartMask` (with its tracked region), or None when it has none."""
        if self.part_mask is None:
            return None
        where = self.path.name if self.path is not None else "file"
        return PartMask(mask=self.part_mask, source=f"file-mask ({where})", track_mask=self.track_mask)


def read_observation_file(path: str | Path) -> ObservationFile:
    """Read and check an observation file (npz or HDF5, told apart by content); InputFileError on any problem."""
    path = Path(path)
    fields = read_fields(path)
    check_version(path, fields)
    unknown = sorted(set(fields) - set(KNOWN_FIELDS))
    if unknown:
        raise InputFileError(str(path), unknown[0], f"is not a field of an observation file (unknown: "
                                                    f"{', '.join(unknown)}); the known fields are "
                                                    f"{', '.join(KNOWN_FIELDS)}")
    rgb = rgb_field(path, "rgb", require(path, fields, "rgb", KNOWN_FIELDS), ndim=3)
    shape = rgb.shape[:2]
    depth = depth_field(path, "depth", require(path, fields, "depth", KNOWN_FIELDS), shape)
    intrinsics = intrinsics_field(path, fields, shape[1], shape[0], KNOWN_FIELDS)
    pose = pose_field(path, "world_from_camera", require(path, fields, "world_from_camera", KNOWN_FIELDS))
    masks = {name: mask_field(path, name, fields[name], shape) if name in fields else None
             for name in ("part_mask", "track_mask")}
    try:
        observation = Observation(rgb=rgb, depth=depth, intrinsics=intrinsics, world_from_camera=pose,
                                  camera=text_field(path, fields, "camera") or "file")
    except InputError as exc:
        raise InputFileError(str(path), "", f"not a valid observation: {exc}") from None
    return ObservationFile(observation, masks["part_mask"], masks["track_mask"], text_field(path, fields, "sentence"),
                           text_field(path, fields, "source"), path)


def observation_fields(item: ObservationFile) -> dict[str, np.ndarray]:
    """The fields :func:`write_observation_file` stores for ``item`` (optional ones only when set)."""
    obs = item.observation
    k = obs.intrinsics
    fields: dict[str, np.ndarray] = {
        "format_version": np.asarray(FORMAT_VERSION), "rgb": obs.rgb,
        "depth": np.nan_to_num(obs.depth.astype(np.float32), nan=0.0),
        "fx": np.asarray(k.fx), "fy": np.asarray(k.fy), "cx": np.asarray(k.cx), "cy": np.asarray(k.cy),
        "width": np.asarray(k.width), "height": np.asarray(k.height),
        "world_from_camera": np.asarray(obs.world_from_camera, dtype=np.float64)}
    for name in ("part_mask", "track_mask"):
        value = getattr(item, name)
        if value is not None:
            fields[name] = np.asarray(value, dtype=bool)
    for name, text in (("sentence", item.sentence), ("camera", obs.camera), ("source", item.source)):
        if text:
            fields[name] = np.asarray(text)
    return fields


def write_observation_file(path: str | Path, item: ObservationFile) -> Path:
    """Write ``item`` atomically: compressed npz, or HDF5 when ``path`` ends in ``.h5``/``.hdf5``. Returns ``path``.

    The file reads back with :func:`read_observation_file` to the same arrays (NaN depth is stored as 0)."""
    path = Path(path)
    fields = observation_fields(item)
    if item.part_mask is not None and item.part_mask.shape != item.observation.shape:
        raise InputFileError(str(path), "part_mask", f"has shape {item.part_mask.shape}, the image "
                                                     f"{item.observation.shape}")
    write_fields(path, fields)
    return path


def write_fields(path: Path, fields: dict[str, np.ndarray]) -> None:
    """Write named fields atomically (a temporary sibling, then a rename): npz, or HDF5 for ``.h5``/``.hdf5``
    (arrays as gzip-compressed datasets, scalars and text as root attributes)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        if path.suffix.lower() in (".h5", ".hdf5"):
            _write_hdf5(tmp, fields)
        else:
            with tmp.open("wb") as f:
                np.savez_compressed(f, **fields)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def _write_hdf5(path: Path, fields: dict[str, np.ndarray]) -> None:
    import h5py

    with h5py.File(path, "w") as f:
        for name, value in fields.items():
            array = np.asarray(value)
            if array.ndim == 0:
                f.attrs[name] = array.item()
            else:
                f.create_dataset(name, data=array, compression="gzip", shuffle=True)
