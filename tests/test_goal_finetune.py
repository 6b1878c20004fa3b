"""Fine-tuning a goal model from another (``partflow train-goal --init DIR``, ``partflow_videomodel.goal_init``):
matching tensors are copied, the embedding rows of tasks the init model does not know start fresh, another
architecture is a named ConfigError, the init model is recorded by path and sha256, and a resume wins over --init."""

from __future__ import annotations

import hashlib
import json
import os

import partflow_videomodel  # noqa: F401
import pytest
import torch

os.environ.setdefault("MUJOCO_GL", "egl")

from partflow_videomodel.goal import GoalConfig, GoalNet, load_goal_model, save_goal_model  # noqa: E402
from partflow_videomodel.goal_init import initialise_from  # noqa: E402

from partflow.errors import ConfigError  # noqa: E402

SMALL = [8, 16, 16]


def _saved(folder, tasks, channels=SMALL, seed=1):
    """A goal model folder with random (not freshly initialised) weights."""
    config = GoalConfig(task_names=list(tasks), sentences={t: f"do {t}" for t in tasks}, channels=list(channels),
                        seed=seed)
    torch.manual_seed(seed)
    net = GoalNet(config)
    with torch.no_grad():
        for p in net.parameters():
            p.add_(torch.randn_like(p))
    save_goal_model(folder, net, config, {})
    return folder


def test_init_copies_matching_weights_and_starts_new_task_rows_fresh(tmp_path):
    init = load_goal_model(_saved(tmp_path / "init", ["a", "b"])).net.state_dict()
    torch.manual_seed(0)
    net = GoalNet(GoalConfig(task_names=["b", "c"], channels=SMALL))
    fresh = {k: v.clone() for k, v in net.state_dict().items()}
    info = initialise_from(tmp_path / "init", net)
    state = net.state_dict()
    for name in ("stem.weight", "down.1.0.weight", "head.weight"):
        assert not torch.equal(fresh[name], init[name])
        assert torch.equal(state[name], init[name])
    assert torch.equal(state["embed.weight"][0], init["embed.weight"][1])         # b: the init model's row
    assert torch.equal(state["embed.weight"][1], fresh["embed.weight"][1])        # c: new, freshly initialised
    assert info["tasks_kept"] == ["b"] and info["tasks_new"] == ["c"] and info["init_tasks"] == ["a", "b"]
    digest = hashlib.sha256((tmp_path / "init" / "model.safetensors").read_bytes()).hexdigest()
    assert info["sha256"] == digest and info["path"] == str(tmp_path / "init")


def test_init_from_another_architecture_names_the_tensors_that_differ(tmp_path):
    _saved(tmp_path / "wide", ["a"], channels=[8, 32, 16])
    with pytest.raises(ConfigError, match=r"18 tensor\(s\) differ: .*down\.1\.0\.weight \(32, 8, 3, 3\) -> \(16, 8, 3, 3\)"):
        initialise_from(tmp_path / "wide", GoalNet(GoalConfig(task_names=["a"], channels=SMALL)))
    _saved(tmp_path / "deep", ["a"], channels=[8, 16, 16, 16])
    with pytest.raises(ConfigError, match=r"down\.4\.0\.weight \(missing\)"):
        initialise_from(tmp_path / "deep", GoalNet(GoalConfig(task_names=["a"], channels=[8, 16, 16, 16, 16])))
    with pytest.raises(ConfigError, match="task_dims 8 -> 4"):
        initialise_from(tmp_path / "wide", GoalNet(GoalConfig(task_names=["a"], channels=[8, 32, 16], task_dims=4)))


@pytest.fixture(scope="module")
def slide_clips(tmp_path_factory):
    from partflow.dataset import record
    from partflow.plugins import load_plugins

    suite = load_plugins().registry.get("suite", "testscene").build({"width": 96, "height": 72})
    root = tmp_path_factory.mktemp("slide")
    record(suite, root, tasks=["slide"], cameras=["front"], seeds=[100, 101, 102], num_frames=4, progress=False)
    suite.close()
    return root


def test_train_goal_from_init_records_it_and_a_resume_wins(slide_clips, tmp_path):
    from partflow_videomodel.goal_train import train_goal

    init_dir = _saved(tmp_path / "init", ["other"])
    init = load_goal_model(init_dir).net.state_dict()
    out = tmp_path / "tuned"
    log = train_goal(slide_clips, out, steps=2, batch_size=2, checkpoint_every=1, init=init_dir, progress=False)
    tuned = load_goal_model(out)
    assert tuned.config.channels == SMALL and tuned.config.task_names == ["slide"]   # the init model's architecture
    document = json.loads((out / "config.json").read_text())
    recorded = document["training"]["initialised_from"]
    assert recorded == log["initialised_from"] and recorded["tasks_new"] == ["slide"]
    assert isinstance(recorded["height_shift_m"], float)                # the height map recentred on the data
    assert recorded["sha256"] == hashlib.sha256((init_dir / "model.safetensors").read_bytes()).hexdigest()
    assert json.loads((out / "train_log.json").read_text())["initialised_from"] == recorded
    # two small steps move the weights a little from the init model's, far less than a fresh start differs
    scratch = GoalNet(tuned.config).state_dict()["down.1.0.weight"]
    moved = (tuned.net.state_dict()["down.1.0.weight"] - init["down.1.0.weight"]).abs().max()
    assert moved < 0.1 < (scratch - init["down.1.0.weight"]).abs().max()
    early = json.loads((out / "train_log.json").read_text())["loss"]
    again = train_goal(slide_clips, out, steps=4, batch_size=2, checkpoint_every=1, init=init_dir, progress=False)
    full = json.loads((out / "train_log.json").read_text())
    assert again["steps"] == 4 and full["loss"][:2] == early and full["initialised_from"] == recorded  # resumed


def test_an_init_folder_that_is_no_goal_model_is_named_before_the_data_is_read(tmp_path):
    from partflow_videomodel.checkpoint import MissingCheckpointError
    from partflow_videomodel.goal_train import train_goal

    with pytest.raises(MissingCheckpointError, match="nowhere is not a goal-model folder"):
        train_goal(tmp_path / "no-data", tmp_path / "out", steps=1, init=tmp_path / "nowhere", progress=False)


def test_recentring_moves_the_mean_predicted_height_onto_the_targets():
    from partflow_videomodel.goal import soft_readout
    from partflow_videomodel.goal_init import recentre_height

    torch.manual_seed(0)
    net = GoalNet(GoalConfig(task_names=["a", "b"], channels=SMALL))
    x, task = torch.rand(10, 5, 24, 32), torch.tensor([0, 1] * 5)
    target = torch.full((10,), 2.1)
    shift = recentre_height(net, x, task, target)
    with torch.no_grad():
        _, height, _ = soft_readout(net(x, task))
    assert shift > 1.5 and float(height.mean()) == pytest.approx(2.1, abs=1e-5)


def test_a_held_out_goal_behind_the_camera_is_counted_not_fatal():
    import numpy as np
    from partflow_videomodel.goal import GoalModel, soft_readout
    from partflow_videomodel.goal_train import GoalClip, evaluate_goal

    from partflow.types import CameraIntrinsics

    k = CameraIntrinsics(fx=100.0, fy=100.0, cx=31.5, cy=23.5, width=64, height=48)
    down = np.eye(4)
    down[:3, :3] = np.diag([1.0, -1.0, -1.0])     # +z straight down from 1 m: a plane above 1 m lies behind
    down[2, 3] = 1.0
    config = GoalConfig(task_names=["a"], channels=SMALL)
    net = GoalNet(config)
    with torch.no_grad():
        net.head.bias[1] += 5.0 - float(soft_readout(net(torch.zeros(1, 5, 24, 32), torch.tensor([0])))[1][0])
    cents = np.zeros((3, 3))
    clip = GoalClip("c.h5", "a", "do a", "top", 1, np.zeros((2, 5, 24, 32), np.float16), cents, np.zeros(2), k, down)
    report = evaluate_goal(GoalModel(net, config), [clip], [clip], frames=(0, 1))
    assert report["all"]["unplaced"] == 2 and report["all"]["goal"] is None
    assert report["tasks"]["a"]["retrieval"] == 0.0                        # retrieval is measured all the same


def test_a_goal_that_cannot_be_placed_in_3d_leaves_the_demo_unbent(slide_clips, tmp_path):
    import numpy as np
    from partflow_videomodel.goal_train import train_goal

    from partflow.plugins import load_plugins
    from partflow.types import PartMask

    out = tmp_path / "goal"
    train_goal(slide_clips, out, steps=1, batch_size=2, config=GoalConfig(channels=SMALL), progress=False)
    model = load_goal_model(out)
    with torch.no_grad():
        model.net.head.bias[1] += 100.0              # every goal 100 m up: its plane lies behind the camera
    save_goal_model(out, model.net, model.config, {})
    registry = load_plugins().registry
    suite = registry.get("suite", "testscene").build({"width": 96, "height": 72})
    scene = suite.make_scene("slide")
    scene.reset(7)
    obs = scene.observe("front")
    part = PartMask(mask=np.isin(obs.segmentation, scene.part_ids()), source="test")
    video = registry.get("video_generator", "goal-retrieval").build(
        {"checkpoint": str(out), "data": str(slide_clips)}).generate(obs, scene.task, part)
    scene.close()
    suite.close()
    assert video.info["goal_used"] is False and "behind the camera" in video.info["goal_unplaced"]
    assert "goal_correction" not in video.info and len(video.rgb) > 1


def test_max_goal_shift_leaves_the_demo_unbent_when_the_goal_is_far_from_its_end(slide_clips, tmp_path):
    import numpy as np
    from partflow_videomodel.goal_train import train_goal

    from partflow.plugins import load_plugins
    from partflow.types import PartMask

    out = tmp_path / "goal"
    train_goal(slide_clips, out, steps=1, batch_size=2, config=GoalConfig(channels=SMALL), progress=False)
    registry = load_plugins().registry
    suite = registry.get("suite", "testscene").build({"width": 96, "height": 72})
    scene = suite.make_scene("slide")
    scene.reset(7)
    obs = scene.observe("front")
    part = PartMask(mask=np.isin(obs.segmentation, scene.part_ids()), source="test")
    videos = {m: registry.get("video_generator", "goal-retrieval").build(
        {"checkpoint": str(out), "data": str(slide_clips), "max_goal_shift_m": m}).generate(obs, scene.task, part)
        for m in (0.0, 100.0)}
    scene.close()
    suite.close()
    near, far = videos[100.0].info, videos[0.0].info
    assert near["goal_shift_m"] == far["goal_shift_m"] > 0
    assert near["goal_used"] and "goal_correction" in near
    assert not far["goal_used"] and "goal_correction" not in far
