"""The file-reading backends of plugins/recorded: the video generator ``recorded`` and the segmenter ``file-mask``."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from partflow_recorded.recorded import RecordedVideoWarning
from test_observation_files import a_video

from partflow.dataset import Clip, write_clip
from partflow.errors import BackendError, ConfigError, InputError, InputFileError
from partflow.guard import running
from partflow.observation_files import write_observation_file
from partflow.types import CameraIntrinsics, PartMask
from partflow.video_files import observation_of, write_video_file


def build(plugins, role: str, name: str, **params):
    return plugins.registry.get(role, name).build(params)


@pytest.fixture()
def files(tmp_path):
    video = a_video(7)
    path = write_video_file(tmp_path / "v.npz", video)
    item = observation_of(video, 0)
    return video, path, item


def test_recorded_returns_the_video_labelled_with_its_source(plugins, files):
    video, path, item = files
    gen = build(plugins, "video_generator", "recorded", path=str(path))
    out = gen.generate(item.observation, "open the drawer", item.mask())
    assert np.array_equal(out.rgb, video.rgb) and np.array_equal(out.masks, video.masks)
    assert not out.oracle and out.part_poses is None
    assert out.source == "recorded video v.npz (made by: a person)"
    assert out.info["frames_used"] == list(range(7)) and out.info["recorded_source"] == "a person"
    assert out.info["warnings"] == [] and not gen.reads_demonstrations()
    assert plugins.registry.get("video_generator", "recorded").oracle is False


def test_recorded_subsamples_and_skips_idle_frames(plugins, files):
    video, path, item = files
    gen = build(plugins, "video_generator", "recorded", path=str(path), num_frames=3, use_masks=False)
    out = gen.generate(item.observation, "t", item.mask())
    assert out.info["frames_used"] == [0, 2, 4, 6] and out.masks is None
    assert np.array_equal(out.rgb, video.rgb[[0, 2, 4, 6]])
    gen = build(plugins, "video_generator", "recorded", path=str(path), first_frame=2, num_frames=2)
    with pytest.warns(RecordedVideoWarning, match="frame 2 differs"):  # frame 2 is not the observation
        out = gen.generate(item.observation, "t", item.mask())
    assert out.info["frames_used"] == [2, 4, 6] and "frame 2 differs" in out.info["warnings"][0]


def test_recorded_reads_a_partflow_record_clip(plugins, tmp_path, files):
    video, _, item = files
    clip = Clip(rgb=video.rgb, depth=video.depth, masks=video.masks, world_from_camera=video.world_from_camera,
                intrinsics=video.intrinsics, suite="testscene", task="hinge", sentence="swing it", camera="front",
                seed=100, source="oracle-rollout (oracle)", part_poses=np.tile(np.eye(4), (7, 1, 1)))
    path = write_clip(tmp_path / "seed_00100.h5", clip)
    out = build(plugins, "video_generator", "recorded", path=str(path)).generate(item.observation, "t", item.mask())
    assert out.source == "recorded video seed_00100.h5 (made by: oracle-rollout (oracle))"
    assert not out.oracle and out.part_poses is None  # the clip's ground-truth poses are not handed on
    assert out.info["clip"] == {"suite": "testscene", "task": "hinge", "camera": "front", "seed": 100}


def test_recorded_refuses_another_camera(plugins, tmp_path, files):
    video, _, item = files
    k = video.intrinsics
    other = replace(video, intrinsics=CameraIntrinsics(k.fx + 5, k.fy, k.cx, k.cy, k.width, k.height))
    path = write_video_file(tmp_path / "k.npz", other)
    with pytest.raises(InputFileError, match="same camera") as info:
        build(plugins, "video_generator", "recorded", path=str(path)).generate(item.observation, "t", item.mask())
    assert info.value.field == "fx/fy/cx/cy"
    small = replace(video, rgb=video.rgb[:, :-2], depth=video.depth[:, :-2], masks=video.masks[:, :-2],
                    intrinsics=CameraIntrinsics(k.fx, k.fy, k.cx, k.cy, k.width, k.height - 2))
    path = write_video_file(tmp_path / "s.npz", small)
    with pytest.raises(InputFileError, match="observation's camera and size"):
        build(plugins, "video_generator", "recorded", path=str(path)).generate(item.observation, "t", item.mask())


def test_recorded_warns_when_the_camera_moved(plugins, tmp_path, files):
    video, _, item = files
    moved = video.world_from_camera.copy()
    moved[0, 3] += 0.05
    path = write_video_file(tmp_path / "m.npz", replace(video, world_from_camera=moved))
    with pytest.warns(RecordedVideoWarning, match="5.0 cm"):
        build(plugins, "video_generator", "recorded", path=str(path)).generate(item.observation, "t", item.mask())


def test_recorded_parameter_errors(plugins, files):
    _, path, item = files
    with pytest.raises(ConfigError, match="needs the video file"):
        build(plugins, "video_generator", "recorded").generate(item.observation, "t", item.mask())
    with pytest.raises(ConfigError, match="has only 6 frames"):
        build(plugins, "video_generator", "recorded", path=str(path), num_frames=9).generate(item.observation, "t",
                                                                                            item.mask())
    with pytest.raises(ConfigError, match="leaves no future frame"):
        build(plugins, "video_generator", "recorded", path=str(path), first_frame=6).generate(item.observation, "t",
                                                                                             item.mask())
    with pytest.raises(InputFileError, match="does not exist"):
        build(plugins, "video_generator", "recorded", path="nope.npz").generate(item.observation, "t", item.mask())


def test_file_mask_returns_the_files_mask(plugins, tmp_path, files):
    _, _, item = files
    path = write_observation_file(tmp_path / "o.npz", item)
    seg = build(plugins, "segmenter", "file-mask", path=str(path))
    mask = seg.segment(item.observation, "t")
    assert isinstance(mask, PartMask) and np.array_equal(mask.mask, item.part_mask)
    assert mask.source == "file-mask (o.npz)" and plugins.registry.get("segmenter", "file-mask").oracle is False


def test_file_mask_errors(plugins, tmp_path, files):
    _, _, item = files
    with pytest.raises(ConfigError, match="needs the observation file"):
        build(plugins, "segmenter", "file-mask").segment(item.observation, "t")
    bare = write_observation_file(tmp_path / "bare.npz", replace(item, part_mask=None))
    seg = build(plugins, "segmenter", "file-mask", path=str(bare))
    with pytest.raises(BackendError, match="part_mask.*is not in the file.*segmenter.name"), running(seg):
        seg.segment(item.observation, "t")
    path = write_observation_file(tmp_path / "o.npz", item)
    other = replace(item.observation, rgb=item.observation.rgb[::-1].copy())
    with pytest.raises(InputError, match="another image"):
        build(plugins, "segmenter", "file-mask", path=str(path)).segment(other, "t")
