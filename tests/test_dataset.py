"""Tests of the demonstration-clip format and recorder (:mod:`partflow.dataset`, ``partflow record``) on ``testscene``."""

from __future__ import annotations

import json
import os

import h5py
import numpy as np
import pytest

from partflow.errors import ConfigError, DatasetError
from partflow.types import CameraIntrinsics, RGBDVideo

os.environ.setdefault("MUJOCO_GL", "egl")

from partflow import dataset  # noqa: E402
from partflow.dataset import (  # noqa: E402
    FORMAT_VERSION,
    Clip,
    check_seeds,
    clip_path,
    list_clips,
    read_clip,
    record,
    validate_dir,
    write_clip,
)


def make_clip(n: int = 4, h: int = 12, w: int = 16, seed: int = 3, poses: bool = True) -> Clip:
    """A synthetic clip with random content (every field set)."""
    rng = np.random.default_rng(seed)
    depth = rng.uniform(0.3, 2.0, (n, h, w)).astype(np.float32)
    depth[:, 0, 0] = 0.0  # a pixel without a measurement
    part_poses = None
    if poses:
        part_poses = np.repeat(np.eye(4)[None], n, axis=0)
        part_poses[:, :3, 3] = rng.normal(size=(n, 3))
    wfc = np.eye(4)
    wfc[:3, 3] = [0.1, -0.2, 1.5]
    return Clip(rgb=rng.integers(0, 256, (n, h, w, 3), dtype=np.uint8), depth=depth,
                masks=rng.random((n, h, w)) > 0.5, world_from_camera=wfc,
                intrinsics=CameraIntrinsics(fx=20.0, fy=21.0, cx=7.5, cy=5.5, width=w, height=h), suite="testscene",
                task="hinge", sentence="open the door", camera="front", seed=seed, source="testscene-oracle (oracle)",
                part_poses=part_poses, created="2025-01-01T00:00:00+00:00")


def assert_same(a: Clip, b: Clip) -> None:
    for name in ("rgb", "depth", "masks", "world_from_camera"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape, name
        np.testing.assert_array_equal(x, y, err_msg=name)
    if a.part_poses is None:
        assert b.part_poses is None
    else:
        np.testing.assert_array_equal(a.part_poses, b.part_poses)
        assert b.part_poses.dtype == np.float64
    for name in ("suite", "task", "sentence", "camera", "seed", "source", "created", "format_version", "intrinsics"):
        assert getattr(a, name) == getattr(b, name), name


def rewrite(path, name: str, value=None, *, drop: bool = False) -> None:
    """Replace (or delete) dataset ``name`` in a written clip file."""
    with h5py.File(path, "r+") as f:
        del f[name]
        if not drop:
            f.create_dataset(name, data=value)


# ----------------------------------------------------------------------------------------------------------------------
# the format


@pytest.mark.parametrize("poses", [True, False])
def test_round_trip(tmp_path, poses):
    clip = make_clip(poses=poses)
    path = write_clip(clip_path(tmp_path, "hinge", "front", 3), clip)
    assert path == tmp_path / "hinge" / "front" / "seed_00003.h5"
    assert not list(path.parent.glob("*.tmp"))  # the temporary file was renamed into place
    back = read_clip(path)
    assert back.path == path
    assert_same(clip, back)
    with h5py.File(path, "r") as f:
        assert f.attrs["format_version"] == FORMAT_VERSION
        assert f["rgb"].chunks == (1, 12, 16, 3) and f["rgb"].compression == "gzip"
        assert f["masks"].dtype == np.bool_ and f["depth"].dtype == np.float32
        assert ("part_poses" in f) == poses
    video = back.video()
    assert isinstance(video, RGBDVideo) and video.oracle and video.num_frames == 4
    np.testing.assert_array_equal(video.masks, clip.masks)


def test_clip_path_and_listing(tmp_path):
    assert clip_path("root", "door-open", "corner", 100).as_posix() == "root/door-open/corner/seed_00100.h5"
    with pytest.raises(ValueError):
        clip_path("root", "a/b", "corner", 1)
    for task, cam, seed in [("slide", "front", 2), ("hinge", "side", 1), ("hinge", "front", 1)]:
        write_clip(clip_path(tmp_path, task, cam, seed), make_clip(seed=seed))
    (tmp_path / "hinge" / "front" / "notes.txt").write_text("not a clip")
    names = [p.relative_to(tmp_path).as_posix() for p in list_clips(tmp_path)]
    assert names == ["hinge/front/seed_00001.h5", "hinge/side/seed_00001.h5", "slide/front/seed_00002.h5"]
    assert [p.parent.name for p in list_clips(tmp_path, tasks=["hinge"], cameras=["side"])] == ["side"]


def test_truncated_file_is_reported_with_its_path(tmp_path):
    path = write_clip(tmp_path / "clip.h5", make_clip(h=40, w=50))
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(DatasetError, match="truncated or corrupt") as err:
        read_clip(path)
    assert str(path) in str(err.value)
    path.write_bytes(b"not an hdf5 file at all")
    with pytest.raises(DatasetError, match="truncated or corrupt"):
        read_clip(path)
    with pytest.raises(DatasetError, match="does not exist"):
        read_clip(tmp_path / "missing.h5")


@pytest.mark.parametrize(("field", "change", "message"), [
    ("rgb", lambda c: c.rgb.astype(np.float32), "rgb: dtype must be uint8"),
    ("depth", lambda c: c.depth.astype(np.float64), "depth: dtype must be float32"),
    ("masks", lambda c: c.masks.astype(np.uint8), "masks: dtype must be bool"),
    ("masks", None, "masks: dataset is missing"),
    ("depth", lambda c: np.where(np.arange(12)[None, :, None] == 5, np.float32(np.nan), c.depth), "depth: contains NaN"),
    ("depth", lambda c: -c.depth, "depth: has negative values"),
    ("depth", lambda c: c.depth[:, :-1], "depth: shape must be"),
    ("rgb", lambda c: c.rgb[:1], "rgb: a clip needs at least 2 frames"),
    ("part_poses", lambda c: c.part_poses[:-1], "part_poses: must be a"),
    ("part_poses", lambda c: c.part_poses * 2, "part_poses: last row"),
    ("world_from_camera", lambda c: np.full((4, 4), np.inf), "world_from_camera: contains NaN"),
])
def test_bad_dataset_names_file_and_field(tmp_path, field, change, message):
    clip = make_clip()
    path = write_clip(tmp_path / "clip.h5", clip)
    rewrite(path, field, None if change is None else change(clip), drop=change is None)
    with pytest.raises(DatasetError, match=message) as err:
        read_clip(path)
    assert str(path) in str(err.value)


@pytest.mark.parametrize(("name", "value", "message"), [
    ("format_version", 99, "format_version: unknown version 99"),
    ("seed", "three", "seed: attribute must be an integer"),
    ("fx", "wide", "fx: attribute must be a number"),
    ("width", 17, "width/height"),
    ("sentence", None, "sentence: attribute is missing"),
])
def test_bad_attribute_names_file_and_field(tmp_path, name, value, message):
    path = write_clip(tmp_path / "clip.h5", make_clip())
    with h5py.File(path, "r+") as f:
        if value is None:
            del f.attrs[name]
        else:
            f.attrs[name] = value
    with pytest.raises(DatasetError, match=message) as err:
        read_clip(path)
    assert str(path) in str(err.value)


def test_bad_clip_is_never_written(tmp_path):
    clip = make_clip()
    clip.depth[1, 2, 3] = np.nan
    path = tmp_path / "clip.h5"
    with pytest.raises(DatasetError, match="depth: contains NaN"):
        write_clip(path, clip)
    assert not path.exists() and not list(tmp_path.iterdir())


def test_validate_dir(tmp_path):
    good = write_clip(clip_path(tmp_path, "hinge", "front", 1), make_clip(seed=1))
    bad = write_clip(clip_path(tmp_path, "hinge", "front", 2), make_clip(seed=2))
    bad.write_bytes(bad.read_bytes()[:100])
    report = dict(validate_dir(tmp_path))
    assert report[good] is None
    assert isinstance(report[bad], DatasetError) and str(bad) in str(report[bad])


def test_eval_seeds_are_refused():
    with pytest.raises(ConfigError, match="evaluation seeds"):
        check_seeds("metaworld", [20, 100])
    check_seeds("metaworld", range(100, 105))
    check_seeds("testscene", range(0, 5))
    with pytest.raises(ConfigError, match="seed"):
        check_seeds("testscene", [3], forbidden_seeds=range(0, 5))


# ----------------------------------------------------------------------------------------------------------------------
# recording on the test scene


@pytest.fixture(scope="module")
def testscene_suite(small_testscene):
    return small_testscene


def test_record_and_resume(tmp_path, testscene_suite):
    out = tmp_path / "demos"
    summary = record(testscene_suite, out, tasks=["hinge", "slide"], cameras=["front"], seeds=[100, 101],
                     num_frames=3, progress=False)
    assert len(summary.recorded) == 4 and not summary.skipped
    assert list_clips(out) == sorted(summary.recorded)
    assert all(err is None for _, err in validate_dir(out))
    clip = read_clip(clip_path(out, "slide", "front", 101))
    assert (clip.suite, clip.task, clip.sentence, clip.camera, clip.seed) == ("testscene", "slide", "pull the drawer",
                                                                             "front", 101)
    assert clip.num_frames == 4 and clip.rgb.shape == (4, 48, 64, 3) and clip.part_poses.shape == (4, 4, 4)
    assert clip.source == "testscene-oracle (oracle)" and clip.video().oracle
    assert clip.masks[0].any() and not np.array_equal(clip.part_poses[0], clip.part_poses[-1])

    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["suite"] == "testscene" and manifest["num_frames"] == 3 and manifest["seeds"] == [100, 101]
    assert manifest["recorded"] == 4 and manifest["wall_time_s"] >= 0
    assert [(c["task"], c["seed"]) for c in manifest["clips"]] == [("hinge", 100), ("hinge", 101), ("slide", 100),
                                                                  ("slide", 101)]

    mtimes = {p: p.stat().st_mtime_ns for p in summary.recorded}
    calls = []

    def counting_future(scene, camera, n):
        calls.append((scene.task_name, camera, scene.seed))
        return scene.oracle_future(camera, n)

    again = record(testscene_suite, out, generator=counting_future, tasks=["hinge", "slide"], cameras=["front"],
                   seeds=[100, 101], num_frames=3, progress=False)
    assert not again.recorded and len(again.skipped) == 4 and not calls
    assert {p: p.stat().st_mtime_ns for p in summary.recorded} == mtimes
    assert json.loads((out / "manifest.json").read_text())["skipped"] == 4

    # a damaged clip and a clip of another length are recorded again, the rest is kept
    damaged = clip_path(out, "hinge", "front", 101)
    damaged.write_bytes(damaged.read_bytes()[:500])
    third = record(testscene_suite, out, generator=counting_future, tasks=["hinge"], cameras=["front"],
                   seeds=[100, 101], num_frames=3, progress=False)
    assert third.recorded == [damaged] and calls == [("hinge", "front", 101)]
    assert read_clip(damaged).seed == 101


def test_record_writes_no_clip_of_a_failed_expert(tmp_path, testscene_suite, monkeypatch):
    probe = testscene_suite.make_scene("slide")
    scene_cls = type(probe)
    probe.close()
    original = scene_cls.oracle_future

    def future_with_expert_flag(self, camera, n, **options):
        video = original(self, camera, n, **options)
        video.info["expert_success"] = self.seed != 101                    # the expert fails on seed 101
        return video

    monkeypatch.setattr(scene_cls, "oracle_future", future_with_expert_flag)
    out = tmp_path / "demos"
    stale = clip_path(out, "slide", "front", 101)                          # an earlier clip of that episode goes too
    stale.parent.mkdir(parents=True)
    stale.write_bytes(b"not a clip")
    summary = record(testscene_suite, out, tasks=["slide"], cameras=["front"], seeds=[100, 101, 102], num_frames=3,
                     progress=False)
    assert summary.failed == [stale] and not stale.exists()
    assert list_clips(out) == sorted(summary.recorded) == [clip_path(out, "slide", "front", s) for s in (100, 102)]
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["expert_failed"] == 1 and manifest["recorded"] == 2
    assert [c["status"] for c in manifest["clips"]] == ["recorded", "expert-failed", "recorded"]
    # a generated future (not an oracle's) is written whatever its video says of the expert
    generated = record(testscene_suite, tmp_path / "other", generator=lambda sc, cam, n: sc.oracle_future(cam, n),
                       tasks=["slide"], cameras=["front"], seeds=[101], num_frames=3, progress=False)
    assert len(generated.recorded) == 1 and not generated.failed


def test_record_checks_its_inputs(tmp_path, testscene_suite):
    with pytest.raises(ConfigError, match="unknown task"):
        record(testscene_suite, tmp_path, tasks=["nope"], seeds=[1], progress=False)
    with pytest.raises(ConfigError, match="unknown camera"):
        record(testscene_suite, tmp_path, tasks=["lift"], cameras=["top"], seeds=[1], progress=False)
    with pytest.raises(ConfigError, match="evaluation seeds"):
        record(testscene_suite, tmp_path, seeds=[1], suite_name="metaworld", progress=False)

    def maskless(scene, camera, n):
        video = scene.oracle_future(camera, n)
        video.masks = None
        return video

    with pytest.raises(DatasetError, match="no per-frame part masks"):
        record(testscene_suite, tmp_path, generator=maskless, tasks=["lift"], cameras=["front"], seeds=[1],
               num_frames=2, progress=False)
    assert not list_clips(tmp_path)


def test_record_with_a_registry_video_generator(tmp_path, testscene_suite):
    from partflow.plugins import load_plugins

    registry = load_plugins().registry
    generator = registry.get("video_generator", "oracle-rollout").build({"num_frames": 2})
    summary = record(testscene_suite, tmp_path, generator=generator, tasks=["lift"], cameras=["side"], seeds=[7],
                     num_frames=2, progress=False)
    clip = read_clip(summary.recorded[0])
    assert clip.num_frames == 3 and clip.camera == "side" and clip.video().oracle
    with pytest.raises(DatasetError, match="made 3 frames, 5 were asked"):
        record(testscene_suite, tmp_path / "other", generator=generator, tasks=["lift"], cameras=["side"], seeds=[7],
               num_frames=4, progress=False)


# ----------------------------------------------------------------------------------------------------------------------
# the command line


def test_cli_record_on_testscene(tmp_path, capsys):
    import mujoco  # noqa: F401
    import partflow_testscene  # noqa: F401

    from partflow.cli import main

    out = tmp_path / "rec"
    argv = ["record", "--suite", "testscene", "--tasks", "hinge", "--cameras", "front,side", "--seeds", "100-101",
            "--frames", "2", "--set", "suite.width=64", "--set", "suite.height=48", "--no-progress", "--out", str(out)]
    assert main(argv) == 0
    assert "4 clips recorded, 0 skipped" in capsys.readouterr().out
    clips = list_clips(out)
    assert len(clips) == 4 and all(read_clip(p).rgb.shape == (3, 48, 64, 3) for p in clips)
    assert main(argv) == 0
    assert "0 clips recorded, 4 skipped" in capsys.readouterr().out


def test_cli_record_refuses_metaworld_eval_seeds(tmp_path, capsys, monkeypatch):
    from partflow import cli

    def no_plugins(*args, **kwargs):
        raise AssertionError("the seeds must be refused before any plugin or suite is loaded")

    monkeypatch.setattr(cli, "load_plugins", no_plugins)
    code = cli.main(["record", "--suite", "metaworld", "--seeds", "0-4", "--out", str(tmp_path / "x")])
    assert code == 2
    err = capsys.readouterr().err
    assert "evaluation seeds" in err and "0, 1, 2, 3, 4" in err
    assert not (tmp_path / "x").exists()


def test_cli_record_rejects_other_overrides(tmp_path, capsys):
    from partflow.cli import main

    assert main(["record", "--suite", "testscene", "--set", "tracker.name=oracle", "--out", str(tmp_path)]) == 2
    assert "only suite.key=value" in capsys.readouterr().err


def test_core_module_imports_no_simulator():
    import subprocess
    import sys

    code = ("import sys, partflow.dataset; bad = [m for m in ('mujoco', 'metaworld', 'torch') if m in sys.modules]; "
            "print(bad); sys.exit(1 if bad else 0)")
    assert subprocess.run([sys.executable, "-c", code], capture_output=True).returncode == 0
    assert dataset.FORMAT_VERSION == 1
