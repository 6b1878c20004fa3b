"""The best non-oracle tracker (``rgbd-rigid``) on robot-less Meta-World futures, against the ground-truth part motion.

The planner runs with the ground-truth mask (``sim-mask``) and future (``oracle-rollout``, 16 frames) and the tracker
under test; its final part displacement is compared with the tracked body's true one at the grasped part's centre.

Bounds, from ``plugins/opencv/benchmarks/tracking_metaworld.py rgbd-rigid --cameras corner --seeds 30-35`` (the
default planner): the worst final errors over those six seeds were door-open 2.0 cm / 2.7 deg, faucet-open 0.6 cm /
3.6 deg, basketball 0.9 cm / 18 deg. The bounds are about 1.5-2x those (the basketball's rotation is its spin in the
hidden gripper, barely observable on an 8-pixel ball; the oracle tracks themselves leave 5-10 deg there, and the planner
does not carry a spinning part's rotation). On the same episodes Lucas-Kanade is off by 1.8-2.8 cm / 5-9 deg
(door-open) and 2.3-2.6 cm / 12-17 deg (faucet-open), and its basketball plans are all flagged unreliable, one 35 cm off
(its tracks collapse onto the table).
"""

from __future__ import annotations

import os

import metaworld  # noqa: F401
import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from partflow.geometry.camera import depth_to_points  # noqa: E402
from partflow.geometry.rigid import pose_error  # noqa: E402
from partflow.planner import Planner  # noqa: E402

SEED = 30  # not one of the evaluation seeds 0-24
BOUNDS = {  # task: (final translation error m, final rotation error deg)
    "door-open": (0.03, 6.0),
    "faucet-open": (0.015, 8.0),
    "basketball": (0.015, 30.0),
}


@pytest.fixture(scope="module")
def suite(registry):
    return registry.get("suite", "metaworld").build()


@pytest.mark.parametrize("task", list(BOUNDS))
def test_rgbd_rigid_recovers_the_final_part_pose(registry, suite, task):
    scene = suite.make_scene(task)
    try:
        scene.reset(SEED)
        observation = scene.observe("corner")
        segmenter = registry.get("segmenter", "sim-mask").build()
        generator = registry.get("video_generator", "oracle-rollout").build({"num_frames": 16})
        tracker = registry.get("tracker", "rgbd-rigid").build()
        for backend in (segmenter, generator, tracker):
            backend.bind_scene(scene)
        plan = Planner(segmenter, generator, tracker).plan(observation, scene.task)
    finally:
        scene.close()
    poses = plan.video.part_poses
    truth = poses[-1] @ np.linalg.inv(poses[0])
    assert len(plan.part_poses) == len(poses), plan.warnings  # the part was followed to the last frame
    assert plan.tracks.source == "rgbd-rigid"
    centre = np.median(depth_to_points(observation.depth, observation.intrinsics, observation.world_from_camera,
                                       plan.mask.mask), axis=0)
    dt, dr = pose_error(plan.part_poses[-1], truth, centre)
    max_dt, max_dr = BOUNDS[task]
    assert dt < max_dt, f"{task}: {100 * dt:.2f} cm"
    assert dr < max_dr, f"{task}: {dr:.1f} deg"
    # the part really moved far more than the bound (so standing still could not pass)
    assert pose_error(np.eye(4), truth, centre)[0] > 5 * max_dt
