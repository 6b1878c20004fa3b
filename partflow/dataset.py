"""Robot-less RGBD demonstration clips: the on-disk format, its reader and writer, and the recorder behind
``partflow record``.

A clip is one robot-less future of one episode (task x camera x seed), as a suite's oracle renders it: frame 0 is the
observation after ``scene.reset(seed)``, frames 1..N the part moving to the goal with the robot hidden. Clips are the
training data of a learned video generator, and its evaluation data.

On-disk format (``format_version = 1``)
---------------------------------------
One HDF5 file per clip, at ``ROOT/<task>/<camera>/seed_<seed:05d>.h5`` (:func:`clip_path`).

Datasets (compressed with gzip + shuffle, chunked one frame per chunk):

* ``rgb`` (N+1, H, W, 3) uint8: colour frames 0..N (frame 0 is the observation after the reset);
* ``depth`` (N+1, H, W) float32: metric z-depth in metres, 0 = no measurement (never NaN or negative);
* ``masks`` (N+1, H, W) bool: the target part's pixels in each frame;
* ``part_poses`` (N+1, 4, 4) float64: world pose of the tracked body per frame (optional: absent when unknown);
* ``world_from_camera`` (4, 4) float64: camera-to-world transform (OpenCV camera axes).

File attributes: ``format_version`` (int, 1), ``suite``, ``task`` (the suite's task name), ``sentence`` (the task
sentence), ``camera``, ``seed`` (int), ``fx``, ``fy``, ``cx``, ``cy`` (float, pixels), ``width``, ``height`` (int,
pixels), ``source`` (what produced the frames, e.g. ``"oracle-rollout (oracle)"``; it contains ``oracle`` when the
frames are simulator ground truth), ``created`` (ISO 8601 time, UTC).

Files are written through a temporary sibling (``*.h5.tmp``) and renamed into place, so a crash never leaves a half
written ``.h5``. :func:`read_clip` checks everything and raises :class:`~partflow.errors.DatasetError` naming the file,
the field and what is wrong. A clip holds numbers and one-line text only: a dataset or attribute of an object, opaque
or compound HDF5 type (what could smuggle a pickle or other serialized object) is refused before it is read, and
nothing in a clip is ever unpickled. ``ROOT/manifest.json`` lists the clips of the last ``record`` run (see :func:`record`).

This module imports no simulator and no model; ``h5py`` is imported when a file is read or written.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from partflow.errors import ConfigError, DatasetError, InputError, PartflowError
from partflow.interfaces import Scene, Suite, VideoGenerator
from partflow.params import params_to_dict
from partflow.types import CameraIntrinsics, PartMask, RGBDVideo

FORMAT_VERSION = 1
"""Version of the clip format written by :func:`write_clip`; :func:`read_clip` reads only the versions it knows."""
KNOWN_VERSIONS = (1,)

EVAL_SEEDS: dict[str, range] = {"metaworld": range(0, 25), "tabletop": range(0, 20), "kitchen": range(0, 25)}
"""Seeds each suite's benchmark evaluates on; demonstrations must not be recorded on them (train/test leakage)."""
DEFAULT_SEEDS: tuple[int, ...] = tuple(range(100, 105))
"""Seeds ``partflow record`` uses by default: 5 demonstrations per task x camera, disjoint from the eval seeds."""
DEFAULT_NUM_FRAMES = 16
"""Future frames per clip by default (the clip holds N+1 frames with the current one)."""

MANIFEST = "manifest.json"

_STR_ATTRS = ("suite", "task", "sentence", "camera", "source", "created")
_FLOAT_ATTRS = ("fx", "fy", "cx", "cy")
_INT_ATTRS = ("format_version", "seed", "width", "height")
_DATASETS = ("rgb", "depth", "masks", "world_from_camera")  # part_poses is optional

FutureFn = Callable[[Scene, str, int], RGBDVideo]
"""A function ``(scene, camera, num_frames) -> RGBDVideo`` that renders the future of the reset scene."""


# ----------------------------------------------------------------------------------------------------------------------
# the clip


@dataclass(eq=False)
class Clip:
    """One recorded clip (see the module docstring for the format). ``==`` is identity: compare fields with numpy.

    ``path`` is where the clip was read from (``None`` for a clip built in memory); it is not stored in the file.
    """

    rgb: np.ndarray
    depth: np.ndarray
    masks: np.ndarray
    world_from_camera: np.ndarray
    intrinsics: CameraIntrinsics
    suite: str
    task: str
    sentence: str
    camera: str
    seed: int
    source: str
    part_poses: np.ndarray | None = None
    created: str = ""
    format_version: int = FORMAT_VERSION
    path: Path | None = field(default=None, compare=False)

    @property
    def num_frames(self) -> int:
        """Frames in the clip (N+1: the current one and N future ones)."""
        return int(self.rgb.shape[0])

    @property
    def oracle(self) -> bool:
        """Whether the frames are simulator ground truth (the source says ``oracle``)."""
        return "oracle" in self.source.lower()

    def video(self) -> RGBDVideo:
        """The clip as an :class:`~partflow.types.RGBDVideo` (masks, part poses and source carried over)."""
        try:
            return RGBDVideo(rgb=self.rgb, depth=self.depth, intrinsics=self.intrinsics,
                             world_from_camera=self.world_from_camera, masks=self.masks, source=self.source,
                             oracle=self.oracle, part_poses=self.part_poses)
        except InputError as exc:
            raise DatasetError(f"{self.path or 'clip'}: not a valid RGBD video: {exc}") from exc

    @classmethod
    def from_video(cls, video: RGBDVideo, *, suite: str, task: str, sentence: str, camera: str, seed: int,
                   masks: np.ndarray | None = None) -> Clip:
        """A clip of ``video`` (its ``masks`` unless ``masks`` is given); the source is marked ``(oracle)`` for oracle
        videos (``"oracle-rollout"`` -> ``"oracle-rollout (oracle)"``)."""
        masks = video.masks if masks is None else masks
        if masks is None:
            raise DatasetError(f"{task}/{camera}/seed {seed}: the video from '{video.source}' carries no part masks")
        source = video.source or "unknown"
        if video.oracle and not source.endswith("(oracle)"):
            source = f"{source} (oracle)"
        return cls(rgb=video.rgb, depth=video.depth, masks=np.asarray(masks, dtype=bool),
                   world_from_camera=np.asarray(video.world_from_camera, dtype=np.float64), intrinsics=video.intrinsics,
                   suite=suite, task=task, sentence=sentence, camera=camera, seed=int(seed), source=source,
                   part_poses=None if video.part_poses is None else np.asarray(video.part_poses, dtype=np.float64),
                   created=_now())


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


# ----------------------------------------------------------------------------------------------------------------------
# writing


def write_clip(path: str | Path, clip: Clip) -> Path:
    """Write ``clip`` to ``path`` atomically (through ``<path>.tmp`` in the same folder and a rename); makes parents.

    The clip is checked first with the same rules :func:`read_clip` applies, so a bad clip never reaches the disk.
    """
    import h5py

    path = Path(path)
    _check_clip(clip, str(path))
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")  # seed_00100.h5 -> seed_00100.h5.tmp, same folder
    n, h, w = clip.rgb.shape[:3]
    compress = {"compression": "gzip", "compression_opts": 4, "shuffle": True}
    try:
        with h5py.File(tmp, "w") as f:
            f.create_dataset("rgb", data=clip.rgb, chunks=(1, h, w, 3), **compress)
            f.create_dataset("depth", data=clip.depth, chunks=(1, h, w), **compress)
            f.create_dataset("masks", data=clip.masks, chunks=(1, h, w), **compress)
            if clip.part_poses is not None:
                f.create_dataset("part_poses", data=clip.part_poses)
            f.create_dataset("world_from_camera", data=clip.world_from_camera)
            k = clip.intrinsics
            attrs = {"format_version": int(clip.format_version), "suite": clip.suite, "task": clip.task,
                     "sentence": clip.sentence, "camera": clip.camera, "seed": int(clip.seed),
                     "fx": float(k.fx), "fy": float(k.fy), "cx": float(k.cx), "cy": float(k.cy),
                     "width": int(k.width), "height": int(k.height), "source": clip.source,
                     "created": clip.created or _now()}
            f.attrs.update(attrs)
            f.flush()
        with open(tmp, "rb") as fh:  # the data is on disk before the rename makes it visible
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


# ----------------------------------------------------------------------------------------------------------------------
# reading and validation


def _fail(where: str, name: str, problem: str) -> DatasetError:
    return DatasetError(f"{where}: {name}: {problem}")


def _check_pose_field(where: str, name: str, value: np.ndarray) -> None:
    if not np.all(np.isfinite(value)):
        raise _fail(where, name, "contains NaN or infinite values")
    last = value[..., 3, :]
    if not np.allclose(last, [0.0, 0.0, 0.0, 1.0], atol=1e-9):
        bad = np.flatnonzero(~np.all(np.isclose(last.reshape(-1, 4), [0.0, 0.0, 0.0, 1.0], atol=1e-9), axis=1))
        frames = f" (frame {int(bad[0])})" if value.ndim == 3 else ""
        raise _fail(where, name, f"last row of a pose matrix must be [0, 0, 0, 1]{frames}")


def _check_clip(clip: Clip, where: str) -> None:
    """Every rule of the format, on an in-memory clip; raises DatasetError naming ``where`` and the field."""
    if clip.format_version not in KNOWN_VERSIONS:
        raise _fail(where, "format_version", f"unknown version {clip.format_version!r}; this partflow reads "
                                             f"{', '.join(map(str, KNOWN_VERSIONS))} (upgrade partflow?)")
    arrays = {"rgb": clip.rgb, "depth": clip.depth, "masks": clip.masks, "world_from_camera": clip.world_from_camera}
    for name, value in arrays.items():
        if not isinstance(value, np.ndarray):
            raise _fail(where, name, f"must be a numpy array, got {type(value).__name__}")
    rgb = clip.rgb
    if rgb.dtype != np.uint8:
        raise _fail(where, "rgb", f"dtype must be uint8, got {rgb.dtype}")
    if rgb.ndim != 4 or rgb.shape[3] != 3:
        raise _fail(where, "rgb", f"shape must be (N+1, H, W, 3), got {rgb.shape}")
    n, h, w = rgb.shape[:3]
    if n < 2:
        raise _fail(where, "rgb", f"a clip needs at least 2 frames (the current one and a future one), got {n}")
    if h < 1 or w < 1:
        raise _fail(where, "rgb", f"empty images, shape {rgb.shape}")
    for name, dtype in (("depth", np.float32), ("masks", np.bool_)):
        value = arrays[name]
        if value.dtype != np.dtype(dtype):
            raise _fail(where, name, f"dtype must be {np.dtype(dtype)}, got {value.dtype}")
        if value.shape != (n, h, w):
            raise _fail(where, name, f"shape must be {(n, h, w)} to match rgb, got {value.shape}")
    depth = clip.depth
    if not np.all(np.isfinite(depth)):
        frame = int(np.flatnonzero(~np.isfinite(depth).reshape(n, -1).all(axis=1))[0])
        raise _fail(where, "depth", f"contains NaN or infinite values (first in frame {frame}); "
                                    "pixels without a measurement must be 0")
    if np.any(depth < 0):
        raise _fail(where, "depth", "has negative values; depth is metres along the optical axis (>= 0)")
    wfc = clip.world_from_camera
    if wfc.dtype != np.float64 or wfc.shape != (4, 4):
        raise _fail(where, "world_from_camera", f"must be a (4, 4) float64 matrix, got {wfc.shape} {wfc.dtype}")
    _check_pose_field(where, "world_from_camera", wfc)
    if clip.part_poses is not None:
        poses = clip.part_poses
        if not isinstance(poses, np.ndarray) or poses.dtype != np.float64 or poses.shape != (n, 4, 4):
            got = f"{poses.shape} {poses.dtype}" if isinstance(poses, np.ndarray) else type(poses).__name__
            raise _fail(where, "part_poses", f"must be a ({n}, 4, 4) float64 array (one pose per frame), got {got}")
        _check_pose_field(where, "part_poses", poses)
    for name in ("suite", "task", "sentence", "camera", "source", "created"):
        if not isinstance(getattr(clip, name), str):
            raise _fail(where, name, f"must be a string, got {type(getattr(clip, name)).__name__}")
    for name in ("suite", "task", "camera", "source"):
        if not getattr(clip, name):
            raise _fail(where, name, "must not be empty")
    if isinstance(clip.seed, bool) or not isinstance(clip.seed, (int, np.integer)) or clip.seed < 0:
        raise _fail(where, "seed", f"must be a non-negative integer, got {clip.seed!r}")
    k = clip.intrinsics
    if not isinstance(k, CameraIntrinsics):
        raise _fail(where, "intrinsics", f"must be CameraIntrinsics, got {type(k).__name__}")
    if (k.width, k.height) != (w, h):
        raise _fail(where, "width/height", f"intrinsics are for {k.width}x{k.height} but the frames are {w}x{h}")


_NUMERIC_KINDS = "biuf"
"""numpy dtype kinds a clip may hold: bool, signed and unsigned integers, floats (no objects, opaque bytes, records)."""


def _attr(f: Any, where: str, name: str, kind: type) -> Any:
    import h5py

    if name not in f.attrs:
        raise _fail(where, name, "attribute is missing")
    dtype = f.attrs.get_id(name).dtype  # the stored type, looked at before the value is read
    if kind is str:
        if h5py.check_string_dtype(dtype) is None:
            raise _fail(where, name, f"attribute must be a string, it is stored as {_describe_dtype(dtype)}")
    elif dtype.kind not in _NUMERIC_KINDS:
        what = "an integer" if kind is int else "a number"
        raise _fail(where, name, f"attribute must be {what}, it is stored as {_describe_dtype(dtype)}")
    value = f.attrs[name]
    if kind is str:
        if isinstance(value, bytes):
            try:
                value = value.decode("utf-8")
            except UnicodeDecodeError as exc:
                raise _fail(where, name, f"attribute is not UTF-8 text ({exc}); is it serialized binary data?") from exc
        if not isinstance(value, str):
            raise _fail(where, name, f"attribute must be a string, got {type(value).__name__} {value!r}")
        if any(ord(c) < 32 or ord(c) == 127 for c in value):   # one line of text: no newlines, no control bytes
            raise _fail(where, name, f"attribute must be one line of text without control characters, got "
                                     f"{value[:40]!r}")
        return value
    if kind is int:
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
            raise _fail(where, name, f"attribute must be an integer, got {type(value).__name__} {value!r}")
        return int(value)
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise _fail(where, name, f"attribute must be a number, got {type(value).__name__} {value!r}")
    value = float(value)
    if not np.isfinite(value):
        raise _fail(where, name, f"attribute must be finite, got {value}")
    return value


def _describe_dtype(dtype: np.dtype) -> str:
    if dtype.kind == "O":
        return "an HDF5 variable-length or reference type (a numpy object array)"
    if dtype.kind == "V":
        return "an opaque or compound HDF5 type (raw bytes or records)"
    return f"dtype {dtype}"


def _check_numeric(node: Any, where: str, name: str) -> None:
    """Refuse a dataset whose stored type is not plain numbers (object, opaque, compound, string), before reading it."""
    if node.dtype.kind not in _NUMERIC_KINDS or node.dtype.fields is not None:
        raise _fail(where, name, f"must hold numbers, it is stored as {_describe_dtype(node.dtype)}; a clip holds "
                                 "only numeric arrays (record it again with `partflow record`)")


def _check_members(f: Any, where: str) -> None:
    """Every dataset in the file, read or not, must hold numbers (see :func:`_check_numeric`)."""
    import h5py

    def visit(name: str, node: Any) -> None:
        if isinstance(node, h5py.Dataset):
            _check_numeric(node, where, name)

    f.visititems(visit)


def _dataset(f: Any, where: str, name: str) -> np.ndarray:
    import h5py

    if name not in f:
        raise _fail(where, name, "dataset is missing")
    node = f[name]
    if not isinstance(node, h5py.Dataset):
        raise _fail(where, name, f"must be a dataset, found a {type(node).__name__}")
    _check_numeric(node, where, name)
    return node[()]


def numeric_dataset(f: Any, where: str, name: str) -> Any:
    """The h5py dataset ``name`` of an open clip file ``f``, checked to hold plain numbers, for a caller that reads only
    part of it (a frame); :class:`DatasetError` naming ``where`` and ``name`` when it is missing or not numeric."""
    import h5py

    node = f.get(name)
    if not isinstance(node, h5py.Dataset):
        raise _fail(where, name, "dataset is missing" if node is None else f"must be a dataset, found a "
                                                                            f"{type(node).__name__}")
    _check_numeric(node, where, name)
    return node


def read_clip_header(path: str | Path) -> dict[str, Any]:
    """A clip's attributes, checked as :func:`read_clip` checks them, without reading its frames: the string
    attributes (``suite``, ``task``, ``sentence``, ``camera``, ``source``, ``created``), the integers (``seed``, ...)
    and ``intrinsics`` (:class:`CameraIntrinsics`). Every problem is a :class:`DatasetError` naming the file."""
    import h5py

    where = str(path)
    try:
        with h5py.File(path, "r") as f:
            out: dict[str, Any] = {name: _attr(f, where, name, str) for name in _STR_ATTRS}
            out.update({name: _attr(f, where, name, int) for name in _INT_ATTRS})
            if out["format_version"] not in KNOWN_VERSIONS:
                raise _fail(where, "format_version", f"unknown version {out['format_version']}; this partflow reads "
                                                     f"{', '.join(map(str, KNOWN_VERSIONS))} (upgrade partflow?)")
            floats = {name: _attr(f, where, name, float) for name in _FLOAT_ATTRS}
    except DatasetError:
        raise
    except (OSError, KeyError, RuntimeError, ValueError, TypeError) as exc:
        raise DatasetError(f"{where}: cannot read the HDF5 file, it is truncated or corrupt "
                           f"({type(exc).__name__}: {exc}); delete it and record it again") from exc
    try:
        out["intrinsics"] = CameraIntrinsics(**floats, width=out["width"], height=out["height"])
    except InputError as exc:
        raise _fail(where, "fx/fy/cx/cy/width/height", str(exc)) from exc
    return out


def read_clip(path: str | Path) -> Clip:
    """Read and validate one clip file; every problem is a :class:`DatasetError` naming the file, the field and what is
    wrong (a missing file, a truncated or corrupt HDF5 file, an unknown format version, a missing or mistyped dataset
    or attribute, inconsistent shapes, NaN/negative depth, fewer than 2 frames, a bad pose matrix)."""
    import h5py

    path = Path(path)
    where = str(path)
    if not path.exists():
        raise DatasetError(f"{where}: clip file does not exist")
    if not path.is_file():
        raise DatasetError(f"{where}: is not a file")
    try:
        with h5py.File(path, "r") as f:
            version = _attr(f, where, "format_version", int)
            if version not in KNOWN_VERSIONS:
                raise _fail(where, "format_version", f"unknown version {version}; this partflow reads "
                                                     f"{', '.join(map(str, KNOWN_VERSIONS))} (upgrade partflow?)")
            _check_members(f, where)
            arrays = {name: _dataset(f, where, name) for name in _DATASETS}
            poses = _dataset(f, where, "part_poses") if "part_poses" in f else None
            strs = {name: _attr(f, where, name, str) for name in _STR_ATTRS}
            ints = {name: _attr(f, where, name, int) for name in _INT_ATTRS}
            floats = {name: _attr(f, where, name, float) for name in _FLOAT_ATTRS}
    except DatasetError:
        raise
    except (OSError, KeyError, RuntimeError, ValueError, TypeError) as exc:  # h5py: damaged files are OSError, mostly
        raise DatasetError(f"{where}: cannot read the HDF5 file, it is truncated or corrupt "
                           f"({type(exc).__name__}: {exc}); delete it and record it again") from exc
    try:
        intrinsics = CameraIntrinsics(fx=floats["fx"], fy=floats["fy"], cx=floats["cx"], cy=floats["cy"],
                                      width=ints["width"], height=ints["height"])
    except InputError as exc:
        raise _fail(where, "fx/fy/cx/cy/width/height", str(exc)) from exc
    clip = Clip(rgb=arrays["rgb"], depth=arrays["depth"], masks=arrays["masks"],
                world_from_camera=arrays["world_from_camera"], intrinsics=intrinsics, suite=strs["suite"],
                task=strs["task"], sentence=strs["sentence"], camera=strs["camera"], seed=ints["seed"],
                source=strs["source"], part_poses=poses, created=strs["created"], format_version=version, path=path)
    _check_clip(clip, where)
    return clip


def validate_dir(root: str | Path) -> list[tuple[Path, DatasetError | None]]:
    """Read every ``*.h5`` under ``root`` (recursively, sorted); pairs of path and its error (``None`` when valid)."""
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(f"{root}: dataset folder does not exist")
    out: list[tuple[Path, DatasetError | None]] = []
    for path in sorted(root.rglob("*.h5")):
        try:
            read_clip(path)
            out.append((path, None))
        except DatasetError as exc:
            out.append((path, exc))
    return out


# ----------------------------------------------------------------------------------------------------------------------
# layout


def clip_path(root: str | Path, task: str, camera: str, seed: int) -> Path:
    """``root/<task>/<camera>/seed_<seed:05d>.h5``."""
    for name, value in (("task", task), ("camera", camera)):
        if not value or "/" in value or "\\" in value or value in (".", ".."):
            raise InputError(f"{name} {value!r} cannot name a folder of a dataset")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError(f"seed must be a non-negative integer, got {seed!r}")
    return Path(root) / task / camera / f"seed_{int(seed):05d}.h5"


def list_clips(root: str | Path, tasks: Iterable[str] | None = None, cameras: Iterable[str] | None = None) -> list[Path]:
    """The clip files under ``root`` (layout of :func:`clip_path`), sorted, optionally only of ``tasks``/``cameras``."""
    root = Path(root)
    tasks = None if tasks is None else set(tasks)
    cameras = None if cameras is None else set(cameras)
    found = []
    for path in root.glob("*/*/seed_*.h5"):
        camera, task = path.parent.name, path.parent.parent.name
        if (tasks is None or task in tasks) and (cameras is None or camera in cameras) and path.is_file():
            found.append(path)
    return sorted(found)


# ----------------------------------------------------------------------------------------------------------------------
# recording


def check_seeds(suite_name: str, seeds: Iterable[int], forbidden_seeds: Iterable[int] | None = None) -> None:
    """Refuse demonstration seeds that overlap ``forbidden_seeds`` (default: the suite's evaluation seeds,
    :data:`EVAL_SEEDS`); recording on them would leak the benchmark's episodes into training data."""
    forbidden = set(EVAL_SEEDS.get(suite_name, ()) if forbidden_seeds is None else forbidden_seeds)
    clash = sorted(set(int(s) for s in seeds) & forbidden)
    if clash:
        span = f"{min(forbidden)}-{max(forbidden)}" if forbidden else ""
        shown = ", ".join(map(str, clash[:10])) + (", ..." if len(clash) > 10 else "")
        raise ConfigError(f"seed(s) {shown} are evaluation seeds of suite '{suite_name}' ({span}); recording "
                          f"demonstrations on them leaks the benchmark into training data. Use other seeds "
                          f"(the default is {DEFAULT_SEEDS[0]}-{DEFAULT_SEEDS[-1]}).")


CLIP_BYTES_PER_PIXEL = 3 + 4 + 1 + 4
"""Bytes one frame holds per pixel while a clip is rendered and written: RGB (uint8 x 3), depth (float32), part mask
(bool), and the renderer's segmentation ids (int32) the mask is cut from."""


def available_memory_bytes() -> int | None:
    """Memory the system can still give this process (``MemAvailable``; ``SC_AVPHYS_PAGES`` where there is no
    /proc/meminfo), or ``None`` when neither can be read."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError):
        return None


def check_record_memory(num_frames: int, suite_params: Any, available: int | None = None) -> int:
    """Refuse a ``record --frames`` whose clip would not fit in memory, before anything is rendered.

    One clip is held whole ((num_frames + 1) x height x width x :data:`CLIP_BYTES_PER_PIXEL` bytes, the image size
    from the suite's ``width``/``height`` parameters) and must fit in half the available memory (``available``, default
    :func:`available_memory_bytes`), leaving the rest to the simulator, the renderer and the HDF5 write. Returns the
    estimate in bytes (0 when the suite declares no image size, or the available memory cannot be read).
    """
    size = params_to_dict(suite_params)
    width, height = size.get("width"), size.get("height")
    if not (isinstance(width, int) and isinstance(height, int)):
        return 0
    estimate = (int(num_frames) + 1) * width * height * CLIP_BYTES_PER_PIXEL
    available = available_memory_bytes() if available is None else available
    if available is not None and estimate > available // 2:
        gib = 2**30
        most = max(available // 2 // (width * height * CLIP_BYTES_PER_PIXEL) - 1, 0)
        raise ConfigError(f"--frames {num_frames} needs about {estimate / gib:.1f} GiB for one {width}x{height} clip "
                          f"({num_frames + 1} frames x {CLIP_BYTES_PER_PIXEL} bytes a pixel), more than the limit of "
                          f"{available // 2 / gib:.1f} GiB (half the {available / gib:.1f} GiB of memory available); "
                          f"use --frames {most} or fewer, or a smaller suite.width/suite.height")
    return estimate


@dataclass
class RecordSummary:
    """What :func:`record` did: the clips it wrote and the ones it kept, the manifest and the wall time."""

    recorded: list[Path]
    skipped: list[Path]
    manifest: Path
    wall_time_s: float
    failed: list[Path] = field(default_factory=list)
    """Episodes whose scripted expert did not succeed: no clip is written for them (a failed rollout is no
    demonstration: a retrieval of it, or a model trained on it, would plan the failure)."""

    @property
    def clips(self) -> list[Path]:
        return sorted(self.recorded + self.skipped)


def generator_future(generator: VideoGenerator) -> FutureFn:
    """Adapt a (registry-built) video generator to a :data:`FutureFn`: bind the scene, observe ``camera``, take the
    ground-truth part mask from the observation's segmentation and generate. The generator's own parameters decide
    the number of frames; :func:`record` checks that it matches."""

    def future(scene: Scene, camera: str, num_frames: int) -> RGBDVideo:
        generator.bind_scene(scene)
        observation = scene.observe(camera)
        if observation.segmentation is None:
            raise DatasetError(f"camera '{camera}' gives no segmentation, so the part mask of frame 0 is unknown")
        mask = np.isin(observation.segmentation, scene.part_ids())
        try:
            part = PartMask(mask=mask, source="simulator segmentation (oracle)",
                            track_mask=np.isin(observation.segmentation, scene.tracked_ids()) | mask)
        except InputError as exc:
            raise DatasetError(f"the target part is not visible from camera '{camera}': {exc}") from exc
        return generator.generate(observation, scene.task, part)

    return future


def _oracle_future(scene: Scene, camera: str, num_frames: int) -> RGBDVideo:
    return scene.oracle_future(camera, num_frames)


def _expert_failed(video: RGBDVideo) -> bool:
    """Whether an oracle future came from a scripted expert that did not succeed (its ``info["expert_success"]`` is
    False; a video that does not say is taken at its word)."""
    return video.info.get("expert_success") is False


def _masks_of(video: RGBDVideo) -> np.ndarray:
    """The per-frame part masks of a future (:attr:`RGBDVideo.masks`); a DatasetError when it carries none."""
    if video.masks is None:
        raise DatasetError(f"the future from '{video.source}' carries no per-frame part masks; use a generator (or "
                           "a scene's oracle future) that fills RGBDVideo.masks")
    return video.masks


def _reusable(path: Path, suite: str, task: str, camera: str, seed: int, frames: int) -> bool:
    """Whether ``path`` holds a valid clip of exactly this episode and length (then it is not recorded again)."""
    if not path.exists():
        return False
    try:
        clip = read_clip(path)
    except DatasetError:
        return False
    return (clip.suite, clip.task, clip.camera, clip.seed, clip.num_frames) == (suite, task, camera, seed, frames)


def record(suite: Suite, out_dir: str | Path, *, generator: VideoGenerator | FutureFn | None = None,
           tasks: Sequence[str] | None = None, cameras: Sequence[str] | None = None,
           seeds: Sequence[int] = DEFAULT_SEEDS, num_frames: int = DEFAULT_NUM_FRAMES, suite_name: str | None = None,
           forbidden_seeds: Iterable[int] | None = None, progress: bool = True) -> RecordSummary:
    """Record one clip per task x camera x seed of ``suite`` into ``out_dir`` (layout of :func:`clip_path`).

    For each task one scene is made and reset per seed; the future comes from ``generator``: ``None`` asks the scene
    for its oracle future (``scene.oracle_future(camera, num_frames)``), a :class:`VideoGenerator` is run on the
    scene's observation (see :func:`generator_future`), a callable is called as ``generator(scene, camera,
    num_frames)``. ``tasks``/``cameras`` default to all of the suite's. Resumable: a clip file that exists and reads
    back valid, of the same suite, episode and length, is skipped; a damaged or stale one is recorded again. An
    oracle future whose scripted expert failed (the video's ``info["expert_success"]`` is False) is no
    demonstration: no clip is written for it and the manifest marks it ``expert-failed``.
    ``out_dir/manifest.json`` is (re)written at the end. Seeds in ``forbidden_seeds`` (default: the suite's
    evaluation seeds, :data:`EVAL_SEEDS`) are refused before anything is rendered.
    """
    t_start = time.perf_counter()
    name = suite_name or suite.backend_name or type(suite).__name__
    seeds = sorted({int(s) for s in seeds})
    if not seeds or seeds[0] < 0:
        raise ConfigError(f"record needs one or more non-negative seeds, got {seeds}")
    check_seeds(name, seeds, forbidden_seeds)
    if isinstance(num_frames, bool) or not isinstance(num_frames, (int, np.integer)) or num_frames < 1:
        raise ConfigError(f"num_frames must be a positive integer (future frames after frame 0), got {num_frames!r}")
    num_frames = int(num_frames)
    all_tasks = list(suite.tasks)
    tasks = list(tasks or all_tasks)
    bad = [t for t in tasks if t not in all_tasks]
    if bad:
        raise ConfigError(f"unknown task(s) {', '.join(bad)}; suite '{name}' has {', '.join(all_tasks)}")
    if generator is None:
        future: FutureFn = _oracle_future
    elif isinstance(generator, VideoGenerator):
        future = generator_future(generator)
    elif callable(generator):
        future = generator
    else:
        raise ConfigError(f"generator must be None, a VideoGenerator or a callable, got {type(generator).__name__}")

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    recorded: list[Path] = []
    skipped: list[Path] = []
    failed: list[Path] = []
    entries: list[dict[str, Any]] = []
    bar = None
    if progress:
        from tqdm import tqdm

        per_task = len(cameras) * len(seeds) if cameras else None
        bar = tqdm(total=None if per_task is None else per_task * len(tasks), desc=f"record {out_dir.name}",
                   unit="clip", dynamic_ncols=True)
    try:
        for task in tasks:
            scene = suite.make_scene(task)
            try:
                task_cameras = list(cameras or scene.cameras)
                bad = [c for c in task_cameras if c not in scene.all_cameras]
                if bad:
                    raise ConfigError(f"unknown camera(s) {', '.join(bad)}; suite '{name}' has "
                                      f"{', '.join(scene.all_cameras)}")
                if bar is not None and bar.total is None:
                    bar.total = len(task_cameras) * len(seeds) * len(tasks)
                    bar.refresh()
                for camera in task_cameras:
                    for seed in seeds:
                        path = clip_path(out_dir, task, camera, seed)
                        if bar is not None:
                            bar.set_postfix_str(f"{task}/{camera}/{seed}")
                        status = "skipped"
                        if _reusable(path, name, task, camera, seed, num_frames + 1):
                            skipped.append(path)
                        else:
                            scene.reset(seed)
                            video = future(scene, camera, num_frames)
                            if generator is None and _expert_failed(video):
                                path.unlink(missing_ok=True)              # a stale clip of this episode must go too
                                failed.append(path)
                                status = "expert-failed"
                            elif video.num_frames != num_frames + 1:
                                raise DatasetError(f"{task}/{camera}/seed {seed}: the generator made "
                                                   f"{video.num_frames} frames, {num_frames + 1} were asked "
                                                   f"(num_frames={num_frames}); set its num_frames to match")
                            else:
                                clip = Clip.from_video(video, suite=name, task=task, sentence=scene.task,
                                                       camera=camera, seed=seed, masks=_masks_of(video))
                                write_clip(path, clip)
                                recorded.append(path)
                                status = "recorded"
                        entries.append({"path": path.relative_to(out_dir).as_posix(), "task": task, "camera": camera,
                                        "seed": seed, "frames": num_frames + 1, "status": status})
                        if bar is not None:
                            bar.update(1)
            finally:
                scene.close()
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - t_start
    manifest = write_manifest(out_dir, {
        "format_version": FORMAT_VERSION, "suite": name, "suite_params": _params_dict(suite), "num_frames": num_frames,
        "tasks": tasks, "cameras": sorted({e["camera"] for e in entries}), "seeds": seeds,
        "recorded": len(recorded), "skipped": len(skipped), "expert_failed": len(failed), "wall_time_s": round(wall, 3),
        "created": _now(), "clips": entries})
    return RecordSummary(recorded, skipped, manifest, wall, failed)


def _params_dict(suite: Suite) -> dict[str, Any]:
    from partflow.params import params_to_dict

    try:
        return params_to_dict(suite.params)
    except (TypeError, PartflowError):  # a suite whose params are not a dataclass
        return {}


def write_manifest(out_dir: str | Path, manifest: dict[str, Any]) -> Path:
    """Write ``out_dir/manifest.json`` atomically."""
    from partflow.config import atomic_write_text

    path = Path(out_dir) / MANIFEST
    atomic_write_text(path, json.dumps(manifest, indent=1) + "\n")
    return path
