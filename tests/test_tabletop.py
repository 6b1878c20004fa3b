"""The tabletop suite: layout parity across simulators, judges, robot-less perception, oracle futures, errors."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

pytest.importorskip("pybullet")
pytest.importorskip("mujoco")

from partflow_tabletop.cameras import CAMERAS  # noqa: E402
from partflow_tabletop.judges import success  # noqa: E402
from partflow_tabletop.layout import TASK_NAMES, make_layout  # noqa: E402
from partflow_tabletop.motions import scripted_motion  # noqa: E402
from partflow_tabletop.params import TabletopParams  # noqa: E402
from partflow_tabletop.scene import make_world, write_state  # noqa: E402
from partflow_tabletop.state import KinematicState  # noqa: E402
from partflow_tabletop.suite import TabletopSuite  # noqa: E402

from partflow.errors import ConfigError, InputError  # noqa: E402
from partflow.geometry.camera import backproject, project, transform_points  # noqa: E402

SIMULATORS = ("pybullet", "mujoco")


def settled(task: str, seed: int, simulator: str) -> dict:
    params = TabletopParams(simulator=simulator)
    world = make_world(make_layout(task, seed), params)
    try:
        world.finish_build()
        world.advance(1.0)
        return world.link_poses()
    finally:
        world.close()


@pytest.mark.parametrize("task", TASK_NAMES)
def test_same_seed_same_layout_in_both_simulators(task: str) -> None:
    for seed in (0, 7):
        a, b = settled(task, seed, "pybullet"), settled(task, seed, "mujoco")
        assert a.keys() == b.keys()
        worst = max(float(np.linalg.norm(a[k][:3, 3] - b[k][:3, 3])) for k in a)
        turn = max(float(np.degrees(np.arccos(np.clip((np.trace(a[k][:3, :3].T @ b[k][:3, :3]) - 1) / 2, -1, 1))))
                   for k in a)
        assert worst < 1e-3, f"{task} seed {seed}: layouts differ by {worst * 1000:.2f} mm"
        assert turn < 0.2


def test_seeds_randomise_the_layout() -> None:
    a, b = make_layout("pick-place", 0), make_layout("pick-place", 1)
    assert not np.allclose(a.placed("block").pose, b.placed("block").pose)
    assert a.placed("bowl").model.meta["radius"] != b.placed("bowl").model.meta["radius"]
    again = make_layout("pick-place", 0)
    assert np.array_equal(a.placed("block").pose, again.placed("block").pose)


@pytest.mark.parametrize("simulator", SIMULATORS)
def test_judges_false_at_reset_true_at_the_scripted_end(simulator: str) -> None:
    params = TabletopParams(simulator=simulator)
    for task in TASK_NAMES:
        world = make_world(make_layout(task, 2), params)
        try:
            world.finish_build()
            world.advance(0.3)
            assert not success(world, params), f"{task} succeeds at reset in {simulator}"
            end = scripted_motion(world)(1.0)
            write_state(world, end)
            if task in ("pick-place", "open-drawer", "open-door"):
                world.advance(0.3)  # it rests there (a poured cup would fall: judged where it is tilted)
            assert success(world, params), f"{task}: the scripted end state is no success in {simulator}"
        finally:
            world.close()


def test_observation_shapes_and_ids() -> None:
    suite = TabletopSuite(TabletopParams(simulator="pybullet"))
    with suite.make_scene("open-drawer") as scene:
        scene.reset(0)
        for camera in scene.cameras:
            obs = scene.observe(camera)
            assert obs.rgb.shape == (240, 320, 3) and obs.rgb.dtype == np.uint8
            assert obs.depth.shape == (240, 320) and obs.depth.dtype == np.float32
            assert obs.segmentation.dtype == np.int32
            part = np.isin(obs.segmentation, scene.part_ids())
            body = np.isin(obs.segmentation, scene.tracked_ids())
            assert part.sum() > 50 and body.sum() > part.sum() and not (part & ~body).any()
            assert np.all(obs.depth[part] > 0.2) and np.all(obs.depth[part] < 2.0)
        assert scene.cameras == ("front", "side")
        assert not scene.success()
        with pytest.raises(ConfigError, match="holds no robot"):
            scene.driver  # noqa: B018


def test_depth_is_metric_along_the_optical_axis() -> None:
    suite = TabletopSuite(TabletopParams(simulator="mujoco"))
    with suite.make_scene("pick-place") as scene:
        scene.reset(1)
        obs = scene.observe("front")
        ys, xs = np.nonzero(np.isin(obs.segmentation, scene.part_ids()))
        pixels = np.stack([xs, ys], axis=1).astype(np.float32)
        world = backproject(pixels, obs.depth[ys, xs], obs.intrinsics, obs.world_from_camera)
        block = scene.tracked_pose()
        half = scene.layout.placed("block").model.meta["half"]
        local = transform_points(np.linalg.inv(block), world)
        assert np.all(np.abs(local[:, :2]) < half + 2e-3) and np.all(local[:, 2] > -2e-3)
        assert np.all(local[:, 2] < 2 * half + 2e-3)


@pytest.mark.parametrize("task", ["open-drawer", "pour"])
def test_oracle_future_poses_match_masks(task: str) -> None:
    suite = TabletopSuite(TabletopParams(simulator="pybullet"))
    with suite.make_scene(task) as scene:
        scene.reset(4)
        video = scene.oracle_future("front", 6)
        assert video.oracle and video.part_poses.shape == (7, 4, 4) and video.masks.shape == (7, 240, 320)
        assert video.info["expert_success"] is True
        assert np.linalg.norm(video.part_poses[-1][:3, 3] - video.part_poses[0][:3, 3]) > 0.05
        ys, xs = np.nonzero(video.masks[0])
        pixels = np.stack([xs, ys], axis=1).astype(np.float32)
        body = transform_points(np.linalg.inv(video.part_poses[0]),
                                backproject(pixels, video.depth[0][ys, xs], video.intrinsics, video.world_from_camera))
        for i in (3, 6):
            px, _ = project(transform_points(video.part_poses[i], body), video.intrinsics, video.world_from_camera)
            px = np.round(px).astype(int)
            inside = (px[:, 0] >= 0) & (px[:, 0] < 320) & (px[:, 1] >= 0) & (px[:, 1] < 240)
            hit = video.masks[i][px[inside, 1], px[inside, 0]]
            assert inside.mean() > 0.9 and hit.mean() > 0.8, f"{task} frame {i}: {hit.mean():.2f} of points on mask"
        # the live scene is unchanged by the oracle
        assert not scene.success()
        diff = np.abs(scene.observe("front").rgb.astype(int) - video.rgb[0].astype(int)).max(axis=-1)
        assert (diff > 8).mean() < 1e-3  # frame 0 is the live state (FK vs the simulator's poses: edge pixels at most)


def test_errors_name_the_known_values() -> None:
    with pytest.raises(ConfigError, match="pybullet"):
        TabletopParams(simulator="gazebo")
    suite = TabletopSuite()
    with pytest.raises(ConfigError, match="open-drawer, pick-place, pour, open-door"):
        suite.make_scene("open-drawr")
    with suite.make_scene("pour") as scene:
        with pytest.raises(ConfigError, match="reset"):
            scene.observe("front")
        scene.reset(0)
        with pytest.raises(InputError, match="front, side, overhead"):
            scene.observe("top")
        with pytest.raises(InputError, match="valid options"):
            scene.oracle_future("front", 4, horizon=3)
    assert set(CAMERAS) == {"front", "side", "overhead"}


def test_kinematic_state_copies_the_world() -> None:
    params = TabletopParams(simulator="mujoco")
    world = make_world(make_layout("open-door", 3), params)
    try:
        world.finish_build()
        world.set_joint_position("cabinet", "hinge", 0.7)
        copy = KinematicState.of(world)
        live, kin = world.link_poses(), copy.link_poses()
        assert max(float(np.abs(live[k] - kin[k]).max()) for k in live) < 1e-6
    finally:
        world.close()


def test_record_writes_robot_less_demos(tmp_path) -> None:  # noqa: ANN001
    from partflow.dataset import read_clip, record

    suite = TabletopSuite(TabletopParams(simulator="mujoco"))
    summary = record(suite, tmp_path, tasks=["open-door"], cameras=["side"], seeds=[100], num_frames=4,
                     suite_name="tabletop", progress=False)
    assert len(summary.recorded) == 1 and not summary.failed
    clip = read_clip(summary.recorded[0])
    assert clip.rgb.shape == (5, 240, 320, 3) and clip.masks[-1].sum() > 0
    assert clip.sentence == "open the cabinet door"
