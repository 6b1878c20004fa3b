"""The kitchen suite plugin: the handle parts of the five tasks, robot-less seeded renders, the oracle future and the
judge, the resident Franka's host, and recording scripted demos."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported, by anything

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from partflow_kitchen.model import CAMERAS as CAMERA_POSES  # noqa: E402
from partflow_kitchen.model import apply_joint_couplings  # noqa: E402
from partflow_kitchen.params import CAMERAS, KNOWN_CAMERAS, KitchenParams  # noqa: E402
from partflow_kitchen.suite import KITCHEN_FRANKA, KitchenScene, KitchenSuite  # noqa: E402
from partflow_kitchen.tasks import SUCCESS_THRESHOLD, TASKS  # noqa: E402

from partflow.dataset import check_seeds, list_clips, read_clip, record  # noqa: E402
from partflow.errors import ConfigError, InputError, PlanningError, SceneClosedError  # noqa: E402
from partflow.robots import Meeting, Simulator, Support, UnsupportedPairError  # noqa: E402

PAPER_TASKS = ("sliding-door", "turning-light-on", "opening-door", "turning-knob", "opening-microwave")


@pytest.fixture(scope="module")
def suite():
    with KitchenSuite() as s:
        yield s


@pytest.fixture(scope="module")
def scenes(suite):
    """One scene per task, made on first use and closed at the end of the module (a scene compiles the model)."""
    made: dict[str, KitchenScene] = {}

    def get(task: str) -> KitchenScene:
        if task not in made:
            made[task] = suite.make_scene(task)
        return made[task]

    yield get
    for scene in made.values():
        scene.close()


def _rotation_deg(a: np.ndarray, b: np.ndarray) -> float:
    r = a[:3, :3].T @ b[:3, :3]
    return float(np.degrees(np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1))))


def test_the_paper_tasks_cameras_and_the_adopt_support(suite):
    assert suite.tasks == PAPER_TASKS
    assert suite.robot_support() == Support(Simulator.MUJOCO, Meeting.ADOPT, "kitchen-franka") == KITCHEN_FRANKA
    assert KitchenSuite.offers == (KITCHEN_FRANKA,)
    assert set(CAMERA_POSES) == set(KNOWN_CAMERAS) and set(CAMERAS) < set(KNOWN_CAMERAS)
    with pytest.raises(ConfigError, match="sliding-door"):
        suite.make_scene("sliding-dor")


@pytest.mark.parametrize("task", PAPER_TASKS)
def test_handle_part_lookup(scenes, task):
    scene = scenes(task)
    spec, model = TASKS[task], scene.model
    scene.reset(100)
    part, tracked = scene.part_ids(), scene.tracked_ids()
    body = model.body(spec.body).id
    assert part.size > 0 and set(part) <= set(tracked)
    assert all(model.geom_bodyid[g] == body for g in part)  # on the task's own moving body
    assert all(model.material(model.geom_matid[g]).name == spec.material for g in part)
    assert set(tracked) - set(part) or task in ("turning-light-on", "turning-knob")  # doors carry more than a handle
    # the handle geoms surround the model's own handle site
    site = scene.data.site_xpos[model.site(spec.site).id]
    assert np.linalg.norm(scene.data.geom_xpos[part].mean(axis=0) - site) < 0.1
    for camera in KNOWN_CAMERAS:
        obs = scene.observe(camera)
        mask = np.isin(obs.segmentation, part)
        assert mask.sum() >= 20, f"{task}: handle hardly visible from {camera}"
        assert np.all(obs.depth[mask] > 0)
        ys, xs = np.nonzero(mask)  # the handle is away from the image border
        assert xs.min() > 2 and ys.min() > 2 and xs.max() < obs.rgb.shape[1] - 3 and ys.max() < obs.rgb.shape[0] - 3


def test_render_is_seeded_deterministic_and_never_shows_the_robot(scenes):
    scene = scenes("opening-microwave")
    robot = scene.robot_geom_ids()
    assert robot.size > 0
    scene.reset(101)
    joints_a, obs_a, view_a = scene.data.qpos[:7].copy(), scene.observe("front-left"), scene.render_view("front-left")
    scene.reset(102)
    joints_b, obs_b, view_b = scene.data.qpos[:7].copy(), scene.observe("front-left"), scene.render_view("front-left")
    scene.reset(101)
    obs_a2 = scene.observe("front-left")
    assert np.array_equal(scene.data.qpos[:7], joints_a)
    assert np.array_equal(obs_a.rgb, obs_a2.rgb) and np.array_equal(obs_a.depth, obs_a2.depth)
    assert np.array_equal(obs_a.segmentation, obs_a2.segmentation)
    assert np.abs(joints_a - joints_b).max() > 0.01  # the seeds start the robot apart...
    assert not np.array_equal(view_a, view_b)  # ...which the picture for people shows
    for obs in (obs_a, obs_b):
        assert not np.isin(obs.segmentation, robot).any()
    assert np.array_equal(obs_a.rgb, obs_b.rgb)  # and perception does not: the robot is hidden, the kitchen the same
    # the robot is in the camera's view, so hiding it is what keeps it out
    assert not np.array_equal(view_a, obs_a.rgb)


@pytest.mark.parametrize("camera", KNOWN_CAMERAS)
def test_camera_model_matches_rays(scenes, camera):
    """Depth, intrinsics and extrinsics agree with a ray cast (which also meets a geom the camera would sit inside,
    one the renderer shows nothing of)."""
    scene = scenes("sliding-door")
    scene.reset(100)
    obs = scene.observe(camera)
    k, pose = obs.intrinsics, obs.world_from_camera
    ys, xs = np.nonzero(np.isin(obs.segmentation, scene.part_ids()))
    u, v = float(xs[len(xs) // 2]), float(ys[len(ys) // 2])
    z = float(obs.depth[int(v), int(u)])
    point = pose[:3, :3] @ np.array([(u - k.cx) / k.fx * z, (v - k.cy) / k.fy * z, z]) + pose[:3, 3]
    direction = point - pose[:3, 3]
    geom = np.array([-1], dtype=np.int32)
    dist = mujoco.mj_ray(scene.model, scene.data, pose[:3, 3], direction / np.linalg.norm(direction),
                         np.array([1, 1, 1, 0, 0, 0], np.uint8), 1, -1, geom)
    assert abs(dist - np.linalg.norm(direction)) < 0.01
    assert geom[0] in scene.part_ids()


@pytest.mark.parametrize("task", PAPER_TASKS)
def test_oracle_future_moves_the_part_to_success(scenes, task):
    scene = scenes(task)
    scene.reset(103)
    qpos, start = scene.data.qpos.copy(), scene.tracked_pose()
    assert not scene.success()
    video = scene.oracle_future("front-left", 4)
    assert video.oracle and video.num_frames == 5 and "scripted" in video.source
    assert np.array_equal(scene.data.qpos, qpos)  # the live episode is untouched
    assert np.allclose(video.part_poses[0], start)
    moved = np.linalg.norm(video.part_poses[-1][:3, 3] - start[:3, 3])
    turned = _rotation_deg(start, video.part_poses[-1])
    assert moved > 0.2 or turned > 20.0, f"{task}: the part moved {moved:.3f} m, {turned:.1f} deg"
    assert video.masks.shape[0] == 5 and all(m.sum() > 0 for m in video.masks)
    assert video.info["start_success"] is False and video.info["expert_success"] is True
    # the judge on the live state: not at the start, yes with the joint where the future ends
    adr = scene.model.jnt_qposadr[scene.model.joint(TASKS[task].joint).id]
    scene.data.qpos[adr] = video.info["joint_values"][-1]
    mujoco.mj_forward(scene.model, scene.data)
    assert scene.success()
    scene.data.qpos[adr] = TASKS[task].goal - np.sign(TASKS[task].goal) * (SUCCESS_THRESHOLD + 0.01)
    assert not scene.success()
    scene.reset(103)


def test_oracle_future_refuses_bad_input(scenes):
    scene = scenes("turning-knob")
    with pytest.raises(InputError, match="num_frames"):
        scene.oracle_future("front-left", 0)
    with pytest.raises(InputError, match="horizon"):
        scene.oracle_future("front-left", 2, horizon=3)
    with pytest.raises(InputError, match="front-left"):
        scene.observe("corner")


def test_host_of_the_resident_franka(suite):
    with KitchenSuite(KitchenParams(max_steps=2)) as short, short.make_scene("turning-knob") as scene:
        host = scene.host
        assert host.model is scene.model and host.data is scene.data
        assert host.control_dt == pytest.approx(0.08)
        assert len(host.arm_actuators) == 7 and len(host.finger_actuators) == 2
        assert np.allclose(host.base_pose()[:3, 3], [0.0, 0.0, 1.8])
        with pytest.raises(UnsupportedPairError, match="resident"):
            host.spec  # noqa: B018
        with pytest.raises(ConfigError, match="without an embodiment"):
            scene.driver  # noqa: B018
        t0 = scene.data.time
        host.step()
        host.step()
        assert scene.steps_taken == 2 and scene.data.time == pytest.approx(t0 + 0.16)
        with pytest.raises(PlanningError, match="episode is over"):
            host.step()
        scene.reset(100)
        assert scene.steps_taken == 0
    with pytest.raises(SceneClosedError):
        scene.observe("front-left")


def test_params_are_checked():
    with pytest.raises(ConfigError, match="front-left"):
        KitchenParams(cameras=("corner",))
    with pytest.raises(ValueError, match="joint_perturbation"):
        KitchenParams(joint_perturbation=-0.1)
    with pytest.raises(ValueError, match="max_steps"):
        KitchenParams(max_steps=0)


def test_record_refuses_eval_seeds():
    with pytest.raises(ConfigError, match="evaluation seeds"):
        check_seeds("kitchen", [24, 100])


@pytest.mark.parametrize("task", PAPER_TASKS)
def test_record_writes_a_scripted_clip_that_moves_the_part_to_success(suite, tmp_path, task):
    summary = record(suite, tmp_path, tasks=[task], cameras=["left"], seeds=[100], num_frames=3,
                     suite_name="kitchen", progress=False)
    assert len(summary.recorded) == 1 and not summary.failed  # a clip whose expert fails is not written
    (path,) = list_clips(tmp_path)
    clip = read_clip(path)
    assert (clip.suite, clip.task, clip.camera, clip.seed, clip.num_frames) == ("kitchen", task, "left", 100, 4)
    assert clip.oracle and "scripted" in clip.source
    assert clip.masks.sum(axis=(1, 2)).min() > 0
    moved_m = np.linalg.norm(clip.part_poses[-1][:3, 3] - clip.part_poses[0][:3, 3])
    turned_deg = _rotation_deg(clip.part_poses[0], clip.part_poses[-1])
    assert moved_m > 0.05 or turned_deg > 20, (moved_m, turned_deg)
    if task == "sliding-door":
        assert moved_m > 0.3  # slid 0.37 m


def test_the_oracle_moves_coupled_joints_along(scenes):
    scene = scenes("turning-light-on")
    scene.reset(100)
    video = scene.oracle_future("left", 2)
    model = scene.model
    qpos = scene.data.qpos.copy()
    qpos[model.jnt_qposadr[model.joint("light_switch").id]] = video.info["joint_values"][-1]
    apply_joint_couplings(model, qpos, model.joint("light_switch").id)
    assert qpos[model.jnt_qposadr[model.joint("light_joint").id]] == pytest.approx(-0.69 / 14, abs=1e-3)
