"""The shipped video-model checkpoints load and generate full-frame RGBD futures on a Meta-World observation."""

from __future__ import annotations

from pathlib import Path

import metaworld  # noqa: F401
import numpy as np
import pytest
import torch  # noqa: F401

CHECKPOINTS = Path(__file__).resolve().parents[1] / "checkpoints"


def door_open_future(registry, suite, generator):
    """The generator's future of door-open, seed 0, camera corner, with the simulator's part mask."""
    segmenter = registry.get("segmenter", "sim-mask").build()
    scene = suite.make_scene("door-open")
    try:
        scene.reset(0)
        segmenter.bind_scene(scene)
        observation = scene.observe("corner")
        mask = segmenter.segment(observation, scene.task)
        return observation, mask, generator.generate(observation, scene.task, mask)
    finally:
        scene.close()


@pytest.mark.parametrize("kind, params", [("regression", {}), ("diffusion", {"ddim_steps": 4})])
def test_the_shipped_models_generate_a_full_frame_future(registry, one_torch_thread, kind, params):
    folder = CHECKPOINTS / f"metaworld-{kind}"
    assert (folder / "model.safetensors").stat().st_size < 20 * 2**20  # the size bound per file
    generator = registry.get("video_generator", kind).build({"checkpoint": str(folder), **params})
    observation, mask, video = door_open_future(registry, registry.get("suite", "metaworld").build(), generator)
    assert not video.oracle and kind in video.source
    assert video.rgb.shape[1:3] == observation.shape and video.num_frames == 9
    np.testing.assert_array_equal(video.rgb[0], observation.rgb)
    assert video.masks is not None and video.masks[0].sum() == mask.mask.sum()
    assert video.masks[1].any() and video.masks[-1].any()  # the part is still there at the first and the last frame


@pytest.mark.parametrize("name", ["metaworld-regression-retrieval", "metaworld-regression-retrieval-20demos"])
def test_the_shipped_retrieval_conditioned_models_refine_a_recorded_demo(registry, one_torch_thread, tmp_path, name):
    """The retrieval-conditioned regression models (trained on 5 and on 20 demonstrations per task and camera), their
    references retrieved from two demos recorded here (seeds outside the evaluation's 0-24)."""
    from partflow.dataset import record

    folder = CHECKPOINTS / name
    assert (folder / "model.safetensors").stat().st_size < 20 * 2**20
    suite = registry.get("suite", "metaworld").build()
    demos = tmp_path / "demos"
    record(suite, demos, tasks=["door-open"], cameras=["corner"], seeds=[100, 101], num_frames=8, progress=False)
    for resolution in ("crop", "full"):  # the future rebuilt from the crop, or the correction added to the demo
        generator = registry.get("video_generator", "regression").build(
            {"checkpoint": str(folder), "reference_data": str(demos), "residual_resolution": resolution})
        observation, mask, video = door_open_future(registry, suite, generator)
        assert "refining retrieval of door-open/corner/seed_001" in video.source and not video.oracle
        assert video.num_frames == 9 and video.masks is not None and video.masks[-1].any()
        np.testing.assert_array_equal(video.rgb[0], observation.rgb)
        # the door handle moves away from where it started (the demo's motion, as the network passes it on)
        start = np.argwhere(mask.mask).mean(axis=0)
        assert np.linalg.norm(np.argwhere(video.masks[-1]).mean(axis=0) - start) > 5.0, resolution


def test_the_shipped_goal_model_finds_the_peg_and_goal_retrieval_ends_the_nut_there(registry, one_torch_thread,
                                                                                     tmp_path):
    """checkpoints/metaworld-goal on assembly, seed 30 (outside the evaluation's 0-24 and the recorded 100-119):
    its goal lies near where the scripted expert's robot-less future leaves the nut, far closer than the nut starts,
    and goal-retrieval's last frame puts the nut's centroid on that goal."""
    from partflow.dataset import record
    from partflow.geometry.camera import depth_to_points

    folder = CHECKPOINTS / "metaworld-goal"
    assert (folder / "model.safetensors").stat().st_size < 20 * 2**20
    suite = registry.get("suite", "metaworld").build()
    demos = tmp_path / "demos"
    record(suite, demos, tasks=["assembly"], cameras=["corner"], seeds=[100, 101], num_frames=8, progress=False)
    generator = registry.get("video_generator", "goal-retrieval").build({"checkpoint": str(folder),
                                                                         "data": str(demos)})
    oracle = registry.get("video_generator", "oracle-rollout").build()
    segmenter = registry.get("segmenter", "sim-mask").build()
    scene = suite.make_scene("assembly")
    try:
        scene.reset(30)
        segmenter.bind_scene(scene)
        oracle.bind_scene(scene)
        observation = scene.observe("corner")
        mask = segmenter.segment(observation, scene.task)
        video = generator.generate(observation, scene.task, mask)
        truth = oracle.generate(observation, scene.task, mask)
    finally:
        scene.close()

    def centroid(depth, part):
        return depth_to_points(depth, observation.intrinsics, observation.world_from_camera, mask=part).mean(axis=0)

    goal = np.array(video.info["goal_point"])
    end, start = centroid(truth.depth[-1], truth.masks[-1]), centroid(observation.depth, mask.mask)
    assert np.linalg.norm(goal - end) < 0.03 and np.linalg.norm(goal - end) < 0.2 * np.linalg.norm(start - end)
    assert not video.oracle and video.source.startswith("goal-retrieval")
    assert np.linalg.norm(centroid(video.depth[-1], video.masks[-1]) - goal) < 0.01


def test_a_retrieval_conditioned_model_refines_a_goal_bent_reference(registry, one_torch_thread, tmp_path):
    """``reference_goal``: the retrieval-conditioned model's reference is bent to the goal model's prediction first
    (only a retrieval-conditioned model takes one)."""
    from partflow.dataset import record
    from partflow.errors import PluginError

    suite = registry.get("suite", "metaworld").build()
    demos = tmp_path / "demos"
    record(suite, demos, tasks=["door-open"], cameras=["corner"], seeds=[100, 101], num_frames=8, progress=False)
    generator = registry.get("video_generator", "regression").build(
        {"checkpoint": str(CHECKPOINTS / "metaworld-regression-retrieval-20demos"), "reference_data": str(demos),
         "residual_resolution": "full", "reference_goal": str(CHECKPOINTS / "metaworld-goal")})
    observation, mask, video = door_open_future(registry, suite, generator)
    assert "goal_correction" in video.info["reference"] and not video.oracle
    assert video.num_frames == 9 and video.masks is not None and video.masks[-1].any()
    with pytest.raises(PluginError, match="ConfigError: reference_goal bends .* not retrieval-conditioned"):
        registry.get("video_generator", "regression").build(
            {"checkpoint": str(CHECKPOINTS / "metaworld-regression"), "reference_goal": str(CHECKPOINTS / "metaworld-goal")})
