"""The shipped video-model checkpoint loads and generates a full-frame RGBD future on a Meta-World observation."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("metaworld")
pytest.importorskip("torch")

CHECKPOINT = Path(__file__).resolve().parents[1] / "checkpoints" / "metaworld-regression"


def test_the_shipped_regression_model_generates_a_full_frame_future(registry, one_torch_thread):
    assert (CHECKPOINT / "model.safetensors").stat().st_size < 20 * 2**20  # the size bound per file
    generator = registry.get("video_generator", "regression").build({"checkpoint": str(CHECKPOINT)})
    segmenter = registry.get("segmenter", "sim-mask").build()
    scene = registry.get("suite", "metaworld").build().make_scene("door-open")
    try:
        scene.reset(0)
        segmenter.bind_scene(scene)
        observation = scene.observe("corner")
        mask = segmenter.segment(observation, scene.task)
        video = generator.generate(observation, scene.task, mask)
    finally:
        scene.close()
    assert not video.oracle and "regression" in video.source
    assert video.rgb.shape[1:3] == observation.shape and video.num_frames == 9
    np.testing.assert_array_equal(video.rgb[0], observation.rgb)
    assert video.masks is not None and video.masks[0].sum() == mask.mask.sum()
    assert video.masks[1].any()  # the first predicted frame still holds the part
