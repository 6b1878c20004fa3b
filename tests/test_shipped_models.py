"""The shipped video-model checkpoints load and generate full-frame RGBD futures on a Meta-World observation."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("metaworld")
pytest.importorskip("torch")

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
