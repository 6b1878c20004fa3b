"""A kitchen smoke eval with oracles (issue 16): 2 tasks x 1 camera x 2 seeds of examples/kitchen-oracle.toml, the
Panda adopting the kitchen's Franka, closed loop in MuJoCo. Seeds 25-26, outside the evaluation seeds 0-24."""

import json
import os

import numpy as np
import pytest

pytest.importorskip("gymnasium_robotics")
os.environ.setdefault("MUJOCO_GL", "egl")

from partflow.config import load_config_file, resolve_config  # noqa: E402
from partflow.evaluation import evaluate  # noqa: E402
from partflow.plugins import load_plugins  # noqa: E402

CONFIG = "examples/kitchen-oracle.toml"


def test_kitchen_oracle_smoke_eval(tmp_path):
    raw = load_config_file(CONFIG)
    config = resolve_config(raw, load_plugins().registry, [], source=CONFIG)
    summary = evaluate(config, raw, ["sliding-door", "turning-light-on"], ["front-left"], [25, 26], tmp_path,
                       progress=False)
    episodes = json.loads((tmp_path / "results.json").read_text())["episodes"]
    assert [(e["task"], e["seed"]) for e in episodes] == [("sliding-door", 25), ("sliding-door", 26),
                                                          ("turning-light-on", 25), ("turning-light-on", 26)]
    assert summary["errors"] == 0
    # both tasks are within the Panda's reach from the kitchen's base and their handles' motion is followed
    assert summary["successes"] == 4, [(e["task"], e["seed"], e["status"]) for e in episodes]
    assert all(e["steps"] <= 500 for e in episodes)
    table = (tmp_path / "results.md").read_text()
    assert "ORACLE backends" in table and "sim-mask" in table and "oracle-rollout" in table
    assert episodes[0]["backends"]["embodiment"].startswith("panda (partflow-panda ")


@pytest.mark.parametrize("min_neighbours", [5, 0])
def test_the_knob_is_grasped_across_its_bar_only_with_normals_from_a_grown_radius(tmp_path, min_neighbours):
    """The knob's cloud is sampled ~8 mm apart from the front-left camera: with examples/kitchen-oracle.toml's
    min_normal_neighbours the antipodal detector closes across the knob's bar, approaching into the oven front (+y);
    with the fixed radius its normals are open3d's default and no grasp fits (the push fallback collides)."""
    from partflow.cli import main

    out = tmp_path / "plan"
    rc = main(["plan", "--config", CONFIG, "--set", "run.task=turning-knob", "--set", "run.camera=front-left",
               "--set", "run.seed=25", "--set", f"grasp_detector.antipodal.min_normal_neighbours={min_neighbours}",
               "--out", str(out)])
    if not min_neighbours:
        assert rc != 0 and not (out / "plan.json").exists()
        return
    assert rc == 0
    grasp = json.loads((out / "plan.json").read_text())["grasp"]
    pose = np.asarray(grasp["pose"])
    assert grasp["kind"] == "grasp"
    assert pose[1, 2] > 0.95  # approach (z column) into the oven front
    assert abs(pose[0, 0]) > 0.95  # fingers close along world x, across the vertical bar
