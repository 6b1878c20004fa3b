"""``partflow plan --observation FILE``: planning from files with no suite (the shipped example, the errors a user meets),
and the round trip: a recorded clip exported to files plans the same as the simulation it was recorded in."""

from __future__ import annotations

import json
from pathlib import Path

import mujoco  # noqa: F401  (the round trip renders the test scene)
import numpy as np
import pytest

from partflow.cli import main
from partflow.config import resolve_config
from partflow.dataset import clip_path, record
from partflow.file_planning import GENERIC_GRIPPER
from partflow.observation_files import read_observation_file, write_observation_file
from partflow.planner import Planner
from partflow.session import build_backends, open_scene
from partflow.video_files import observation_of, read_video_file

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "plan-from-files"
OBSERVATION = EXAMPLE / "observation.npz"
FUTURE = EXAMPLE / "future.h5"


def plan_files(out: Path, *extra: str, observation: Path = OBSERVATION) -> int:
    return main(["plan", "--observation", str(observation), "--task", "open the door", "--set",
                 "video_generator.name=recorded", "--set", f"video_generator.path={FUTURE}", *extra, "--out", str(out)])


def test_the_example_command_writes_the_plan_and_its_picture(tmp_path, capsys):
    assert plan_files(tmp_path / "x") == 0
    assert (tmp_path / "x" / "plan.png").stat().st_size > 10_000 and (tmp_path / "x" / "config.toml").exists()
    record_ = json.loads((tmp_path / "x" / "plan.json").read_text())
    assert record_["reliable"] and record_["oracles"] == [] and record_["suite"] is None
    assert record_["video"]["oracle"] is False and record_["video"]["source"].startswith("recorded video future.h5")
    assert record_["mask"]["source"] == "file-mask (observation.npz)" and record_["grasp"]["kind"] == "grasp"
    assert record_["gripper"].startswith("generic") and record_["observation"] == str(OBSERVATION)
    last = np.array(record_["part_poses"][-1])
    turned = np.degrees(np.arccos((np.trace(last[:3, :3]) - 1) / 2))
    assert 60 < turned < 100, turned  # the expert opens the door about 80 deg
    assert "plan written to" in capsys.readouterr().out


def test_the_example_plans_with_text_seg_instead_of_the_file_mask(tmp_path):
    """No mask from anywhere but the image and the sentence: the shipped text-seg checkpoint finds a handle-sized part
    (within 30% of the file mask's area) in the example observation, and the plan turns the door as with the file's
    mask."""
    assert plan_files(tmp_path / "t", "--set", "segmenter.name=text-seg") == 0
    record_ = json.loads((tmp_path / "t" / "plan.json").read_text())
    assert record_["reliable"] and record_["oracles"] == [] and record_["mask"]["source"].startswith("text-seg")
    truth = int(read_observation_file(OBSERVATION).part_mask.sum())
    assert abs(record_["mask"]["area_px"] - truth) <= 0.3 * truth, (record_["mask"]["area_px"], truth)
    last = np.array(record_["part_poses"][-1])
    turned = np.degrees(np.arccos((np.trace(last[:3, :3]) - 1) / 2))
    assert 60 < turned < 100, turned


def test_the_example_files_are_small_and_valid():
    item = read_observation_file(OBSERVATION)
    assert item.part_mask is not None and item.track_mask is not None and item.sentence == "open the door"
    assert OBSERVATION.stat().st_size < 400_000 and FUTURE.stat().st_size < 1_000_000
    assert read_video_file(FUTURE).num_frames == 9


def test_a_config_file_without_a_suite(tmp_path):
    config = tmp_path / "files.toml"
    config.write_text(f'[segmenter]\nname = "file-mask"\n\n[video_generator]\nname = "recorded"\npath = "{FUTURE}"\n\n'
                      '[tracker]\nname = "lucas-kanade"\n')
    assert main(["plan", "--config", str(config), "--observation", str(OBSERVATION), "--out", str(tmp_path / "o")]) == 0
    record_ = json.loads((tmp_path / "o" / "plan.json").read_text())
    assert record_["task"] == "open the door"  # the file's sentence, no --task given
    assert record_["grasp"] is None and record_["tracks"]["source"] == "lucas-kanade"  # no grasp detector configured


@pytest.mark.parametrize("override,text", [("segmenter.name=sim-mask", "segmenter:sim-mask"),
                                           ("tracker.name=oracle", "tracker:oracle"),
                                           ("video_generator.name=oracle-rollout", "video_generator:oracle-rollout")])
def test_oracle_backends_are_refused_without_a_suite(tmp_path, capsys, override, text):
    assert main(["plan", "--observation", str(OBSERVATION), "--set", override, "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "oracle backends read a simulator's ground truth" in err and text in err


def test_cli_errors_are_named(tmp_path, capsys):
    testscene = Path(__file__).resolve().parents[1] / "examples" / "testscene.toml"
    cases = [(["plan", "--out", str(tmp_path / "a")], "needs --config FILE"),
             (["plan", "--config", str(testscene), "--task", "x", "--out", str(tmp_path / "b")], "--task goes with"),
             (["plan", "--config", str(testscene), "--observation", str(OBSERVATION), "--out", str(tmp_path / "c")],
              "without a suite"),
             (["plan", "--observation", str(OBSERVATION), "--out", str(tmp_path / "d")], "needs the video file")]
    for argv, text in cases:
        assert main(argv) == 2, argv
        assert text in capsys.readouterr().err, argv


def test_a_file_without_mask_needs_another_segmenter(tmp_path, capsys):
    item = read_observation_file(OBSERVATION)
    item.part_mask = item.track_mask = None
    bare = write_observation_file(tmp_path / "bare.npz", item)
    assert plan_files(tmp_path / "x", observation=bare) == 2
    err = capsys.readouterr().err
    assert "field 'part_mask': is not in the file" in err and "--set segmenter.name=" in err


def test_a_bad_file_stops_before_anything_is_written(tmp_path, capsys):
    data = dict(np.load(OBSERVATION))
    data["depth"] = (data["depth"] * 1000).astype(np.uint16)
    np.savez(tmp_path / "mm.npz", **data)
    assert plan_files(tmp_path / "x", observation=tmp_path / "mm.npz") == 2
    assert "DepthUnitsError" in capsys.readouterr().err and not (tmp_path / "x").exists()
    item = read_observation_file(OBSERVATION)
    item.sentence = ""
    write_observation_file(tmp_path / "quiet.npz", item)
    assert main(["plan", "--observation", str(tmp_path / "quiet.npz"), "--out", str(tmp_path / "y")]) == 2
    assert "no task sentence: pass --task" in capsys.readouterr().err


# ----------------------------------------------------------------------------------------------------------------------
# the round trip


@pytest.fixture(scope="module")
def recorded(plugins, tmp_path_factory):
    """A small testscene clip (hinge, 160x120, 8 future frames) and the suite's config to plan on it in simulation."""
    root = tmp_path_factory.mktemp("roundtrip")
    raw = {"suite": {"name": "testscene", "width": 160, "height": 120, "num_frames": 8},
           "run": {"task": "hinge", "camera": "front", "seed": 100}, "segmenter": {"name": "sim-mask"},
           "video_generator": {"name": "oracle-rollout", "num_frames": 8}, "tracker": {"name": "lucas-kanade"},
           "grasp_detector": {"name": "antipodal"}}
    config = resolve_config(raw, plugins.registry)
    backends = build_backends(config, plugins.registry)
    record(backends.suite, root / "clips", tasks=["hinge"], cameras=["front"], seeds=[100], num_frames=8,
           progress=False)
    clip = clip_path(root / "clips", "hinge", "front", 100)
    observation = write_observation_file(root / "observation.npz", observation_of(read_video_file(clip)))
    return raw, clip, observation, root


def sim_plan(plugins, raw: dict, tracker: str):
    """The plan in simulation: sim-mask, the oracle future, ``tracker``, antipodal with the generic gripper."""
    config = resolve_config(raw, plugins.registry, [f"tracker.name={tracker}"])
    backends = build_backends(config, plugins.registry)
    with open_scene(backends, config) as scene:
        backends.bind_scene(scene)
        planner = Planner(backends.segmenter, backends.video_generator, backends.tracker, backends.grasp_detector,
                          None, config.planner, gripper=GENERIC_GRIPPER)
        return planner.plan(scene.observe("front"), scene.task), scene.task


@pytest.mark.parametrize("tracker,tolerance", [("lucas-kanade", 1e-9), ("rgbd-rigid", 1e-4)])
def test_a_clip_exported_to_files_plans_as_in_simulation(plugins, recorded, tracker, tolerance):
    raw, clip, observation, root = recorded
    plan, task = sim_plan(plugins, raw, tracker)
    out = root / f"files-{tracker}"
    assert main(["plan", "--observation", str(observation), "--task", task, "--set", "video_generator.name=recorded",
                 "--set", f"video_generator.path={clip}", "--set", f"tracker.name={tracker}", "--out", str(out)]) == 0
    files = json.loads((out / "plan.json").read_text())
    assert plan.video.oracle and not files["video"]["oracle"]  # the same frames, labelled for what they are
    assert files["mask"]["area_px"] == plan.mask.area and files["tracks"]["points"] == plan.tracks.num_points
    np.testing.assert_allclose(files["part_poses"], plan.part_poses, atol=tolerance)
    np.testing.assert_allclose(files["trajectory"], plan.trajectory, atol=tolerance)
    np.testing.assert_allclose(files["grasp"]["pose"], plan.grasp.pose, atol=tolerance)
    turned = np.degrees(np.arccos((np.trace(plan.part_poses[-1][:3, :3]) - 1) / 2))
    assert turned > 45  # the hinge really turns (so two empty plans could not pass)
