"""The Meta-World suite plugin: parts, robot-less upright renders, the camera model, seeding, the host (mocap
stepping) and the adopted Sawyer's driver, the oracle."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported, by anything

import metaworld  # noqa: F401
import mujoco  # noqa: E402
import numpy as np
import partflow_metaworld  # noqa: F401
import pytest
from partflow_metaworld.host import UNBOUNDED_M, MetaWorldHost  # noqa: E402
from partflow_metaworld.params import MetaWorldParams  # noqa: E402
from partflow_metaworld.suite import SAWYER, VISUAL_GROUPS, MetaWorldScene, MetaWorldSuite  # noqa: E402
from partflow_metaworld.tasks import TASKS  # noqa: E402
from scipy import ndimage  # noqa: E402

from partflow.errors import (  # noqa: E402
    ConfigError,
    InputError,
    PlanningError,
    SceneClosedError,
    is_planning_outcome,
)
from partflow.plugins import load_plugins  # noqa: E402
from partflow.robots import Meeting, Simulator, UnsupportedPairError  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
ORACLE_CONFIG = REPO / "examples" / "metaworld-oracle.toml"
PAPER_TASKS = ("door-open", "door-close", "basketball", "shelf-place", "button-press", "button-press-topdown",
               "faucet-close", "faucet-open", "handle-press", "hammer", "assembly")


@pytest.fixture(scope="module")
def suite() -> MetaWorldSuite:
    return MetaWorldSuite()


@pytest.fixture(scope="module")
def scenes(suite: MetaWorldSuite):
    """One scene per task, built lazily and shared by the module's tests (building one costs ~0.3 s)."""
    cache: dict[str, MetaWorldScene] = {}

    def get(task: str) -> MetaWorldScene:
        if task not in cache:
            cache[task] = suite.make_scene(task)
        cache[task].reset(0)
        return cache[task]

    yield get
    for scene in cache.values():
        scene.close()


def _project(obs, points: np.ndarray) -> np.ndarray:
    t = obs.world_from_camera
    pc = (points - t[:3, 3]) @ t[:3, :3]
    return pc[:, :2] / pc[:, 2:3] * [obs.intrinsics.fx, obs.intrinsics.fy] + [obs.intrinsics.cx, obs.intrinsics.cy]


# ----------------------------------------------------------------------------------------------------------------------
# plugin and parameters


def test_plugin_module_is_cheap_and_registers_the_suite() -> None:
    code = ("import sys, partflow_metaworld.plugin; "
            "print(any(m in sys.modules for m in ('mujoco', 'metaworld', 'gymnasium')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False", "importing the plugin module must not import the simulator"
    plugins = load_plugins()
    spec = plugins.registry.get("suite", "metaworld")
    assert spec.distribution == "partflow-metaworld"
    assert spec.params is MetaWorldParams


def test_params_are_validated() -> None:
    assert MetaWorldParams().width == 320 and MetaWorldParams().height == 240 and MetaWorldParams().max_steps == 500
    for bad in ({"width": 0}, {"width": 15}, {"height": -3}, {"height": 4097}, {"width": 320.0}, {"max_steps": 501},
                {"max_steps": 0}, {"cameras": ("nope",)}, {"cameras": ()}, {"cameras": "corner"},
                {"cameras": ("corner", "corner")}, {"max_depth": 0.0}, {"max_depth": float("inf")},
                {"max_depth": float("nan")}, {"mocap_box": "room"}, {"motion_threshold_m": -1.0},
                {"motion_threshold_m": float("nan")}, {"motion_threshold_deg": 720.0}):
        key = next(iter(bad))
        with pytest.raises(ValueError, match=key):
            MetaWorldParams(**bad)
    with pytest.raises(ConfigError, match="corner, corner2, corner3|'corner', 'corner2', 'corner3', 'corner4'"):
        MetaWorldParams(cameras=("corner", "topview"))  # an unknown camera is a ConfigError listing the known ones
    assert MetaWorldParams(width=16, height=16, cameras=("corner4",)).cameras == ("corner4",)
    spec = load_plugins().registry.get("suite", "metaworld")
    with pytest.raises(ConfigError, match="cameras"):
        spec.build({"cameras": ["topview"]})


def test_suite_has_the_papers_tasks(suite: MetaWorldSuite) -> None:
    assert suite.tasks == PAPER_TASKS
    assert all(TASKS[t].env_name == f"{t}-v3" for t in PAPER_TASKS)
    with pytest.raises(ConfigError, match="door-open"):
        suite.make_scene("door-opne")


# ----------------------------------------------------------------------------------------------------------------------
# parts and rendering


@pytest.mark.parametrize("task", PAPER_TASKS)
def test_part_mask_is_non_empty_from_every_camera(scenes, task: str) -> None:
    scene = scenes(task)
    assert scene.task == TASKS[task].sentence
    assert set(scene.part_ids()) <= set(scene.tracked_geom_ids())
    assert np.all(scene.model.geom_group[scene.part_ids()] <= 2)
    for camera in scene.cameras:
        obs = scene.observe(camera)
        assert obs.rgb.shape == (240, 320, 3) and obs.depth.dtype == np.float32
        assert obs.segmentation.dtype == np.int32 and obs.camera == camera
        part = scene.part_mask(obs.segmentation)
        assert part.sum() >= 20, f"{task}/{camera}: the part mask has only {part.sum()} pixels"
        assert np.all(scene.tracked_mask(obs.segmentation)[part])
        assert np.all(obs.depth[part] > 0)
        assert not np.isin(obs.segmentation, scene.robot_geom_ids()).any(), f"{task}/{camera}: robot pixels"
        assert np.all(obs.depth[obs.segmentation < 0] == 0), "background depth must be 0 (no measurement)"


def test_robot_is_hidden_from_perception_but_simulated(scenes) -> None:
    scene = scenes("door-open")
    before = {c: scene.observe(c) for c in scene.cameras}
    hand_before = scene.hand_pose()[:3, 3].copy()
    target = scene.mocap_pose()[0] + np.array([0.08, -0.05, 0.08])  # up and away, in free space
    for _ in range(25):
        scene.step_mocap(target, gripper=1.0)
    assert np.linalg.norm(scene.hand_pose()[:3, 3] - hand_before) > 0.05, "the arm did not move"
    for camera, obs in before.items():
        after = scene.observe(camera)
        np.testing.assert_array_equal(after.depth, obs.depth)
        np.testing.assert_array_equal(after.rgb, obs.rgb)
        np.testing.assert_array_equal(after.segmentation, obs.segmentation)
    with_robot = scene.render_rgb("corner", show_robot=True)
    assert np.mean(np.any(with_robot != before["corner"].rgb, axis=-1)) > 0.05, "the robot should show in a debug render"


def test_images_are_upright(scenes) -> None:
    scene = scenes("door-open")
    table_body = scene.model.body("tablelink").id
    table = [g for g in range(scene.model.ngeom) if scene.model.geom_bodyid[g] == table_body
             and scene.model.geom_group[g] in VISUAL_GROUPS]
    for camera in scene.cameras:
        obs = scene.observe(camera)
        base = np.array([[0.0, 0.7, 0.0], [0.1, 0.6, 0.0]])
        rows_low, rows_high = _project(obs, base)[:, 1], _project(obs, base + [0.0, 0.0, 0.3])[:, 1]
        assert np.all(rows_high < rows_low - 5), f"{camera}: world up does not point up in the image"
        table_rows = np.nonzero(np.isin(obs.segmentation, table))[0]
        door_rows = np.nonzero(scene.tracked_mask(obs.segmentation))[0]
        assert table_rows.mean() > door_rows.mean(), f"{camera}: the door should stand above the table"
    corner = scene.observe("corner")
    assert np.nonzero(np.isin(corner.segmentation, table))[0].mean() > corner.rgb.shape[0] / 2


@pytest.mark.parametrize("task", ["door-open", "faucet-open", "hammer"])
def test_camera_model_matches_mj_ray(scenes, task: str) -> None:
    """Back-project part pixels with the intrinsics/extrinsics and compare with MuJoCo's own ray casting."""
    scene = scenes(task)
    groups = np.zeros(6, dtype=np.uint8)
    groups[list(VISUAL_GROUPS)] = 1
    hit_geom = np.zeros(1, dtype=np.int32)
    rng = np.random.default_rng(0)
    for camera in scene.cameras:
        obs = scene.observe(camera)
        k, t = obs.intrinsics, obs.world_from_camera
        assert k.fx == pytest.approx(0.5 * k.height / np.tan(np.deg2rad(scene.model.cam_fovy[
            scene.model.camera(camera).id]) / 2))
        interior = ndimage.binary_erosion(scene.part_mask(obs.segmentation))  # silhouette pixels are ambiguous
        ys, xs = np.nonzero(interior)
        assert len(xs) >= 5
        pick = rng.choice(len(xs), size=min(25, len(xs)), replace=False)
        for u, v in zip(xs[pick], ys[pick]):
            d = float(obs.depth[v, u])
            point = t[:3, :3] @ np.array([(u - k.cx) / k.fx * d, (v - k.cy) / k.fy * d, d]) + t[:3, 3]
            direction = (point - t[:3, 3]) / np.linalg.norm(point - t[:3, 3])
            dist = mujoco.mj_ray(scene.model, scene.data, t[:3, 3], direction, groups, 1, -1, hit_geom)
            hit = t[:3, 3] + dist * direction
            assert hit_geom[0] == obs.segmentation[v, u]
            assert np.linalg.norm(hit - point) < 0.002, f"{task}/{camera} pixel {(u, v)}: depth off by >2 mm"
            np.testing.assert_allclose(_project(obs, hit[None])[0], [u, v], atol=0.01)


def test_known_body_projects_into_its_mask(scenes) -> None:
    scene = scenes("shelf-place")  # the block: a small box whose centre is inside its silhouette from every camera
    centre = scene.tracked_pose()[:3, 3]
    for camera in scene.cameras:
        obs = scene.observe(camera)
        u, v = np.round(_project(obs, centre[None])[0]).astype(int)
        assert scene.part_mask(obs.segmentation)[v, u], f"{camera}: block centre projects off the block"


# ----------------------------------------------------------------------------------------------------------------------
# episodes


def test_reset_is_seeded_and_reproducible(scenes) -> None:
    scene = scenes("button-press")

    def layout() -> tuple[np.ndarray, ...]:
        return scene.data.qpos.copy(), scene.model.body_pos.copy(), np.array(scene.env._target_pos, dtype=float)

    scene.reset(3)
    first = layout()
    image = scene.observe("corner").rgb
    for _ in range(10):
        scene.step_mocap(scene.mocap_pose()[0] + [0.0, 0.01, -0.01], gripper=1.0)
    scene.reset(4)
    other = layout()
    scene.reset(3)
    again = layout()
    assert scene.steps_taken == 0 and scene.seed == 3
    for a, b in zip(first, again):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(scene.observe("corner").rgb, image)
    assert not all(np.array_equal(a, b) for a, b in zip(first, other)), "different seeds gave the same episode"
    with pytest.raises(InputError):
        scene.reset(-1)


def test_step_mocap_counts_steps_and_stops_at_the_cap() -> None:
    scene = MetaWorldSuite(MetaWorldParams(max_steps=3, mocap_box="task")).make_scene("handle-press")
    try:
        assert (scene.steps_taken, scene.max_steps, scene.done) == (0, 3, False)
        low, high = scene.mocap_bounds
        for i in range(3):
            assert scene.step_mocap(high + 1.0, np.array([1.0, 0.0, 1.0, 0.0]), gripper=0.5) is False
            assert scene.steps_taken == i + 1
        np.testing.assert_allclose(scene.data.mocap_pos[0], high)  # clipped to the task's mocap box
        assert scene.done and "success" in scene.last_info
        with pytest.raises(PlanningError, match="reset"):
            scene.step_mocap(low)
        scene.reset(1)
        assert scene.steps_taken == 0
    finally:
        scene.close()
    with pytest.raises(SceneClosedError, match="closed"):
        scene.observe("corner")


def test_success_after_a_step_is_that_steps_flag_until_the_state_changes(scenes) -> None:
    scene = scenes("handle-press")
    host = scene.host
    assert host.step_success() is None  # nothing stepped since the reset: success() evaluates the state
    handle = scene.tracked_pose()[:3, 3]
    for _ in range(60):  # press the handle down with the closed fingers
        scene.step_mocap(handle + [0.0, 0.0, 0.02], np.array([1.0, 0.0, 1.0, 0.0]), gripper=1.0)
        assert host.step_success() == bool(scene.last_info["success"]) == scene.success()
    evaluated = scene.success()
    scene.data.qvel[:] += 0.01  # anything that changes the state ends the shortcut
    assert host.step_success() is None and scene.success() == evaluated
    scene.oracle_future("corner", 2, horizon=3, stop_at_success=False)  # restores the state bit for bit
    scene.step_mocap(scene.mocap_pose()[0])
    assert host.step_success() is not None


@pytest.mark.filterwarnings("ignore:Constant\\(s\\) may be too high:UserWarning")
def test_success_is_metaworlds_flag(scenes) -> None:
    from metaworld.policies import ENV_POLICY_MAP

    scene = scenes("button-press-topdown")
    policy = ENV_POLICY_MAP["button-press-topdown-v3"]()
    assert not scene.success()
    obs = scene._current_obs()
    for _ in range(150):
        obs, _, _, _, info = scene.env.step(np.clip(policy.get_action(obs.copy()), -1, 1))
        assert scene.success() == bool(info["success"])
        if info["success"]:
            break
    assert scene.success() and 0 < scene.steps_taken < 150


# ----------------------------------------------------------------------------------------------------------------------
# the robot: a resident Sawyer that embodiments adopt through a typed host


def test_scenes_offer_the_resident_sawyer_through_a_mujoco_host(suite: MetaWorldSuite, scenes) -> None:
    assert MetaWorldSuite.offers == (SAWYER,) and suite.robot_support() == SAWYER
    assert (SAWYER.simulator, SAWYER.meeting, SAWYER.robot) == (Simulator.MUJOCO, Meeting.ADOPT, "metaworld-sawyer")
    scene = scenes("door-open")
    host = scene.host
    assert isinstance(host, MetaWorldHost) and host.model is scene.model and host.data is scene.data
    assert host.control_dt == pytest.approx(scene.dt) and host.max_steps == scene.max_steps
    with pytest.raises(UnsupportedPairError, match="resident"):
        host.spec  # noqa: B018 - no build phase to insert a robot into
    workspace = host.workspace  # the above-table box: the task's floor, finite stand-ins for the open sides
    assert workspace.low[2] == pytest.approx(scene.mocap_bounds[0][2])
    assert workspace.low[:2] == (-UNBOUNDED_M, -UNBOUNDED_M) and workspace.high == (UNBOUNDED_M,) * 3
    with pytest.raises(ConfigError, match="without an embodiment"):
        scene.driver  # noqa: B018
    steps = scene.steps_taken
    host.set_mocap_target(scene.mocap_pose()[0] + [0.0, 0.0, 0.05])
    host.set_gripper(5.0)  # clipped to +1
    host.step()
    assert scene.steps_taken == steps + 1 and "success" in host.last_info
    with pytest.raises(InputError, match="quaternion"):
        host.set_mocap_target(np.zeros(3), np.zeros(4))
    with pytest.raises(InputError, match="gripper"):
        host.set_gripper(float("nan"))


def test_a_scene_made_with_the_sawyer_connects_a_new_driver_at_every_reset(registry) -> None:
    sawyer = registry.get("embodiment", "sawyer").build()
    with MetaWorldSuite().make_scene("faucet-open", sawyer) as scene:
        first = scene.driver
        np.testing.assert_allclose(first.ee_pose(), scene.hand_pose())
        first.command_pose(first.ee_pose())
        first.step()
        scene.reset(1)
        assert scene.driver is not first and scene.steps_taken == 0
        np.testing.assert_allclose(scene.driver.commanded_pose()[:3, 3], scene.mocap_pose()[0])


def test_render_view_shows_the_robot(scenes) -> None:
    scene = scenes("door-open")
    view = scene.render_view("corner")
    np.testing.assert_array_equal(view, scene.render_rgb("corner", show_robot=True))
    assert np.mean(np.any(view != scene.observe("corner").rgb, axis=-1)) > 0.05


# ----------------------------------------------------------------------------------------------------------------------
# oracle future


def test_oracle_future_door_open(scenes) -> None:
    scene = scenes("door-open")
    for _ in range(2):
        scene.step_mocap(scene.mocap_pose()[0], gripper=-1.0)
    before = scene.observe("corner")
    state = (scene.data.qpos.copy(), scene.data.qvel.copy(), scene.data.qacc_warmstart.copy())
    steps, success = scene.steps_taken, scene.success()

    video = scene.oracle_future("corner", num_frames=16)
    info = video.info

    # the expert solved the task in the copy, and nothing of that leaked into the episode
    assert info["expert_success"] and info["success_step"] is not None
    after = scene.observe("corner")
    np.testing.assert_array_equal(after.rgb, before.rgb)
    np.testing.assert_array_equal(after.depth, before.depth)
    for a, b in zip(state, (scene.data.qpos, scene.data.qvel, scene.data.qacc_warmstart)):
        np.testing.assert_array_equal(a, b)
    assert scene.steps_taken == steps and scene.success() == success

    # the video: frame 0 is the observation, then the door opening, robot-less, with the part mask and poses
    assert video.oracle and video.source == "oracle-rollout" and video.num_frames == 17
    np.testing.assert_array_equal(video.rgb[0], before.rgb)
    np.testing.assert_array_equal(video.depth[0], before.depth)
    np.testing.assert_array_equal(video.world_from_camera, before.world_from_camera)
    assert video.masks is not None and video.masks.sum(axis=(1, 2)).min() > 20
    np.testing.assert_array_equal(video.masks[0], scene.part_mask(before.segmentation))
    np.testing.assert_allclose(video.part_poses[0], scene.tracked_pose())
    rel = [video.part_poses[0][:3, :3].T @ p[:3, :3] for p in video.part_poses]
    angles = np.degrees(np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1)))
    assert angles[1] > 1.0 and angles[-1] > 30.0, f"the door should swing open, turned {angles.round(1)} deg"
    assert np.all(np.diff(angles) > -1.0), "the door opening should be monotonic"
    assert info["frame_steps"][1] == info["first_motion_step"] and info["frame_steps"][-1] == info["success_step"]

    # the episode continues bit for bit as if the rollout had not happened
    def run(n: int) -> np.ndarray:
        for _ in range(n):
            scene.step_mocap(scene.mocap_pose()[0] + [0.0, 0.0, -0.005], gripper=1.0)
        return scene.data.qpos.copy()

    with_oracle = run(5)
    scene.reset(0)
    for _ in range(2):
        scene.step_mocap(scene.mocap_pose()[0], gripper=-1.0)
    np.testing.assert_array_equal(run(5), with_oracle)


def test_oracle_future_checks_its_options(scenes) -> None:
    scene = scenes("faucet-open")
    with pytest.raises(InputError, match="valid options"):
        scene.oracle_future("corner", 4, nonsense=1)
    with pytest.raises(InputError, match="horizon"):
        scene.oracle_future("corner", 4, horizon=10_000)
    with pytest.raises(InputError, match="camera"):
        scene.oracle_future("topview", 4)
    video = scene.oracle_future("corner2", 4, horizon=20, stop_at_success=False)  # too short to reach success
    assert video.num_frames == 5 and video.info["expert_success"] is False
    assert video.info["frame_steps"][-1] == 20


def test_above_table_mocap_box_keeps_only_the_floor() -> None:
    scene = MetaWorldSuite(MetaWorldParams(max_steps=3)).make_scene("door-close")
    try:
        low, high = scene.mocap_bounds
        task_low = np.asarray(scene.env.mocap_low)
        assert np.all(np.isinf(low[:2])) and np.all(np.isinf(high)) and low[2] == task_low[2]
        target = np.array([0.0, task_low[1] - 0.05, task_low[2] - 0.05])  # nearer the robot than env.step allows
        scene.step_mocap(target, np.array([1.0, 0.0, 1.0, 0.0]))
        np.testing.assert_allclose(scene.data.mocap_pos[0], [target[0], target[1], task_low[2]])
    finally:
        scene.close()


# ----------------------------------------------------------------------------------------------------------------------
# cameras: all four corners, the paper's three by default


def test_corner4_is_observed_upright_without_being_configured(suite: MetaWorldSuite) -> None:
    with suite.make_scene("door-open") as scene:
        assert scene.cameras == ("corner", "corner2", "corner3")  # the protocol's defaults
        assert scene.all_cameras == ("corner", "corner2", "corner3", "corner4")
        model = scene.model
        table = [g for g in range(model.ngeom) if model.geom_bodyid[g] == model.body("tablelink").id
                 and model.geom_group[g] in VISUAL_GROUPS]
        obs = scene.observe("corner4")
        assert obs.camera == "corner4" and obs.rgb.shape == (240, 320, 3)
        base = np.array([[0.0, 0.7, 0.0], [0.1, 0.6, 0.0]])
        rows_low, rows_high = _project(obs, base)[:, 1], _project(obs, base + [0.0, 0.0, 0.3])[:, 1]
        assert np.all(rows_high < rows_low - 5), "corner4: world up does not point up in the image"
        table_rows = np.nonzero(np.isin(obs.segmentation, table))[0]
        assert table_rows.mean() > obs.rgb.shape[0] / 2, "corner4: the table should fill the lower half, as in corner"
        assert table_rows.mean() > np.nonzero(scene.tracked_mask(obs.segmentation))[0].mean()
        assert scene.part_mask(obs.segmentation).sum() >= 20
        video = scene.oracle_future("corner4", 2, horizon=5, stop_at_success=False)
        np.testing.assert_array_equal(video.rgb[0], obs.rgb)


def test_a_config_with_corner4_resolves_and_eval_accepts_it() -> None:
    from partflow.config import load_config_file, resolve_config
    from partflow.evaluation import _episode_axes
    from partflow.session import build_backends

    registry = load_plugins().registry
    raw = load_config_file(ORACLE_CONFIG)
    config = resolve_config(raw, registry, ["suite.cameras=[\"corner\", \"corner4\"]"])
    suite = config.build(registry, "suite")
    assert suite.params.cameras == ("corner", "corner4")
    with suite.make_scene("faucet-open") as scene:
        assert scene.cameras == ("corner", "corner4")
        assert scene.observe("corner4").camera == "corner4"
    with pytest.raises(ConfigError, match="topview"):
        resolve_config(raw, registry, ["suite.cameras=[\"corner\", \"topview\"]"])
    # partflow eval --cameras corner4 with the default (paper's) cameras configured
    backends = build_backends(resolve_config(raw, registry), registry)
    assert _episode_axes(backends, ["faucet-open"], None) == (["faucet-open"], ["corner", "corner2", "corner3"])
    assert _episode_axes(backends, ["faucet-open"], ["corner4"]) == (["faucet-open"], ["corner4"])
    with pytest.raises(ConfigError, match="corner4"):  # the error lists every camera the suite renders
        _episode_axes(backends, ["faucet-open"], ["topview"])


# ----------------------------------------------------------------------------------------------------------------------
# life cycle: explicit close, no finaliser


def test_close_is_idempotent_and_a_closed_scene_refuses_use(suite: MetaWorldSuite) -> None:
    assert "__del__" not in vars(MetaWorldScene) and "__del__" not in vars(MetaWorldSuite)
    with suite.make_scene("button-press") as scene:
        scene.observe("corner")
        renderer, env = scene._renderer, scene.env
    assert renderer._gl_context is None and renderer._mjr_context is None, "the GL context was not freed"
    scene.close()  # again: a no-op
    scene.close()
    assert "closed" in repr(scene)
    for use in (lambda: scene.observe("corner"), lambda: scene.reset(0), lambda: scene.model, lambda: scene.data,
                lambda: scene.env, lambda: scene.success(), lambda: scene.step_mocap(np.zeros(3)),
                lambda: scene.oracle_future("corner", 2), lambda: scene.steps_taken, lambda: scene.render_rgb("corner"),
                lambda: scene.host, lambda: scene.driver, lambda: scene.render_view("corner")):
        with pytest.raises(SceneClosedError, match="closed") as info:
            use()
        assert not is_planning_outcome(info.value), "using a closed scene is a fault, not a planning outcome"
    assert scene._env is None and scene._scratch is None and env is not None


def _rss_mb() -> float:
    """Current resident set size (not the peak) of this process in MiB."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def test_closing_a_scene_releases_its_memory(suite: MetaWorldSuite) -> None:
    """Six tasks in one process, each scene observed once and closed; the closed scenes stay referenced (as a harness
    that keeps them in a dict would), so only close() itself can release what they hold."""
    closed = []
    rss = []
    for task in PAPER_TASKS[:6]:
        scene = suite.make_scene(task)
        scene.observe("corner")
        scene.close()
        closed.append(scene)
        rss.append(_rss_mb())
    growth = rss[5] - rss[1]
    # each scene left open keeps ~25-30 MiB here (+100 MiB over four tasks before close() dropped the simulator)
    assert growth <= 60.0, f"RSS grew {growth:.0f} MiB from task 2 to task 6: {[round(r) for r in rss]}"


def test_run_command_prints_no_traceback_and_films_the_execution(tmp_path) -> None:
    """`partflow run` on Meta-World (the README's command) exits 0 with no traceback and no ignored exception, and
    films the execution through the closed loop's on_step and the scene's render_view."""
    exe = os.path.join(os.path.dirname(sys.executable), "partflow")
    env = {**os.environ, "MUJOCO_GL": "egl"}
    out = subprocess.run([exe, "run", "--config", str(ORACLE_CONFIG), "--set", "run.task=faucet-open",
                          "--out", str(tmp_path / "run")], capture_output=True, text=True, env=env, timeout=600, cwd=REPO)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "Traceback" not in out.stderr and "Exception ignored" not in out.stderr, out.stderr[-3000:]
    assert (tmp_path / "run" / "episode.json").is_file()
    assert (tmp_path / "run" / "execution.png").stat().st_size > 10_000, "no execution film"
