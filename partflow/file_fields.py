"""Reading the named fields of an npz or HDF5 file and checking each one (observation and video files).

:func:`read_fields` opens either format (told apart by their first bytes, not by the file's name) into one flat
``{name: ndarray}`` dict: npz members, or an HDF5 file's root datasets and root attributes. Nothing is ever unpickled:
npz files are read with ``allow_pickle=False`` and HDF5 members of object, string, reference, opaque or compound type
are refused by their stored type before their values are read (string *attributes* are read as text).

The ``*_field`` checkers turn one raw field into what partflow's types take, or raise an
:class:`~partflow.errors.InputFileError` (:class:`~partflow.errors.DepthUnitsError` for millimetres) that names the
file and the field and says how to fix it. The format is documented in docs/observation-files.md.
"""

from __future__ import annotations

import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from partflow.errors import DepthUnitsError, InputError, InputFileError
from partflow.types import CameraIntrinsics, check_pose

NPZ_MAGIC = b"PK\x03\x04"
HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"
INTRINSICS_FIELDS = ("fx", "fy", "cx", "cy", "width", "height")
MILLIMETRE_MEDIAN_M = 20.0
"""A depth whose median valid value exceeds this many 'metres' is taken for millimetres (a room is a few metres)."""
FORMAT_VERSION = 1
"""Version of the observation/video file format; a file without ``format_version`` is read as this one."""


def file_kind(path: Path) -> str:
    """``"npz"`` or ``"hdf5"`` from the file's first bytes; an InputFileError for a missing or other file."""
    if not path.exists():
        raise InputFileError(str(path), "", "file does not exist")
    if not path.is_file():
        raise InputFileError(str(path), "", "is not a file (pass an .npz or .h5 file)")
    try:
        with path.open("rb") as f:
            head = f.read(8)
    except OSError as exc:
        raise InputFileError(str(path), "", f"cannot be read ({exc.strerror or exc})") from None
    if head.startswith(NPZ_MAGIC):
        return "npz"
    if head.startswith(HDF5_MAGIC):
        return "hdf5"
    hint = " (a single .npy array? save named fields with np.savez_compressed)" if head.startswith(b"\x93NUMPY") else ""
    raise InputFileError(str(path), "", f"is neither an npz (zip) nor an HDF5 file{hint}; see docs/observation-files.md")


def read_fields(path: str | Path) -> dict[str, np.ndarray]:
    """Every field of an npz or HDF5 file as arrays (strings as 0-d ``str`` arrays); corrupt files and stored Python
    objects are InputFileErrors."""
    path = Path(path)
    kind = file_kind(path)
    try:
        return _read_npz(path) if kind == "npz" else _read_hdf5(path)
    except InputFileError:
        raise
    except (OSError, ValueError, EOFError, KeyError, RuntimeError, TypeError, zipfile.BadZipFile) as exc:
        raise InputFileError(str(path), "", f"cannot read the {kind} file, it is truncated or corrupt "
                                            f"({type(exc).__name__}: {exc}); write it again") from exc


def _read_npz(path: Path) -> dict[str, np.ndarray]:
    out: dict[str, np.ndarray] = {}
    with np.load(path, allow_pickle=False) as data:
        for name in data.files:
            try:
                out[name] = data[name]
            except ValueError as exc:
                if "allow_pickle" not in str(exc):
                    raise
                raise InputFileError(str(path), name, "is stored as a Python object (a pickle), which partflow never "
                                                      "loads; save it as a numeric array or a plain string") from None
    return out


def _read_hdf5(path: Path) -> dict[str, np.ndarray]:
    import h5py

    out: dict[str, np.ndarray] = {}
    with h5py.File(path, "r") as f:
        for name, node in f.items():
            if not isinstance(node, h5py.Dataset):
                raise InputFileError(str(path), name, "is an HDF5 group; the fields of a file are root datasets")
            if node.dtype.kind not in "biuf":
                raise InputFileError(str(path), name, f"is stored as {node.dtype} (not numbers); store numbers as "
                                                      "numeric datasets and text as attributes")
            out[name] = node[()]
        for name, value in f.attrs.items():
            if name in out:
                raise InputFileError(str(path), name, "is both a dataset and an attribute; keep one")
            out[name] = _attribute(path, name, value)
    return out


def _attribute(path: Path, name: str, value: Any) -> np.ndarray:
    if isinstance(value, bytes):
        try:
            value = value.decode("utf-8")
        except UnicodeDecodeError:
            raise InputFileError(str(path), name, "is binary data, not UTF-8 text") from None
    if isinstance(value, str):
        return np.asarray(value)
    array = np.asarray(value)
    if array.dtype.kind not in "biuf":
        raise InputFileError(str(path), name, f"attribute is stored as {array.dtype}; use a number or text")
    return array


def require(path: str | Path, fields: dict[str, np.ndarray], name: str, known: tuple[str, ...]) -> np.ndarray:
    """``fields[name]``, or an InputFileError that lists the fields such a file holds."""
    if name not in fields:
        have = ", ".join(sorted(fields)) or "nothing"
        raise InputFileError(str(path), name, f"is missing; the file holds {have}; the known fields are "
                                              f"{', '.join(known)} (docs/observation-files.md)")
    return fields[name]


def check_version(path: str | Path, fields: dict[str, np.ndarray]) -> None:
    """An optional ``format_version`` field must be a known version."""
    if "format_version" in fields:
        version = scalar_field(path, "format_version", fields["format_version"], integer=True)
        if version != FORMAT_VERSION:
            raise InputFileError(str(path), "format_version", f"is {version}; this partflow reads version "
                                                              f"{FORMAT_VERSION} (upgrade partflow?)")


def scalar_field(path: str | Path, name: str, value: np.ndarray, *, integer: bool = False) -> float | int:
    """One finite number (a 0-d or one-element numeric array)."""
    array = np.asarray(value)
    if array.size != 1 or array.dtype.kind not in "iuf":
        raise InputFileError(str(path), name, f"must be one number, got a {array.dtype} array of shape {array.shape}")
    number = array.reshape(()).item()
    if not np.isfinite(number):
        raise InputFileError(str(path), name, f"must be finite, got {number}")
    if integer:
        if float(number) != int(number):
            raise InputFileError(str(path), name, f"must be a whole number, got {number}")
        return int(number)
    return float(number)


def text_field(path: str | Path, fields: dict[str, np.ndarray], name: str) -> str:
    """An optional one-line text field ('' when absent)."""
    if name not in fields:
        return ""
    array = np.asarray(fields[name])
    if array.ndim != 0 or array.dtype.kind not in "US":
        raise InputFileError(str(path), name, f"must be text (a plain string), got a {array.dtype} array of shape "
                                              f"{array.shape}")
    text = array.item()
    text = text.decode("utf-8", errors="replace") if isinstance(text, bytes) else str(text)
    if "\n" in text:
        raise InputFileError(str(path), name, "must be one line of text")
    return text


def rgb_field(path: str | Path, name: str, value: np.ndarray, ndim: int) -> np.ndarray:
    """Colour image(s) ``(H, W, 3)`` (ndim 3) or ``(N, H, W, 3)`` (ndim 4), uint8."""
    array = np.asarray(value)
    if array.ndim != ndim:
        want = "(H, W, 3): one frame" if ndim == 3 else "(N, H, W, 3): frames 0..N"
        extra = ("; a video belongs to the `recorded` video generator (video_generator.path)"
                 if ndim == 3 and array.ndim == 4 else "")
        raise InputFileError(str(path), name, f"must have shape {want}, got {array.shape}{extra}")
    if array.shape[-1] == 4:
        raise InputFileError(str(path), name, f"has 4 channels (RGBA?), shape {array.shape}; keep rgb[..., :3]")
    if array.shape[-1] != 3:
        raise InputFileError(str(path), name, f"must have 3 colour channels (RGB) last, got shape {array.shape}")
    if array.dtype != np.uint8:
        hint = ("; floats in [0, 1]? save (rgb * 255).round().astype(np.uint8)" if array.dtype.kind == "f" else
                "; save it as uint8 (0-255)")
        raise InputFileError(str(path), name, f"must be uint8, got {array.dtype}{hint}")
    return array


def depth_field(path: str | Path, name: str, value: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """Metric z-depth of ``shape`` as float32; 0 or NaN = no measurement (NaN becomes 0). Integer depth and a median
    beyond :data:`MILLIMETRE_MEDIAN_M` are a :class:`DepthUnitsError` (millimetres)."""
    array = np.asarray(value)
    if array.dtype.kind in "iu":
        raise DepthUnitsError(str(path), name, f"is {array.dtype}: an integer depth image looks like millimetres (a "
                                               "raw sensor frame); partflow reads metres: save "
                                               "depth.astype(np.float32) / 1000")
    if array.dtype.kind != "f":
        raise InputFileError(str(path), name, f"must be float32 metres, got {array.dtype}")
    if array.shape != tuple(shape):
        raise InputFileError(str(path), name, f"has shape {array.shape} but the rgb needs {tuple(shape)} (one depth "
                                              "value per pixel, registered to the colour image)")
    depth = array.astype(np.float32)
    if np.isinf(depth).any():
        raise InputFileError(str(path), name, "has infinite values; write 0 (or NaN) where there is no measurement")
    depth = np.nan_to_num(depth, nan=0.0)
    if (depth < 0).any():
        raise InputFileError(str(path), name, f"has negative values (min {depth.min():.3f}); depth is metres along "
                                              "the optical axis, >= 0 (0 = no measurement)")
    valid = depth[depth > 0]
    if valid.size == 0:
        raise InputFileError(str(path), name, "has no valid (> 0) pixel")
    median = float(np.median(valid))
    if median > MILLIMETRE_MEDIAN_M:
        raise DepthUnitsError(str(path), name, f"has median {median:.1f}: that looks like millimetres; partflow reads "
                                               "metres: divide by 1000")
    return depth


def intrinsics_field(path: str | Path, fields: dict[str, np.ndarray], width: int, height: int,
                     known: tuple[str, ...]) -> CameraIntrinsics:
    """Pinhole intrinsics from the scalar fields fx, fy, cx, cy, width, height, matching a ``width x height`` image."""
    values = {k: scalar_field(path, k, require(path, fields, k, known), integer=k in ("width", "height"))
              for k in INTRINSICS_FIELDS}
    if (values["width"], values["height"]) != (width, height):
        raise InputFileError(str(path), "width/height", f"say {values['width']}x{values['height']} but the rgb is "
                                                        f"{width}x{height} (width = columns, height = rows)")
    try:
        return CameraIntrinsics(**values)
    except InputError as exc:
        raise InputFileError(str(path), "fx/fy/cx/cy", str(exc)) from None


def pose_field(path: str | Path, name: str, value: np.ndarray) -> np.ndarray:
    """A finite 4x4 rigid camera-to-world transform (OpenCV camera axes) as float64."""
    array = np.asarray(value)
    if array.dtype.kind not in "iuf" or array.shape != (4, 4):
        raise InputFileError(str(path), name, f"must be a 4x4 numeric matrix, got {array.dtype} {array.shape}")
    if not np.isfinite(array).all():
        raise InputFileError(str(path), name, "contains NaN or infinite values; it must be the finite "
                                              "camera-to-world transform")
    try:
        return check_pose(name, array.astype(np.float64))
    except InputError as exc:
        raise InputFileError(str(path), name, f"{exc}; it must be a rigid camera-to-world transform with OpenCV "
                                              "camera axes (+z forward, +y down; from OpenGL axes multiply on the "
                                              "right by diag(1, -1, -1, 1))") from None


def mask_field(path: str | Path, name: str, value: np.ndarray, shape: tuple[int, ...], *,
               nonempty: bool = True) -> np.ndarray:
    """A boolean mask of ``shape``; 0/1 integers are accepted; empty is an error where ``nonempty``."""
    array = np.asarray(value)
    if array.dtype.kind in "iu" and np.isin(array, (0, 1)).all():
        array = array.astype(bool)
    if array.dtype != np.bool_:
        raise InputFileError(str(path), name, f"must be bool (or 0/1 integers), got {array.dtype}; save mask > 0")
    if array.shape != tuple(shape):
        raise InputFileError(str(path), name, f"has shape {array.shape} but the rgb needs {tuple(shape)}")
    if nonempty and not array.any():
        raise InputFileError(str(path), name, "is empty (no pixel set); leave the field out when there is no mask")
    return array
