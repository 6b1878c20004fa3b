"""Errored episodes are their own status: a backend that raises is an error, never a robot failure.

Fast tests on synthetic backends (the closed loop, the guard that names a backend, the checks a resume runs on
results.json); the Meta-World tests drive `partflow eval` through a backend that raises mid-episode.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from partflow.closed_loop import run_episode
from partflow.config import resolve_config
from partflow.end_effector import EndEffectorFacts
from partflow.errors import BackendError, EpisodeError, InputError, PartLeftFrameError, PlanningError, UnreachableError
from partflow.guard import running
from partflow.interfaces import Embodiment, GripperModel, Scene, Segmenter, Suite, Tracker, VideoGenerator
from partflow.registry import BackendRegistry
from partflow.results import check_records, episode_status
from partflow.robots import Meeting, RobotDriver, RobotPlacement, Simulator, Support
from partflow.session import Backends
from partflow.types import CameraIntrinsics, Observation


class _Driver(RobotDriver):
    """A robot that stands still: the episodes here end in planning, before any command."""

    def __init__(self) -> None:
        self.steps = 0

    def placement(self):
        return RobotPlacement(np.eye(4))

    def ee_pose(self):
        return np.eye(4)

    def command_pose(self, pose):
        raise AssertionError("these episodes never execute a plan")

    def command_gripper(self, width):
        raise AssertionError("these episodes never execute a plan")

    def joint_state(self):
        return np.zeros(7)

    def step(self):
        self.steps += 1

    def is_holding(self):
        return False


class _Scene(Scene):
    task = "open the thing"
    task_name = "thing"

    def __init__(self) -> None:
        self._driver: _Driver | None = None

    @property
    def cameras(self):
        return ("cam",)

    @property
    def max_steps(self):
        return 50

    @property
    def driver(self):
        assert self._driver is not None, "reset the scene first"
        return self._driver

    def reset(self, seed):
        self._driver = _Driver()

    def observe(self, camera):
        return Observation(np.zeros((8, 8, 3), np.uint8), np.ones((8, 8), np.float32),
                           CameraIntrinsics(8.0, 8.0, 4.0, 4.0, 8, 8), np.eye(4), camera=camera)

    def part_ids(self):
        return np.array([1], np.int32)

    def success(self):
        return False


class _Suite(Suite):
    offers = (Support(Simulator.MUJOCO, Meeting.ADOPT, "arm"),)
    tasks = ("thing",)

    def robot_support(self):
        return self.offers[0]

    def make_scene(self, task, embodiment=None):
        return _Scene()


class _RaisingSegmenter(Segmenter):
    def __init__(self, exc: Exception):
        super().__init__()
        self.exc = exc
        self.backend_name, self.backend_distribution = "flaky", "flaky-dist 1.2"

    def segment(self, observation, task):
        raise self.exc


class _Unused(VideoGenerator, Tracker):
    role = "video_generator"

    def generate(self, observation, task, mask):
        raise AssertionError("never reached")

    def track(self, video, queries, mask):
        raise AssertionError("never reached")


class _Arm(Embodiment):
    supports = (Support(Simulator.MUJOCO, Meeting.ADOPT, "arm"),)

    def end_effector(self):
        return EndEffectorFacts(approach_distance_m=0.05)

    def gripper_model(self):
        return GripperModel(0.08, 0.04, (((0.0, 0.0, 0.0), (0.01, 0.01, 0.02)),))

    def flange_from_gripper(self):
        return np.eye(4)

    def solve_ik(self, flange_pose, initial=None):
        return np.zeros(7)

    def forward_kinematics(self, joints):
        return np.eye(4)


def _episode(exc: Exception, max_replans: int = 3):
    config = resolve_config({}, BackendRegistry())
    backends = Backends(_RaisingSegmenter(exc), _Unused(), _Unused(), None, _Arm(), suite=_Suite())
    assert backends.check_pairing() == _Suite.offers[0]  # the pair is checked first, as a session does
    scene = _Scene()
    scene.reset(0)
    result = run_episode(backends, config, scene, "thing", "cam", 0, max_replans=max_replans)
    assert scene.driver.steps == 0, "planning failed every time: the robot never moved"
    return result


@pytest.mark.parametrize("exc", [PlanningError("too few tracks"), PartLeftFrameError("left"), UnreachableError("far")])
def test_a_planning_outcome_is_an_ordinary_failure_and_the_loop_replans(exc):
    result = _episode(exc)
    assert result.status == "failure" and not result.success and result.error is None
    assert result.replans == 3 and len(result.attempts) == 4
    assert all("segmenter 'flaky' (flaky-dist 1.2)" in a["error"] for a in result.attempts)


@pytest.mark.parametrize("exc", [InputError("track points must have dtype float32"), ValueError("bad"),
                                 ZeroDivisionError("x"), KeyError("k")])
def test_any_other_exception_is_an_errored_episode_that_names_the_backend(exc):
    result = _episode(exc)
    assert result.status == "error" and not result.success
    assert len(result.attempts) == 1, "an error stops the episode: no replans on a broken backend"
    error = result.error
    assert (error["role"], error["backend"], error["distribution"]) == ("segmenter", "flaky", "flaky-dist 1.2")
    assert error["type"] == type(exc).__name__
    assert error["message"].startswith("segmenter 'flaky' (flaky-dist 1.2): ")
    assert "Traceback" in error["traceback"]
    assert json.loads(json.dumps(result.to_dict()))["status"] == "error"


def test_the_guard_keeps_an_outcome_type_and_wraps_an_error():
    backend = _RaisingSegmenter(ValueError())
    with pytest.raises(PartLeftFrameError, match=r"^segmenter 'flaky' \(flaky-dist 1.2\): gone$"), running(backend):
        raise PartLeftFrameError("gone")
    with pytest.raises(BackendError, match=r"^segmenter 'flaky' \(flaky-dist 1.2\): InputError: bad dtype$") as info, \
            running(backend):
        raise InputError("bad dtype")
    assert isinstance(info.value.cause, InputError)


def _record(task="a", camera="c", seed=0, **extra):
    return {"task": task, "camera": camera, "seed": seed, "success": False, "replans": 0, "steps": 3, **extra}


def test_check_records_drops_missing_wrong_typed_and_duplicate_records_and_says_why():
    records = [_record(seed=0), {"camera": "c", "seed": 1}, _record(seed="0"), _record(seed=0), _record(seed=2,
               success="yes"), _record(seed=3, status="crashed"), "junk", _record(seed=4, status="error")]
    checked = check_records(records)
    assert [r["seed"] for r in checked.episodes] == [0, 4]
    reasons = " | ".join(checked.dropped)
    assert len(checked.dropped) == 6
    for words in ("no 'task'", "'seed' is '0', not an integer", "duplicate of a/c/seed 0", "'success' is 'yes'",
                  "'status' is 'crashed'", "not an object"):
        assert words in reasons, reasons
    assert episode_status(checked.episodes[1]) == "error"
    assert episode_status(_record(success=True)) == "success"  # records from before statuses existed


# ----------------------------------------------------------------------------------------------------------------------
# Meta-World: `partflow eval` through a tracker that raises mid-episode


@pytest.fixture()
def broken_oracle_tracker(monkeypatch):
    """The oracle tracker raises the InputError a user saw; undo() repairs it."""
    from partflow_oracles.backends import OracleTracker

    original = OracleTracker.track

    def broken(self, video, queries, mask):
        raise InputError("track points must have dtype float32")

    monkeypatch.setattr(OracleTracker, "track", broken)
    return lambda: monkeypatch.setattr(OracleTracker, "track", original)


def _evaluate(out, seeds, **kwargs):
    from partflow.config import load_config_file
    from partflow.evaluation import evaluate
    from partflow.plugins import load_plugins

    raw = load_config_file("examples/metaworld-oracle.toml")
    config = resolve_config(raw, load_plugins().registry, [], source="examples/metaworld-oracle.toml")
    return evaluate(config, raw, ["faucet-open"], ["corner"], seeds, out, progress=False, **kwargs)


def test_eval_stops_at_an_errored_episode_and_a_resume_reruns_it(tmp_path, broken_oracle_tracker, capsys):
    with pytest.raises(EpisodeError, match=r"1 episode\(s\) errored .*tracker 'oracle' \(partflow-oracles"):
        _evaluate(tmp_path, [0, 1])
    assert "error: faucet-open/corner/seed 0: tracker 'oracle'" in capsys.readouterr().err
    results = json.loads((tmp_path / "results.json").read_text())
    assert [(e["seed"], e["status"]) for e in results["episodes"]] == [(0, "error")], "it stops at the first error"
    assert results["summary"]["errors"] == 1 and results["summary"]["overall"] == 0.0
    assert "| errored episodes |" in (tmp_path / "results.md").read_text()
    broken_oracle_tracker()  # the backend is repaired: the same folder now gives what a fresh folder gives
    summary = _evaluate(tmp_path, [0])
    assert summary["errors"] == 0 and summary["successes"] == 1
    episodes = json.loads((tmp_path / "results.json").read_text())["episodes"]
    assert [(e["seed"], e["status"]) for e in episodes] == [(0, "success")]
    assert episodes[0]["backends"]["tracker"].startswith("oracle (partflow-oracles ")


def test_keep_going_records_every_errored_episode_then_fails(tmp_path, broken_oracle_tracker):
    with pytest.raises(EpisodeError, match=r"^2 episode\(s\) errored; first"):
        _evaluate(tmp_path, [0, 1], keep_going=True)
    episodes = json.loads((tmp_path / "results.json").read_text())["episodes"]
    assert [(e["seed"], e["status"], e["error"]["role"]) for e in episodes] == [(0, "error", "tracker"),
                                                                                 (1, "error", "tracker")]


def test_run_exits_1_on_a_backend_error_and_names_it(tmp_path, broken_oracle_tracker, capsys):
    from partflow.cli import main

    code = main(["run", "--config", "examples/metaworld-oracle.toml", "--set", "run.task=faucet-open", "--out",
                 str(tmp_path)])
    err = capsys.readouterr().err
    assert code == 1, err
    assert "backend error (not a robot failure): tracker 'oracle' (partflow-oracles" in err
    assert "InputError: track points must have dtype float32" in err
    episode = json.loads((tmp_path / "episode.json").read_text())
    assert episode["status"] == "error" and episode["error"]["role"] == "tracker"
