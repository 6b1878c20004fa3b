"""What a retrieval-conditioned video model needs on the tabletop: the reference's retrieval options (align, hinge
bend, scene goal, appearance) recorded in the model and used alike in training and at inference, a goal gate on the
bent reference, tasks worded per seed, and a warm start from another suite's model (other tasks).

A tiny dataset is recorded once on the rendered ``testscene`` (64x48 frames, 3 tasks x 2 cameras x 2 seeds, 4 future
frames); the models are tiny (channels (8, 16), 16x16 crops, 4 frames) and torch runs on one thread.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
from types import SimpleNamespace

import h5py
import numpy as np
import partflow_videomodel  # noqa: F401
import pytest
import torch

os.environ.setdefault("MUJOCO_GL", "egl")

from partflow_videomodel import reference as reference_module  # noqa: E402
from partflow_videomodel.checkpoint import CheckpointError, load_trained  # noqa: E402
from partflow_videomodel.config import RETRIEVAL_DEFAULTS, ModelConfig  # noqa: E402
from partflow_videomodel.data import load_training_data  # noqa: E402
from partflow_videomodel.train import train, warm_start  # noqa: E402
from partflow_videomodel.trainconfig import resolve_train_config  # noqa: E402

from partflow.dataset import record  # noqa: E402
from partflow.errors import ConfigError, PluginError  # noqa: E402
from partflow.types import PartMask  # noqa: E402

TINY = ModelConfig(size=16, frames=4, channels=(8, 16))
TABLETOP = {"align": "yaw", "hinge_bend": True, "scene_goal": True, "appearance": "current",
            "hinge_from_scene": True, "scene_goal_refine": True}
TABLETOP_FIELDS = {f"reference_{k}": v for k, v in TABLETOP.items()}


@pytest.fixture(autouse=True)
def one_thread(one_torch_thread):
    """Every test here runs torch on one thread (see conftest)."""


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory, small_testscene):
    out = tmp_path_factory.mktemp("vmt") / "demos"
    record(small_testscene, out, cameras=["front", "side"], seeds=[100, 101], num_frames=4, progress=False)
    return out


@pytest.fixture(scope="module")
def tabletop_model(tmp_path_factory, data_dir):
    """A residual retrieval-conditioned model trained with the tabletop's retrieval options (2 steps)."""
    out = tmp_path_factory.mktemp("vmt") / "tabletop"
    config = dataclasses.replace(TINY, reference="retrieval", reference_residual=True, **TABLETOP_FIELDS)
    train(config, data_dir, out, steps=2, lr=1e-3, checkpoint_every=2, progress=False)
    return out


def build(**params):
    from partflow.plugins import load_plugins

    return load_plugins().registry.get("video_generator", "regression").build(params)


def test_retrieval_options_default_to_the_retrieval_generators_and_are_checked():
    from partflow_registration.params import RetrievalParams

    defaults = RetrievalParams(data="x")
    assert {k: getattr(defaults, k) for k in RETRIEVAL_DEFAULTS} == RETRIEVAL_DEFAULTS
    assert ModelConfig(reference="retrieval").retrieval_options() == RETRIEVAL_DEFAULTS
    set_ = ModelConfig(reference="retrieval", **TABLETOP_FIELDS)
    assert set_.retrieval_options() == TABLETOP
    # a config.json written before the options existed reads back with the defaults
    old = {k: v for k, v in set_.to_dict().items() if not k.startswith("reference_") or k == "reference_residual"}
    assert ModelConfig.from_dict(old).retrieval_options() == RETRIEVAL_DEFAULTS
    assert ModelConfig.from_dict(set_.to_dict()) == set_
    with pytest.raises(ValueError, match="reference_align must be one of"):
        ModelConfig(reference="retrieval", reference_align="roll")
    with pytest.raises(ValueError, match="reference_appearance must be one of"):
        ModelConfig(reference="retrieval", reference_appearance="both")
    with pytest.raises(ValueError, match="reference_hinge_bend must be true or false"):
        ModelConfig(reference="retrieval", reference_hinge_bend=1)
    with pytest.raises(ValueError, match="needs reference_appearance = 'current'"):
        ModelConfig(reference="retrieval", reference_hinge_from_scene=True)
    with pytest.raises(ValueError, match="but reference = 'none'"):
        ModelConfig(reference_scene_goal=True)
    # the training config takes them in [model]
    train_config = resolve_train_config({"video_generator": {"name": "regression"},
                                         "model": {"reference": "retrieval", "reference_align": "yaw"}})
    assert train_config.model.reference_align == "yaw"
    with pytest.raises(ConfigError, match="invalid \\[model\\]"):
        resolve_train_config({"video_generator": {"name": "regression"}, "model": {"reference_align": "yaw"}})


def test_make_retriever_builds_the_retrieval_with_the_options(data_dir):
    assert make_params(reference_module.make_retriever(data_dir, 4)) == RETRIEVAL_DEFAULTS
    retriever = reference_module.make_retriever(data_dir, 4, TABLETOP)
    assert make_params(retriever) == TABLETOP and retriever.params.num_frames == 4


def make_params(retriever) -> dict:
    return {k: getattr(retriever.params, k) for k in RETRIEVAL_DEFAULTS}


def test_training_references_are_retrieved_with_the_models_options(monkeypatch, data_dir):
    made = []
    original = reference_module.make_retriever

    def spy(folder, frames, options=None):
        made.append(dict(options or {}))
        return original(folder, frames, options)

    monkeypatch.setattr(reference_module, "make_retriever", spy)
    config = dataclasses.replace(TINY, reference="retrieval", reference_align="yaw", reference_hinge_bend=True)
    data = load_training_data(data_dir, config, progress=False)
    assert made == [config.retrieval_options()] and data.reference is not None


def test_the_generator_retrieves_as_the_model_was_trained_and_refuses_other_options(tabletop_model, data_dir):
    _, config, extra = load_trained(tabletop_model)
    assert config.retrieval_options() == TABLETOP                          # recorded in config.json
    assert json.loads((tabletop_model / "config.json").read_text())["model"]["reference_align"] == "yaw"
    generator = build(checkpoint=str(tabletop_model))                       # unset: the model's
    assert make_params(generator._retriever) == TABLETOP
    same = build(checkpoint=str(tabletop_model), reference_align="yaw", reference_hinge_bend=True,
                 reference_scene_goal=True, reference_appearance="current", reference_hinge_from_scene=True,
                 reference_scene_goal_refine=True)
    assert make_params(same._retriever) == TABLETOP
    with pytest.raises((ConfigError, PluginError), match="reference_align = 'translation' here, 'yaw' in training"):
        build(checkpoint=str(tabletop_model), reference_align="translation")
    with pytest.raises((ConfigError, PluginError), match="reference_scene_goal = False here"):
        build(checkpoint=str(tabletop_model), reference_scene_goal=False)
    with pytest.raises((ConfigError, PluginError), match="reference_hinge_from_scene = False here"):
        build(checkpoint=str(tabletop_model), reference_hinge_from_scene=False)
    with pytest.raises((ValueError, PluginError), match="reference_appearance must be"):
        build(checkpoint=str(tabletop_model), reference_appearance="mine")


class _Goal:
    def __init__(self, spread: float) -> None:
        self.calls = 0
        self.spread = spread

    def predict(self, *args):
        self.calls += 1
        return SimpleNamespace(point=np.array([0.1, 0.2, 0.3]), spread_px=self.spread)


@pytest.mark.parametrize("spread, used", [(10.0, True), (40.0, False)])
def test_the_goal_bends_the_reference_only_when_its_spread_is_small(tabletop_model, small_testscene, spread, used):
    generator = build(checkpoint=str(tabletop_model), reference_max_spread_px=30.0)
    generator._goal_model = _Goal(spread)
    seen = []
    retrieve = generator._retriever.retrieve

    def spy(observation, task, mask, exclude=(), goal=None):
        seen.append(goal)
        return retrieve(observation, task, mask, exclude=exclude, goal=None)   # the toy goal is off the scene

    generator._retriever.retrieve = spy
    scene = small_testscene.make_scene("slide")
    try:
        scene.reset(7)
        obs = scene.observe("front")
        mask = PartMask(np.isin(obs.segmentation, scene.part_ids()), source="test")
        video = generator.generate(obs, scene.task, mask)
    finally:
        scene.close()
    assert generator._goal_model.calls == 1 and (seen[0] is not None) == used
    assert video.info["reference"]["goal_used"] is used and video.info["reference"]["goal_spread_px"] == spread


def test_a_task_worded_per_seed_is_known_by_every_wording(tmp_path, data_dir):
    demos = tmp_path / "demos"
    shutil.copytree(data_dir, demos)
    clip = sorted((demos / "slide" / "front").glob("seed_*.h5"))[-1]
    with h5py.File(clip, "r+") as f:
        first = f.attrs["sentence"]
        f.attrs["sentence"] = "pull the other drawer"
    data = load_training_data(demos, TINY, progress=False)
    assert data.sentences["slide"] == first and data.other_sentences == {"slide": ["pull the other drawer"]}
    out = tmp_path / "model"
    train(TINY, demos, out, steps=1, checkpoint_every=1, progress=False)
    generator = build(checkpoint=str(out))
    assert generator.trained.task_name("pull the other drawer") == "slide"
    assert generator.trained.task_name(first) == "slide"
    with pytest.raises(ConfigError, match="was not trained on the task"):
        generator.trained.task_name("pull the third drawer")


def test_a_model_of_other_tasks_warm_starts_all_but_the_task_embedding(tmp_path, data_dir, tabletop_model):
    from partflow_videomodel.unet import UNet

    source, source_config, _ = load_trained(tabletop_model)
    config = dataclasses.replace(source_config, task_names=("hinge", "slide"), num_tasks=2)
    net = UNet.from_config(config)
    before = net.task_embed.weight.detach().clone()
    info = warm_start(net, config, tabletop_model)
    assert info["fresh"] == ["task_embed.weight"] and info["init_tasks"] == list(source_config.task_names)
    assert torch.equal(net.task_embed.weight, before)                       # fresh: as initialised
    for name, value in source.state_dict().items():
        if not name.startswith("task_embed."):
            assert torch.equal(net.state_dict()[name], value), name
    same = UNet.from_config(source_config)
    assert "init_tasks" not in warm_start(same, source_config, tabletop_model)
    with pytest.raises(CheckpointError, match="same architecture"):
        other = dataclasses.replace(config, channels=(8, 8))
        warm_start(UNet.from_config(other), other, tabletop_model)
