"""Observation and video files (docs/observation-files.md): the round trip of the writer and the reader, and every
named error of a bad file."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

from partflow.errors import DepthUnitsError, InputError, InputFileError
from partflow.observation_files import ObservationFile, read_observation_file, write_observation_file
from partflow.types import CameraIntrinsics, Observation
from partflow.video_files import VideoFile, observation_of, read_video_file, write_video_file

H, W = 24, 32


def fields(**changes) -> dict[str, np.ndarray]:
    """A valid observation file's fields, with ``changes`` (None removes a field)."""
    rng = np.random.default_rng(0)
    mask = np.zeros((H, W), bool)
    mask[8:16, 10:20] = True
    out = {"rgb": rng.integers(0, 255, (H, W, 3), dtype=np.uint8), "depth": np.full((H, W), 0.8, np.float32),
           "fx": np.asarray(30.0), "fy": np.asarray(30.0), "cx": np.asarray(15.5), "cy": np.asarray(11.5),
           "width": np.asarray(W), "height": np.asarray(H), "world_from_camera": np.eye(4), "part_mask": mask,
           "sentence": np.asarray("open the drawer")}
    for key, value in changes.items():
        if value is None:
            out.pop(key, None)
        else:
            out[key] = value
    return out


def save(tmp_path: Path, name: str = "obs.npz", **changes) -> Path:
    path = tmp_path / name
    np.savez_compressed(path, **fields(**changes))
    return path


def an_item() -> ObservationFile:
    f = fields()
    k = CameraIntrinsics(30.0, 30.0, 15.5, 11.5, W, H)
    pose = np.eye(4)
    pose[:3, 3] = [0.1, -0.2, 1.0]
    depth = f["depth"].copy()
    depth[0, 0] = np.nan
    obs = Observation(rgb=f["rgb"], depth=depth, intrinsics=k, world_from_camera=pose, camera="cam")
    track = f["part_mask"].copy()
    track[4:20, 4:28] = True
    return ObservationFile(obs, f["part_mask"], track, "open the drawer", "a test")


@pytest.mark.parametrize("suffix", [".npz", ".h5"])
def test_written_files_read_back_the_same(tmp_path, suffix):
    item = an_item()
    path = write_observation_file(tmp_path / f"o{suffix}", item)
    back = read_observation_file(path)
    assert np.array_equal(back.observation.rgb, item.observation.rgb)
    assert back.observation.depth.dtype == np.float32 and back.observation.depth[0, 0] == 0.0  # NaN -> 0
    assert np.array_equal(back.observation.depth[1:], item.observation.depth[1:])
    assert back.observation.intrinsics == item.observation.intrinsics
    assert np.array_equal(back.observation.world_from_camera, item.observation.world_from_camera)
    assert np.array_equal(back.part_mask, item.part_mask) and np.array_equal(back.track_mask, item.track_mask)
    assert (back.sentence, back.source, back.observation.camera) == ("open the drawer", "a test", "cam")
    assert back.mask().source == f"file-mask (o{suffix})" and back.mask().track_mask is not None
    assert not list(tmp_path.glob(".*.tmp"))  # the atomic write leaves no temporary behind


def test_a_minimal_file_without_mask_or_text(tmp_path):
    back = read_observation_file(save(tmp_path, part_mask=None, sentence=None))
    assert back.part_mask is None and back.mask() is None and back.sentence == "" and back.observation.camera == "file"


def test_hdf5_with_attributes_for_scalars(tmp_path):
    f = fields()
    path = tmp_path / "o.hdf5"
    with h5py.File(path, "w") as h:
        for key in ("rgb", "depth", "world_from_camera", "part_mask"):
            h.create_dataset(key, data=f[key])
        for key in ("fx", "fy", "cx", "cy", "width", "height"):
            h.attrs[key] = f[key].item()
        h.attrs["sentence"] = "open the drawer"
    assert read_observation_file(path).sentence == "open the drawer"


def test_integer_0_1_masks_are_accepted(tmp_path):
    back = read_observation_file(save(tmp_path, part_mask=fields()["part_mask"].astype(np.uint8)))
    assert back.part_mask.dtype == np.bool_


ERRORS = {
    "missing depth": ({"depth": None}, "depth", "is missing"),
    "missing fx": ({"fx": None}, "fx", "known fields are rgb, depth, fx"),
    "missing pose": ({"world_from_camera": None}, "world_from_camera", "is missing"),
    "unknown field": ({"colour": np.zeros(3)}, "colour", "not a field of an observation file"),
    "float rgb": ({"rgb": np.zeros((H, W, 3), np.float32)}, "rgb", "(rgb * 255).round().astype(np.uint8)"),
    "rgba": ({"rgb": np.zeros((H, W, 4), np.uint8)}, "rgb", "RGBA"),
    "a video as observation": ({"rgb": np.zeros((2, H, W, 3), np.uint8)}, "rgb", "recorded"),
    "depth shape": ({"depth": np.ones((H, W + 1), np.float32)}, "depth", "has shape"),
    "depth bool": ({"depth": np.ones((H, W), bool)}, "depth", "float32 metres"),
    "negative depth": ({"depth": np.full((H, W), -1.0, np.float32)}, "depth", "negative"),
    "infinite depth": ({"depth": np.full((H, W), np.inf, np.float32)}, "depth", "infinite"),
    "no valid depth": ({"depth": np.zeros((H, W), np.float32)}, "depth", "no valid"),
    "size mismatch": ({"width": np.asarray(W + 1)}, "width/height", "but the rgb is"),
    "fractional width": ({"width": np.asarray(W + 0.5)}, "width", "whole number"),
    "focal length": ({"fx": np.asarray(-1.0)}, "fx/fy/cx/cy", "focal lengths must be positive"),
    "two numbers": ({"fx": np.asarray([1.0, 2.0])}, "fx", "must be one number"),
    "nan pose": ({"world_from_camera": np.full((4, 4), np.nan)}, "world_from_camera", "NaN or infinite"),
    "pose shape": ({"world_from_camera": np.eye(3)}, "world_from_camera", "4x4"),
    "not rigid": ({"world_from_camera": np.diag([2.0, 1, 1, 1])}, "world_from_camera", "OpenCV camera axes"),
    "mask dtype": ({"part_mask": np.ones((H, W), np.float32)}, "part_mask", "must be bool"),
    "mask shape": ({"part_mask": np.ones((H, W + 2), bool)}, "part_mask", "has shape"),
    "empty mask": ({"part_mask": np.zeros((H, W), bool)}, "part_mask", "is empty"),
    "text not text": ({"sentence": np.asarray(3.0)}, "sentence", "must be text"),
    "version": ({"format_version": np.asarray(7)}, "format_version", "reads version 1"),
}


@pytest.mark.parametrize("case", list(ERRORS))
def test_each_bad_field_is_a_named_error(tmp_path, case):
    changes, field, text = ERRORS[case]
    with pytest.raises(InputFileError) as info:
        read_observation_file(save(tmp_path, **changes))
    assert info.value.field == field and text in str(info.value), str(info.value)
    assert isinstance(info.value, InputError) and str(tmp_path / "obs.npz") in str(info.value)


@pytest.mark.parametrize("depth", [np.full((H, W), 800, np.uint16), np.full((H, W), 800.0, np.float32)],
                         ids=["uint16", "float-median-800"])
def test_depth_in_millimetres_is_detected(tmp_path, depth):
    with pytest.raises(DepthUnitsError, match="millimetres") as info:
        read_observation_file(save(tmp_path, depth=depth))
    assert "1000" in str(info.value) and info.value.field == "depth"


class Payload:
    """Unpickling this touches ``marker``: proof that a reader ran code from a file."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (self.marker,))


@pytest.mark.parametrize("field", ["sentence", "part_mask", "depth"])
def test_a_pickled_field_is_refused_not_loaded(tmp_path, field):
    path, marker = tmp_path / "obs.npz", tmp_path / "unpickled"
    np.savez(path, **fields(**{field: np.array([Payload(marker)], dtype=object)}))
    with pytest.raises(InputFileError, match="pickle") as info:
        read_observation_file(path)
    assert info.value.field == field and not marker.exists()


def test_a_pickled_video_field_is_refused_not_loaded(tmp_path):
    path, marker = tmp_path / "v.npz", tmp_path / "unpickled"
    data = dict(np.load(write_video_file(tmp_path / "good.npz", a_video())))
    np.savez(path, **{**data, "masks": np.array([Payload(marker)], dtype=object)})
    with pytest.raises(InputFileError, match="pickle"):
        read_video_file(path)
    assert not marker.exists()


def test_an_object_dataset_in_hdf5_is_refused(tmp_path):
    path = write_observation_file(tmp_path / "o.h5", an_item())
    with h5py.File(path, "a") as h:
        del h["part_mask"]
        h.create_dataset("part_mask", data=np.array(["x"], dtype=h5py.string_dtype()))
    with pytest.raises(InputFileError, match="not numbers"):
        read_observation_file(path)


@pytest.mark.parametrize("content,text", [(b"PK\x03\x04garbage" * 10, "truncated or corrupt"),
                                          (b"\x89HDF\r\n\x1a\nbroken" * 10, "corrupt"),
                                          (b"hello world", "neither an npz"),
                                          (b"\x93NUMPY\x01\x00", "single .npy")])
def test_corrupt_or_foreign_files_are_named(tmp_path, content, text):
    path = tmp_path / "obs.npz"
    path.write_bytes(content)
    with pytest.raises(InputFileError, match=text):
        read_observation_file(path)


def test_a_missing_file_and_a_folder(tmp_path):
    with pytest.raises(InputFileError, match="does not exist"):
        read_observation_file(tmp_path / "nope.npz")
    with pytest.raises(InputFileError, match="is not a file"):
        read_observation_file(tmp_path)


# ----------------------------------------------------------------------------------------------------------------------
# video files


def a_video(n: int = 5) -> VideoFile:
    item = an_item()
    obs = item.observation
    rgb = np.stack([np.roll(obs.rgb, i, axis=1) for i in range(n)])
    depth = np.stack([np.nan_to_num(obs.depth)] * n)
    masks = np.stack([np.roll(item.part_mask, i, axis=1) for i in range(n)])
    return VideoFile(rgb, depth, obs.intrinsics, obs.world_from_camera, masks, "a person", "open the drawer",
                     Path("v.npz"), {})


@pytest.mark.parametrize("suffix", [".npz", ".h5"])
def test_video_files_read_back_the_same(tmp_path, suffix):
    video = a_video()
    back = read_video_file(write_video_file(tmp_path / f"v{suffix}", video))
    assert np.array_equal(back.rgb, video.rgb) and np.array_equal(back.depth, video.depth)
    assert np.array_equal(back.masks, video.masks) and back.intrinsics == video.intrinsics
    assert (back.source, back.sentence, back.clip, back.num_frames) == ("a person", "open the drawer", {}, 5)


def test_a_video_frame_exports_as_an_observation(tmp_path):
    video = a_video()
    item = observation_of(video, 2)
    assert np.array_equal(item.observation.rgb, video.rgb[2]) and np.array_equal(item.part_mask, video.masks[2])
    assert observation_of(video, 0, with_mask=False).part_mask is None
    back = read_observation_file(write_observation_file(tmp_path / "o.npz", item))
    assert np.array_equal(back.part_mask, video.masks[2])
    with pytest.raises(InputError, match="outside"):
        observation_of(video, 5)


def test_video_file_errors_are_named(tmp_path):
    video = a_video()
    path = write_video_file(tmp_path / "v.npz", video)
    data = dict(np.load(path))
    cases = {"one frame": ({"rgb": data["rgb"][:1], "depth": data["depth"][:1], "masks": data["masks"][:1]},
                           "rgb", "at least one future frame"),
             "mm depth": ({"depth": (data["depth"] * 1000).astype(np.uint16)}, "depth", "millimetres"),
             "frame mismatch": ({"depth": data["depth"][:3]}, "depth", "has shape"),
             "one image": ({"rgb": data["rgb"][0]}, "rgb", "(N, H, W, 3)"),
             "masks": ({"masks": data["masks"][:, :, :-1]}, "masks", "has shape"),
             "unknown": ({"part_poses": np.zeros((5, 4, 4))}, "part_poses", "not a field of a video file")}
    for name, (changes, field, text) in cases.items():
        np.savez(tmp_path / "bad.npz", **{**data, **changes})
        with pytest.raises(InputFileError) as info:
            read_video_file(tmp_path / "bad.npz")
        assert info.value.field == field and text in str(info.value), (name, str(info.value))
