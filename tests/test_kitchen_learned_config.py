"""examples/kitchen-learned*.toml: each resolves, uses goal-retrieval (HYBRID) with sim-mask and the registration
tracker on the kitchen's Franka, and names a committed goal model that knows the five kitchen tasks and was
fine-tuned from checkpoints/metaworld-goal (recorded by path and sha256)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
KITCHEN_TASKS = ["opening-door", "opening-microwave", "sliding-door", "turning-knob", "turning-light-on"]


@pytest.mark.parametrize(("name", "demos"), [("kitchen-learned", 100), ("kitchen-learned-50", 50),
                                             ("kitchen-learned-25", 25)])
def test_a_kitchen_learned_config_names_its_fine_tuned_goal_model(name, demos):
    from partflow_videomodel.goal import load_goal_model

    from partflow.config import load_config_file, resolve_config
    from partflow.plugins import load_plugins

    raw = load_config_file(ROOT / "examples" / f"{name}.toml")
    config = resolve_config(raw, load_plugins().registry, [], source=f"examples/{name}.toml")
    generator = raw["video_generator"]
    assert generator["name"] == "goal-retrieval" and raw["segmenter"]["name"] == "sim-mask"
    assert raw["tracker"]["name"] == "registration" and raw["embodiment"]["panda"]["arm_model"] == "kitchen-franka"
    assert config.backends["suite"].name == "kitchen" and config.backends["video_generator"].name == "goal-retrieval"
    params = generator["goal-retrieval"]
    assert params["data"] == ("data/kitchen-demos" if demos == 100 else f"data/kitchen-demos-{demos}")
    folder = ROOT / params["checkpoint"]
    model = load_goal_model(folder)
    assert model.config.task_names == KITCHEN_TASKS
    training = json.loads((folder / "config.json").read_text())["training"]
    init = training["initialised_from"]
    weights = ROOT / "checkpoints" / "metaworld-goal" / "model.safetensors"
    assert init["path"] == "checkpoints/metaworld-goal"
    assert init["sha256"] == hashlib.sha256(weights.read_bytes()).hexdigest() and init["tasks_new"] == KITCHEN_TASKS
    assert training["clips"] == 5 * 2 * (demos - 4)                     # the last 4 seeds of each set held out
    assert (folder / "model.safetensors").stat().st_size < 8e6
