"""An outside package (examples/partflow-example-embodiment) is installed, discovered and used, with no change to
partflow: the test builds it into a temporary folder and runs partflow with that folder on the path."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "examples" / "partflow-example-embodiment"


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    target = tmp_path_factory.mktemp("site")
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--no-build-isolation",
                    "--target", str(target), str(PACKAGE)], check=True, capture_output=True, text=True)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(target), os.environ.get("PYTHONPATH", "")]))
    return target, env


def test_the_installed_package_is_discovered_with_its_distribution(installed):
    _, env = installed
    out = subprocess.run([sys.executable, "-m", "partflow.cli", "backends", "--json"], env=env, capture_output=True,
                         text=True, check=True)
    data = json.loads(out.stdout)
    embodiments = {b["name"]: b for b in data["roles"]["embodiment"]}
    assert embodiments["floating-gripper"]["distribution"] == "partflow-example-embodiment"
    assert embodiments["floating-gripper"]["version"] == "0.1.0"  # pyproject.toml's version, as installed
    assert embodiments["floating-gripper"]["use"] == "floating-gripper" and not data["conflicts"]


def _plan(env, out_dir, *overrides):
    cmd = [sys.executable, "-m", "partflow.cli", "plan", "--config", str(ROOT / "examples" / "testscene.toml"),
           "--set", "embodiment.name=floating-gripper", "--out", str(out_dir)]
    for o in overrides:
        cmd += ["--set", o]
    run = subprocess.run(cmd, env={**env, "MUJOCO_GL": "egl"}, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    return json.loads((out_dir / "plan.json").read_text())


def test_the_discovered_embodiment_is_used_by_the_planner(installed, tmp_path):
    _, env = installed
    plan = _plan(env, tmp_path / "plan")
    assert plan["reach"]["reachable_waypoints"] == len(plan["trajectory"])
    assert plan["reliable"]
    # with its workspace shrunk away from the part, the same plan reports unreachable waypoints instead of passing
    small = _plan(env, tmp_path / "small", "embodiment.workspace_max=[0.0, 0.0, 0.1]")
    assert not small["reliable"]
    assert small["reach"]["reachable_waypoints"] == 0
    assert any("leaves the embodiment's reach" in w for w in small["warnings"])


def test_the_example_embodiment_runs_a_tabletop_episode_through_the_contract(installed, tmp_path):
    """The outside package's PyBullet driver, inserted by the tabletop suite at its mount, executes a plan with the
    core's one execution policy: the episode ends in success."""
    _, env = installed
    out = tmp_path / "episode"
    cmd = [sys.executable, "-m", "partflow.cli", "run", "--config", str(ROOT / "examples" / "tabletop-oracle.toml"),
           "--set", "embodiment.name=floating-gripper", "--set", "suite.simulator=pybullet",
           "--set", "run.task=pick-place", "--out", str(out)]
    run = subprocess.run(cmd, env={**env, "MUJOCO_GL": "egl"}, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    episode = json.loads((out / "episode.json").read_text())
    assert episode["status"] == "success" and episode["success"], episode["attempts"]
    assert episode["backends"]["embodiment"].startswith("floating-gripper (partflow-example-embodiment")
    assert all(a["grasp_kind"] == "grasp" for a in episode["attempts"] if "outcome" in a)
    assert (out / "execution.png").stat().st_size > 0
