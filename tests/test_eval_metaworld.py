"""`partflow eval` on Meta-World: a CI-sized closed-loop smoke test, the results files, and resuming after a kill."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import metaworld  # noqa: F401

from partflow.execution import ExecutionOutcome

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "examples" / "metaworld-oracle.toml"
SMOKE_TASKS = "door-close,button-press-topdown,faucet-open"


def _eval(out: Path, *args: str) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "partflow.cli", "eval", "--config", str(CONFIG), "--out", str(out), "--no-progress",
           *args]
    return subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, "MUJOCO_GL": "egl"})


def test_smoke_three_tasks_one_camera_two_seeds(tmp_path):
    run = _eval(tmp_path, "--tasks", SMOKE_TASKS, "--cameras", "corner", "--seeds", "0-1")
    assert run.returncode == 0, run.stderr
    results = json.loads((tmp_path / "results.json").read_text())
    episodes = results["episodes"]
    assert len(episodes) == 6
    for e in episodes:
        assert {"task", "camera", "seed", "success", "replans", "steps", "timings"} <= set(e)
        assert isinstance(e["success"], bool) and 0 <= e["steps"] <= 500
        stages = " ".join(e["timings"])
        for stage in ("segment", "generate", "track", "fit", "grasp", "execute"):
            assert stage in stages
    assert sum(e["success"] for e in episodes) >= 5, [(e["task"], e["seed"], e["attempts"]) for e in episodes]
    outcomes = {a["outcome"] for e in episodes for a in e["attempts"] if "outcome" in a}
    assert outcomes and outcomes <= {o.value for o in ExecutionOutcome}, outcomes  # the one policy's outcomes
    assert "paper (GT masks)" in (tmp_path / "results.md").read_text()
    assert (tmp_path / "success.png").stat().st_size > 1000
    assert (tmp_path / "config.toml").is_file()


def test_an_interrupted_eval_resumes_without_rerunning_finished_episodes(tmp_path):
    args = ("--tasks", "door-close", "--cameras", "corner", "--seeds", "0-3")
    cmd = [sys.executable, "-m", "partflow.cli", "eval", "--config", str(CONFIG), "--out", str(tmp_path),
           "--no-progress", *args]
    proc = subprocess.Popen(cmd, env={**os.environ, "MUJOCO_GL": "egl"}, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    results = tmp_path / "results.json"
    deadline = time.time() + 120
    while time.time() < deadline:
        if results.exists() and json.loads(results.read_text())["episodes"]:
            break
        time.sleep(0.2)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    first = json.loads(results.read_text())["episodes"]
    assert 1 <= len(first) < 4, "the kill should land mid-run"
    run = _eval(tmp_path, *args)
    assert run.returncode == 0, run.stderr
    after = json.loads(results.read_text())["episodes"]
    assert len(after) == 4
    kept = {(e["seed"], e["wall_s"]) for e in first}
    assert kept <= {(e["seed"], e["wall_s"]) for e in after}, "finished episodes must be kept, not rerun"


def test_resuming_with_another_config_is_refused(tmp_path):
    assert _eval(tmp_path, "--tasks", "door-close", "--cameras", "corner", "--seeds", "0").returncode == 0
    run = _eval(tmp_path, "--tasks", "door-close", "--cameras", "corner", "--seeds", "0", "--set",
                "planner.num_queries=50")
    assert run.returncode == 2 and "different config" in run.stderr


def test_an_embodiment_that_cannot_adopt_the_sawyer_is_refused_before_any_episode(tmp_path):
    """Meta-World's scenes offer only their resident Sawyer (mujoco, adopt); an embodiment that inserts itself (the
    Panda) is a named UnsupportedPairError before the first episode, not a failure per episode."""
    run = _eval(tmp_path, "--tasks", "door-close", "--cameras", "corner", "--seeds", "0", "--set",
                "embodiment.name=panda")
    assert run.returncode == 2, run.stderr
    assert "cannot run in" in run.stderr and "adopts metaworld-sawyer" in run.stderr, run.stderr
    assert not (tmp_path / "results.json").exists() or not json.loads((tmp_path / "results.json").read_text())[
        "episodes"]


def test_the_sawyer_asked_to_run_in_the_tabletop_suite_in_pybullet_is_refused_before_any_episode(tmp_path):
    """The Sawyer inserts itself into the tabletop suite in MuJoCo only: its PyBullet scenes (the suite's default
    simulator) are a named UnsupportedPairError, exit 2, before any episode, and the message says where it runs."""
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "partflow.cli", "eval", "--config", str(CONFIG), "--out", str(out), "--no-progress",
           "--seeds", "0", "--set", "suite.name=tabletop", "--set", "suite.simulator=pybullet"]
    run = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, "MUJOCO_GL": "egl"})
    assert run.returncode == 2, run.stderr
    assert "UnsupportedPairError" in run.stderr and "pybullet (inserted)" in run.stderr, run.stderr
    assert "adopts metaworld-sawyer" in run.stderr and "mujoco (inserted)" in run.stderr, run.stderr
    assert not (out / "results.json").exists()
