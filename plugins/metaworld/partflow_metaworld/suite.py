"""The Meta-World suite: seeded v3 episodes rendered robot-less, with ground-truth parts and an oracle future.

Conventions (see also :mod:`partflow.types`):

* Images are rendered upright: the corner cameras of Meta-World (corner, corner2, corner3, corner4) are stored upside
  down, so the scene rotates each of them 180 degrees about its own optical axis in the model (intrinsics and
  extrinsics stay consistent; a plain image flip would mirror the scene instead). Every one of them can be observed;
  :attr:`MetaWorldScene.cameras` are the configured defaults (``cameras``, the paper's three unless set).
* Perception is robot-less: the Sawyer (the body subtree of ``base``) and the mocap marker are moved to geom group
  :data:`HIDDEN_GROUP`, which the perception renders do not draw, so they are absent from RGB, depth and segmentation;
  sites (goal markers) are not drawn either. Physics does not read geom groups, so it is unchanged.
* ``depth`` is metric z-depth (metres along the optical axis); background and pixels beyond ``max_depth`` are 0.
  ``segmentation`` holds MuJoCo geom ids (int32), -1 for background.
* ``world_from_camera`` is OpenCV-style: ``[cam_xmat @ diag(1, -1, -1) | cam_xpos]``; intrinsics are square pixels,
  ``f = 0.5 * H / tan(fovy / 2)``, principal point at the image centre.

This module imports MuJoCo and Meta-World; it is imported only when the suite is built.
"""

from __future__ import annotations

import atexit
import contextlib
import difflib
import os
import time
import warnings
import weakref
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; must be set before mujoco is imported

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from metaworld.env_dict import ALL_V3_ENVIRONMENTS  # noqa: E402
from metaworld.policies import ENV_POLICY_MAP  # noqa: E402

from partflow.errors import ConfigError, InputError, PluginError, SceneClosedError  # noqa: E402
from partflow.interfaces import Embodiment, Scene, Suite, check_oracle_request  # noqa: E402
from partflow.robots import Meeting, RobotDriver, RobotSlot, Simulator, Support, check_support  # noqa: E402
from partflow.types import CameraIntrinsics, Observation, RGBDVideo  # noqa: E402
from partflow_metaworld.host import MetaWorldHost  # noqa: E402
from partflow_metaworld.params import CAMERAS, MetaWorldParams  # noqa: E402
from partflow_metaworld.tasks import TASKS, TaskSpec  # noqa: E402

HIDDEN_GROUP = 5
"""Geom group the robot's geoms are moved to; perception renders draw groups 0-2 only."""

VISUAL_GROUPS = (0, 1, 2)
"""Geom groups that are rendered (and that :func:`mujoco.mj_ray` checks should use); collision geoms are group 4."""

ORACLE_OPTIONS = ("motion_threshold_m", "motion_threshold_deg", "motion_reference", "horizon", "stop_at_success",
                  "spacing")
"""Keyword options :meth:`MetaWorldScene.oracle_future` accepts."""

_GEOM = int(mujoco.mjtObj.mjOBJ_GEOM)
_STATE_SPEC = int(mujoco.mjtState.mjSTATE_INTEGRATION)


def _post_constraint(data: mujoco.MjData) -> dict[str, np.ndarray]:
    """The outputs of ``mj_rnePostConstraint`` that ``mj_forward`` does not recompute (views into ``data``)."""
    return {"cacc": data.cacc, "cfrc_int": data.cfrc_int, "cfrc_ext": data.cfrc_ext}

_FLIP_YZ = np.diag([1.0, -1.0, -1.0])
_ROT_Z_180 = np.array([0.0, 0.0, 0.0, 1.0])  # (w, x, y, z)

SAWYER = Support(Simulator.MUJOCO, Meeting.ADOPT, "metaworld-sawyer")
"""How a robot meets a Meta-World scene: it adopts the resident Sawyer, in MuJoCo."""


_LIVE_SCENES: weakref.WeakSet[MetaWorldScene] = weakref.WeakSet()
_ATEXIT_REGISTERED = False


def _close_live_scenes() -> None:
    """Close the scenes still open at exit, before MuJoCo's EGL display is terminated (its atexit runs after ours)."""
    for scene in list(_LIVE_SCENES):
        with contextlib.suppress(Exception):  # best effort at interpreter exit
            scene.close()


def _free_renderer(renderer: mujoco.Renderer) -> None:
    """Free a renderer's GL and MuJoCo render contexts now."""
    try:
        renderer.close()
    finally:
        # never let mujoco.Renderer.__del__ retry a failed free later: it would print EGL errors at interpreter exit
        renderer._gl_context = None
        renderer._mjr_context = None


def _register_atexit() -> None:
    # Registered after the first GL context exists, so that it runs before mujoco.egl's eglTerminate (LIFO order).
    global _ATEXIT_REGISTERED
    if not _ATEXIT_REGISTERED:
        atexit.register(_close_live_scenes)
        _ATEXIT_REGISTERED = True


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64))
    return out


def _rotation_angle_deg(r: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0))))


class MetaWorldSuite(Suite):
    """The paper's 11 Meta-World v3 tasks (:data:`partflow_metaworld.tasks.TASKS`); an embodiment adopts the
    resident Sawyer (:data:`SAWYER`)."""

    offers = (SAWYER,)

    def __init__(self, params: MetaWorldParams | None = None) -> None:
        super().__init__(params if params is not None else MetaWorldParams())

    @property
    def tasks(self) -> tuple[str, ...]:
        """Task names: ``door-open``, ``door-close``, ``basketball``, ... (``-v3`` names are accepted too)."""
        return tuple(TASKS)

    def robot_support(self) -> Support:
        """Every Meta-World scene holds its Sawyer: embodiments adopt it."""
        return SAWYER

    def make_scene(self, task: str, embodiment: Embodiment | None = None) -> MetaWorldScene:
        """A scene of ``task``, already reset with seed 0 (call :meth:`MetaWorldScene.reset` to pick the episode);
        with ``embodiment``, its driver of the resident Sawyer is :attr:`MetaWorldScene.driver` after every reset
        (an embodiment that cannot adopt the Sawyer is an UnsupportedPairError here)."""
        if embodiment is not None:
            check_support(embodiment.label, type(embodiment).supports, self.label, SAWYER)
        name = task[:-3] if isinstance(task, str) and task.endswith("-v3") else task
        if name not in TASKS:
            hint = difflib.get_close_matches(str(name), list(TASKS), n=1)
            extra = f" Did you mean '{hint[0]}'?" if hint else ""
            raise ConfigError(f"unknown Meta-World task {task!r}; tasks of this suite: {', '.join(TASKS)}.{extra}")
        return MetaWorldScene(TASKS[name], self.params, embodiment)


class MetaWorldScene(Scene):
    """One Meta-World v3 episode: seeded reset, robot-less RGBD from named cameras, Meta-World's success flag.

    A robot driver gets the simulator through :attr:`host` (a :class:`~partflow_metaworld.host.MetaWorldHost`: model,
    data, one env step with the hand's mocap target and the gripper action it was given); a scene made with an
    embodiment holds that embodiment's :attr:`driver` of the resident Sawyer, connected anew after every reset.

    Public API at a glance:

    * episode: :meth:`reset`, :meth:`success`, :attr:`steps_taken`, :attr:`max_steps`, :attr:`steps_left`,
      :attr:`done`, :attr:`seed`, :attr:`last_info`
    * control: :attr:`host`, :attr:`driver`, :meth:`step_mocap`, :meth:`mocap_pose`, :attr:`mocap_bounds`,
      :meth:`hand_pose`, :meth:`tcp_center`, :attr:`dt`, :attr:`frame_skip`; raw access :attr:`env`, :attr:`model`,
      :attr:`data`
    * perception: :attr:`cameras`, :meth:`observe`, :meth:`intrinsics`, :meth:`world_from_camera`,
      :meth:`render_rgb` and :meth:`render_view` (for people; can show the robot)
    * parts: :attr:`task` (sentence), :meth:`part_ids` (grasped/touched sub-part), :attr:`tracked_body`,
      :meth:`tracked_geom_ids`, :meth:`tracked_pose`, :meth:`part_mask`, :meth:`tracked_mask`, :meth:`robot_geom_ids`
    * oracle: :meth:`oracle_future` (its diagnostics in the video's ``info``)
    * life cycle: :meth:`close` (also a context manager)
    """

    def __init__(self, spec: TaskSpec, params: MetaWorldParams, embodiment: Embodiment | None = None) -> None:
        self.spec = spec
        self.params = params
        self.task = spec.sentence
        self._closed = False
        self._renderer: mujoco.Renderer | None = None
        self._seed: int | None = None
        self._embodiment = embodiment
        self._driver: RobotDriver | None = None

        env = ALL_V3_ENVIRONMENTS[spec.env_name]()
        # As MT1 sets up its envs (goal visible to the scripted experts), but seeded by us instead of a task list.
        env._partially_observable = False
        env.__dict__.pop("sawyer_observation_space", None)  # cached property depends on observability
        env._set_task_called = True
        env._freeze_rand_vec = False
        env.seeded_rand_vec = True  # reset draws the object/goal vector from env.np_random, seeded in reset()
        env.max_path_length = params.max_steps
        self._env = env
        self._host = MetaWorldHost(env, *self._bounds(env, params))
        model = env.model
        self._policy_cls = ENV_POLICY_MAP[spec.env_name]

        # --- perception setup: robot hidden, cameras upright, fast offscreen rendering
        self._visual_group = model.geom_group.copy()
        base = model.body("base").id
        robot_bodies = {b for b in range(model.nbody) if self._has_ancestor(b, base)}
        robot_bodies |= {b for b in range(model.nbody) if model.body_mocapid[b] >= 0}  # the mocap marker sphere
        self._robot_geoms = np.array([g for g in range(model.ngeom) if model.geom_bodyid[g] in robot_bodies],
                                     dtype=np.int32)
        model.geom_group[self._robot_geoms] = HIDDEN_GROUP
        self._cam_ids: dict[str, int] = {}
        for name in CAMERAS:  # all of them, so that any can be named (eval --cameras corner4), not only the defaults
            cid = model.camera(name).id
            model.cam_quat[cid] = _quat_mul(model.cam_quat[cid], _ROT_Z_180)
            self._cam_ids[name] = cid
        model.vis.quality.offsamples = 0
        model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), params.width)
        model.vis.global_.offheight = max(int(model.vis.global_.offheight), params.height)
        try:
            self._renderer = mujoco.Renderer(model, height=params.height, width=params.width)
        except mujoco.FatalError as exc:
            raise PluginError(
                f"MuJoCo could not create an offscreen OpenGL context ({exc}). Set MUJOCO_GL=egl (or osmesa) in the "
                f"environment before mujoco is first imported (now MUJOCO_GL={os.environ.get('MUJOCO_GL')!r}; "
                "partflow_metaworld sets it only when it imports mujoco itself).") from exc
        _LIVE_SCENES.add(self)
        _register_atexit()
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        self._option = mujoco.MjvOption()
        self._option.geomgroup[:] = 0
        self._option.geomgroup[list(VISUAL_GROUPS)] = 1
        self._option.sitegroup[:] = 0
        self._scratch = mujoco.MjData(model)  # replays recorded states for rendering, never stepped

        # --- parts
        try:
            self._tracked_body_id = model.body(spec.tracked_body).id
        except KeyError as exc:
            raise PluginError(f"{spec.env_name} has no body {spec.tracked_body!r} to track") from exc
        rigid = {self._tracked_body_id} | {
            b for b in range(model.nbody) if self._has_ancestor(b, self._tracked_body_id, rigid_only=True)}
        self._tracked_geoms = np.array([g for g in range(model.ngeom) if model.geom_bodyid[g] in rigid
                                        and self._visual_group[g] in VISUAL_GROUPS], dtype=np.int32)
        self._tracked_contact_geoms = np.array([g for g in range(model.ngeom) if model.geom_bodyid[g] in rigid],
                                               dtype=np.int32)  # collision geoms included
        own = [int(g) for g in self._tracked_geoms if model.geom_bodyid[g] == self._tracked_body_id]
        if spec.grasp == "all":
            part = own
        elif spec.grasp == "farthest":
            part = [max(own, key=lambda g: float(np.linalg.norm(model.geom_pos[g])))]
        else:
            part = []
            for geom_name in spec.grasp:
                gid = model.geom(geom_name).id
                if gid not in own:
                    raise PluginError(f"{spec.env_name}: geom {geom_name!r} is not a visual geom of "
                                      f"{spec.tracked_body!r}")
                part.append(gid)
        if not part:
            raise PluginError(f"{spec.env_name}: body {spec.tracked_body!r} has no visual geom to grasp")
        self._part_geoms = np.array(sorted(part), dtype=np.int32)
        self.reset(0)

    # ------------------------------------------------------------------------------------------------------------------
    # identity and simulator access

    @property
    def task_name(self) -> str:
        """The suite's task name (``door-open``)."""
        return self.spec.name

    @property
    def env_name(self) -> str:
        """Meta-World's environment name (``door-open-v3``)."""
        return self.spec.env_name

    @property
    def env(self) -> Any:
        """The raw Meta-World env (``SawyerXYZEnv``; no gym wrappers)."""
        self._check_open()
        return self._env

    @property
    def host(self) -> MetaWorldHost:
        """The env as a MuJoCo host: what a driver of the Sawyer steps and reads."""
        self._check_open()
        return self._host

    @property
    def driver(self) -> RobotDriver:
        """The embodiment's driver of the resident Sawyer (scenes made with an embodiment), connected at each reset."""
        self._check_open()
        if self._driver is None:
            raise ConfigError(f"this {self.spec.name} scene was made without an embodiment, so it holds no driver: "
                              "make it with suite.make_scene(task, embodiment) to execute plans")
        return self._driver

    @property
    def last_info(self) -> dict[str, Any]:
        """Meta-World's ``info`` dict of the last env step (empty after a reset)."""
        return self._host.last_info

    @property
    def model(self) -> mujoco.MjModel:
        """The MuJoCo model (robot geoms are in group :data:`HIDDEN_GROUP`, cameras rotated upright)."""
        return self.env.model

    @property
    def data(self) -> mujoco.MjData:
        """The live MuJoCo data of the episode."""
        return self.env.data

    @property
    def seed(self) -> int | None:
        """The seed of the last reset."""
        return self._seed

    @property
    def cameras(self) -> tuple[str, ...]:
        """The default cameras (the suite's ``cameras``, the first is the default one): what a benchmark runs."""
        return tuple(self.params.cameras)

    @property
    def all_cameras(self) -> tuple[str, ...]:
        """Every camera this scene renders, upright: corner, corner2, corner3 and corner4."""
        return tuple(self._cam_ids)

    @property
    def steps_taken(self) -> int:
        """Env steps taken in this episode (Meta-World's ``curr_path_length``)."""
        return int(self.env.curr_path_length)

    @property
    def max_steps(self) -> int:
        """The episode cap in env steps."""
        return int(self.params.max_steps)

    @property
    def steps_left(self) -> int:
        """Env steps left before the cap."""
        return max(0, self.max_steps - self.steps_taken)

    @property
    def done(self) -> bool:
        """True once the cap is reached: :meth:`step_mocap` then refuses to step until :meth:`reset`."""
        return self.steps_taken >= self.max_steps

    @property
    def dt(self) -> float:
        """Simulated seconds per env step (``timestep * frame_skip``)."""
        return float(self.env.dt)

    @property
    def frame_skip(self) -> int:
        """Physics substeps per env step."""
        return int(self.env.frame_skip)

    @property
    def mocap_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The (low, high) box of hand (mocap) positions :meth:`step_mocap` clips to: the task's own box, or only its
        floor (``mocap_box``; unbounded sides are +-inf)."""
        return self.host.bounds

    @staticmethod
    def _bounds(env: Any, params: MetaWorldParams) -> tuple[np.ndarray, np.ndarray]:
        low = np.array(env.mocap_low, dtype=np.float64)
        high = np.array(env.mocap_high, dtype=np.float64)
        if params.mocap_box == "above-table":
            low[:2], high[:] = -np.inf, np.inf
        return low, high

    @property
    def tracked_body(self) -> str:
        """Name of the rigid body whose motion is followed (its pose is the oracle's ``part_poses``)."""
        return self.spec.tracked_body

    @property
    def tracked_body_id(self) -> int:
        """MuJoCo id of :attr:`tracked_body`."""
        return int(self._tracked_body_id)

    def part_ids(self) -> np.ndarray:
        """Geom ids (int32) of the sub-part to grasp or touch: the ground-truth part mask of the segmenter."""
        return self._part_geoms.copy()

    def tracked_geom_ids(self) -> np.ndarray:
        """Visual geom ids (int32) of the tracked rigid body (and bodies welded to it): the mask to track."""
        return self._tracked_geoms.copy()

    def tracked_ids(self) -> np.ndarray:
        """The segmentation ids the planner tracks (the :class:`~partflow.interfaces.Scene` hook)."""
        return self.tracked_geom_ids()

    def robot_geom_ids(self) -> np.ndarray:
        """Geom ids (int32) of the Sawyer and the mocap marker, hidden from every perception render."""
        return self._robot_geoms.copy()

    def part_mask(self, segmentation: np.ndarray) -> np.ndarray:
        """Boolean mask of :meth:`part_ids` in a segmentation image."""
        return np.isin(segmentation, self._part_geoms)

    def tracked_mask(self, segmentation: np.ndarray) -> np.ndarray:
        """Boolean mask of :meth:`tracked_geom_ids` in a segmentation image."""
        return np.isin(segmentation, self._tracked_geoms)

    def tracked_pose(self) -> np.ndarray:
        """World pose (4x4) of the tracked body now."""
        return self._body_pose(self.data, self._tracked_body_id)

    def hand_pose(self) -> np.ndarray:
        """World pose (4x4) of the Sawyer's ``hand`` body (welded to the mocap body)."""
        return self._body_pose(self.data, self.model.body("hand").id)

    def mocap_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The hand's mocap target now: position (3,) and quaternion (4,) ``(w, x, y, z)``."""
        return self.data.mocap_pos[0].copy(), self.data.mocap_quat[0].copy()

    def tcp_center(self) -> np.ndarray:
        """Meta-World's tool centre point: the midpoint of the two fingertip sites (3,)."""
        return np.array(self.env.tcp_center, dtype=np.float64)

    # ------------------------------------------------------------------------------------------------------------------
    # episode

    def reset(self, seed: int) -> None:
        """Start the episode of ``seed``: the same seed gives the same object and goal positions, bit for bit."""
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise InputError(f"seed must be a non-negative integer, got {seed!r}")
        self._check_open()
        self._env.seed(int(seed))
        self._env.reset()
        # Some tasks (faucet-open, assembly) move bodies in the model at reset without recomputing the kinematics, so
        # the data would show the previous episode's layout; recompute it, leaving the integration state untouched.
        self._restore_sim(self._save_sim())
        self._seed = int(seed)
        self._host.reset()
        if self._embodiment is not None:
            self._driver = self._embodiment.connect(self._host, RobotSlot(SAWYER))
            self._driver.home()

    def success(self) -> bool:
        """Meta-World's own success flag (``evaluate_state(...)["success"]``) for the current state. Right after an
        env step, while the state is the one it left, this is that step's ``info["success"]`` (cheap: the execution
        policy asks after every step)."""
        env = self.env
        if env._did_see_sim_exception:
            return False
        stepped = self._host.step_success()
        if stepped is not None:
            return stepped
        snapshot = self._snapshot_env()
        try:
            _, info = env.evaluate_state(self._current_obs(), np.zeros(4, dtype=np.float32))
        finally:
            self._restore_env(snapshot)
        return bool(info["success"])

    def step_mocap(self, pos: np.ndarray, quat: np.ndarray | None = None, gripper: float = -1.0) -> bool:
        """Advance one env step with the hand's mocap target at ``pos``/``quat`` and the gripper action ``gripper``
        (+1 closes, -1 opens): :meth:`MetaWorldHost.set_mocap_target`, :meth:`~MetaWorldHost.set_gripper` and
        :meth:`~MetaWorldHost.step` in one call (``pos`` is clipped to :attr:`mocap_bounds`; ``quat`` is
        ``(w, x, y, z)``, None keeps the current target orientation). Returns Meta-World's success flag after the
        step; the step counts toward :attr:`max_steps`."""
        host = self.host
        host.set_mocap_target(pos, quat)
        host.set_gripper(gripper)
        host.step()
        return bool(host.last_info["success"])

    # ------------------------------------------------------------------------------------------------------------------
    # perception

    def intrinsics(self, camera: str) -> CameraIntrinsics:
        """Pinhole intrinsics of ``camera`` at the scene's image size."""
        cid = self._camera_id(camera)
        return CameraIntrinsics.from_fovy(float(self.model.cam_fovy[cid]), self.params.width, self.params.height)

    def world_from_camera(self, camera: str) -> np.ndarray:
        """4x4 world-from-camera transform of ``camera`` in OpenCV axes (+x right, +y down, +z forward)."""
        cid = self._camera_id(camera)
        pose = np.eye(4)
        pose[:3, :3] = self.data.cam_xmat[cid].reshape(3, 3) @ _FLIP_YZ
        pose[:3, 3] = self.data.cam_xpos[cid]
        return pose

    def observe(self, camera: str) -> Observation:
        """Robot-less RGB, metric depth and geom-id segmentation of the current state from ``camera``."""
        self._check_open()
        cid = self._camera_id(camera)
        rgb, depth, seg = self._render(self.data, cid)
        return Observation(rgb=rgb, depth=depth, intrinsics=self.intrinsics(camera),
                           world_from_camera=self.world_from_camera(camera), segmentation=seg, camera=camera)

    def render_rgb(self, camera: str, *, show_robot: bool = False, show_sites: bool = False) -> np.ndarray:
        """An RGB image for people (debugging, videos of an execution), optionally with the robot and the sites."""
        self._check_open()
        cid = self._camera_id(camera)
        option = mujoco.MjvOption()
        option.geomgroup[:] = self._option.geomgroup
        if show_robot:
            option.geomgroup[HIDDEN_GROUP] = 1
        if not show_sites:
            option.sitegroup[:] = 0
        self._renderer.update_scene(self.data, camera=cid, scene_option=option)
        return self._renderer.render()

    def render_view(self, camera: str) -> np.ndarray:
        """The scene as people see it from ``camera``, robot shown (films of an execution)."""
        return self.render_rgb(camera, show_robot=True)

    def oracle_future(self, camera: str, num_frames: int = 16, **options: Any) -> RGBDVideo:
        """Ground-truth robot-less future from Meta-World's scripted expert, rendered from ``camera``.

        The expert runs in the live simulator from the current state (the full MuJoCo state and the env's episode
        attributes are saved first and restored afterwards, bit for bit) until success or ``horizon`` env steps. The
        tracked body's pose is recorded every env step; the future frames are ``num_frames`` steps spaced evenly from
        the first step where the part has moved (more than ``motion_threshold_m`` or ``motion_threshold_deg`` from its
        reference pose) to the success step (or the last step). Frame 0 is the current state. Frames are rendered by
        replaying the recorded states (no re-simulation), robot-less, with the part mask (:meth:`part_ids`) per frame
        and ``part_poses`` = world poses (N+1, 4, 4) of :attr:`tracked_body`.

        The reference pose (``motion_reference``) is by default ``"contact"``: the part's pose at the first step the
        robot touches it (the start pose if it never does), so that motion the part makes on its own before the robot
        acts (the hammer settling on the table after reset, the door of door-close swinging) does not start the
        frames during the approach; ``"start"`` measures from the pose at the current state.

        Options: ``motion_threshold_m``, ``motion_threshold_deg`` (defaults from the suite's parameters),
        ``motion_reference`` (``"contact"`` or ``"start"``), ``horizon`` (env steps, default and upper bound
        ``max_steps``), ``stop_at_success`` (default True; False runs the expert to the horizon and ends the frames
        there). Diagnostics and timings land in the video's ``info`` (``expert_success``: whether the expert
        succeeded; ``success_step``, ``frame_steps``, timings).
        """
        self._check_open()
        t_start = time.perf_counter()
        cid = self._camera_id(camera)
        check_oracle_request(num_frames, options, ORACLE_OPTIONS)
        thr_m = float(options.get("motion_threshold_m", self.params.motion_threshold_m))
        thr_deg = float(options.get("motion_threshold_deg", self.params.motion_threshold_deg))
        horizon = options.get("horizon", self.max_steps)
        stop_at_success = bool(options.get("stop_at_success", True))
        reference = options.get("motion_reference", "contact")
        if reference not in ("contact", "start"):
            raise InputError(f"motion_reference must be 'contact' or 'start', got {reference!r}")
        if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or \
                not 1 <= horizon <= self.max_steps:
            raise InputError(f"horizon must be an integer in 1..{self.max_steps} env steps, got {horizon!r}")
        if not (thr_m >= 0 and thr_deg >= 0):
            raise InputError(f"motion thresholds must be >= 0, got {thr_m} m and {thr_deg} deg")

        qpos, mocap_pos, mocap_quat, poses, success_step, contact_step = self._expert_rollout(
            int(horizon), stop_at_success)
        t_rollout = time.perf_counter()

        # the first step at which the part has left its reference pose
        ref_step = contact_step if reference == "contact" and contact_step is not None else 0
        ref = poses[ref_step]
        moved = [k for k in range(ref_step + 1, len(poses))
                 if np.linalg.norm(poses[k][:3, 3] - ref[:3, 3]) > thr_m
                 or _rotation_angle_deg(ref[:3, :3].T @ poses[k][:3, :3]) > thr_deg]
        last = success_step if success_step is not None else len(poses) - 1
        first = moved[0] if moved and moved[0] <= last else min(1, last)
        spacing = options.get("spacing", "motion")
        if spacing not in ("motion", "uniform"):
            raise InputError(f"spacing must be 'motion' or 'uniform', got {spacing!r}")
        if spacing == "uniform":  # over the whole rollout, approach included (the naive choice, for comparison)
            first = min(1, last)
        steps = [0] + [int(round(s)) for s in np.linspace(first, last, int(num_frames))]

        n = len(steps)
        h, w = self.params.height, self.params.width
        rgb = np.empty((n, h, w, 3), dtype=np.uint8)
        depth = np.empty((n, h, w), dtype=np.float32)
        masks = np.empty((n, h, w), dtype=bool)
        scratch = self._scratch
        model = self.model
        for i, k in enumerate(steps):
            scratch.qpos[:] = qpos[k]
            scratch.qvel[:] = 0.0
            scratch.mocap_pos[:] = mocap_pos[k]
            scratch.mocap_quat[:] = mocap_quat[k]
            mujoco.mj_forward(model, scratch)
            rgb[i], depth[i], seg = self._render(scratch, cid)
            masks[i] = self.part_mask(seg)
        part_poses = np.stack([poses[k] for k in steps]).astype(np.float64)
        t_end = time.perf_counter()

        info = {
            "camera": camera,
            "expert": self._policy_cls.__name__,
            "expert_success": success_step is not None,
            "success_step": success_step,
            "first_contact_step": contact_step,
            "motion_reference_step": ref_step,
            "first_motion_step": moved[0] if moved else None,
            "rollout_steps": len(poses) - 1,
            "frame_steps": steps,
            "rollout_s": t_rollout - t_start,
            "render_s": t_end - t_rollout,
            "total_s": t_end - t_start,
        }
        return RGBDVideo(rgb=rgb, depth=depth, intrinsics=self.intrinsics(camera),
                         world_from_camera=self.world_from_camera(camera), masks=masks,
                         source="oracle-rollout", oracle=True, part_poses=part_poses, info=info)

    # ------------------------------------------------------------------------------------------------------------------
    # life cycle

    def close(self) -> None:
        """Release what the scene holds: the renderer's GL and MuJoCo render contexts, the env (``env.close()``), its
        MuJoCo model and data, the replay data and the driver. Idempotent; using the scene afterwards raises
        :class:`~partflow.errors.SceneClosedError`."""
        if self._closed:
            return
        self._closed = True
        _LIVE_SCENES.discard(self)
        renderer, self._renderer = self._renderer, None
        env, self._env = self._env, None
        # drop every reference to the simulator, so that memory is freed even while a caller still holds the scene
        self._scratch = None
        self._option = None
        self._driver = None
        self._embodiment = None
        self._host.close()
        try:
            if renderer is not None:
                _free_renderer(renderer)
        finally:
            if env is not None:
                env.close()

    def __repr__(self) -> str:
        if self._closed:
            return f"MetaWorldScene({self.spec.name!r}, closed)"
        return f"MetaWorldScene({self.spec.name!r}, seed={self._seed}, steps={self.steps_taken}/{self.max_steps})"

    # ------------------------------------------------------------------------------------------------------------------
    # internals

    def _check_open(self) -> None:
        if self._closed:
            raise SceneClosedError(f"the {self.spec.name} Meta-World scene was closed; make a new one with "
                                   "make_scene() to keep using it")

    def _camera_id(self, camera: str) -> int:
        try:
            return self._cam_ids[camera]
        except (KeyError, TypeError):
            raise InputError(f"unknown camera {camera!r}; Meta-World scenes render {', '.join(self._cam_ids)}") \
                from None

    def _has_ancestor(self, body: int, ancestor: int, *, rigid_only: bool = False) -> bool:
        """True if ``body`` is ``ancestor`` or below it (through jointless bodies only, if ``rigid_only``)."""
        model = self._env.model
        while body != 0 and body != ancestor:
            if rigid_only and model.body_jntnum[body] > 0:
                return False
            body = int(model.body_parentid[body])
        return body == ancestor and ancestor != 0

    @staticmethod
    def _body_pose(data: mujoco.MjData, body: int) -> np.ndarray:
        pose = np.eye(4)
        pose[:3, :3] = data.xmat[body].reshape(3, 3)
        pose[:3, 3] = data.xpos[body]
        return pose

    def _render(self, data: mujoco.MjData, cam_id: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """RGB (uint8), depth (float32 metres, 0 = none) and geom ids (int32, -1 = background) of ``data``."""
        r = self._renderer
        r.update_scene(data, camera=cam_id, scene_option=self._option)
        rgb = r.render()
        r.enable_depth_rendering()
        try:
            depth = r.render().astype(np.float32, copy=False)
        finally:
            r.disable_depth_rendering()
        r.enable_segmentation_rendering()
        try:
            seg = r.render()
        finally:
            r.disable_segmentation_rendering()
        ids = np.where(seg[..., 1] == _GEOM, seg[..., 0], -1).astype(np.int32)
        depth[(ids < 0) | ~np.isfinite(depth) | (depth > self.params.max_depth)] = 0.0
        return rgb, depth, ids

    def _current_obs(self) -> np.ndarray:
        """Meta-World's 39-d observation of the current state, without advancing its frame stack."""
        env = self._env
        prev = None if env._prev_obs is None else np.array(env._prev_obs, copy=True)
        obs = env._get_obs()
        env._prev_obs = prev
        space = env.sawyer_observation_space
        return np.clip(obs, space.low, space.high).astype(np.float64)

    def _save_sim(self) -> dict[str, np.ndarray]:
        """The full MuJoCo integration state (everything ``mj_step`` reads) and the outputs of ``mj_rnePostConstraint``
        that ``mj_forward`` does not recompute."""
        model, data = self.model, self.data
        state = np.empty(mujoco.mj_stateSize(model, _STATE_SPEC))
        mujoco.mj_getState(model, data, state, _STATE_SPEC)
        return {"state": state, **{name: value.copy() for name, value in _post_constraint(data).items()}}

    def _restore_sim(self, saved: dict[str, np.ndarray]) -> None:
        """Put back a :meth:`_save_sim` state and recompute the derived quantities with ``mj_forward``.

        ``mj_forward`` overwrites ``qacc_warmstart`` with its solution, so the state is set a second time afterwards:
        the next ``mj_step`` then starts from exactly the saved warm start and the episode continues bit for bit as if
        the rollout had never happened (positions, contacts and everything rendered are recomputed identically)."""
        model, data = self.model, self.data
        mujoco.mj_setState(model, data, saved["state"], _STATE_SPEC)
        mujoco.mj_forward(model, data)
        mujoco.mj_setState(model, data, saved["state"], _STATE_SPEC)
        for name, value in _post_constraint(data).items():
            value[...] = saved[name]

    def _snapshot_env(self) -> dict[str, tuple[Any, np.ndarray | None]]:
        """The env's plain episode attributes (counters, flags, cached observations), to restore later."""
        snap: dict[str, tuple[Any, np.ndarray | None]] = {}
        for key, value in vars(self._env).items():
            if isinstance(value, np.ndarray):
                snap[key] = (value, value.copy())
            elif value is None or isinstance(value, (bool, int, float, str, np.generic)):
                snap[key] = (value, None)
        return snap

    def _restore_env(self, snap: dict[str, tuple[Any, np.ndarray | None]]) -> None:
        for key, (value, copy) in snap.items():
            if copy is not None and value.flags.writeable:
                value[...] = copy  # in place: some attributes are views into MjData/MjModel
            setattr(self._env, key, value)

    def _robot_touches_part(self) -> bool:
        contact = self.data.contact
        g1, g2 = np.asarray(contact.geom1), np.asarray(contact.geom2)
        robot1, robot2 = np.isin(g1, self._robot_geoms), np.isin(g2, self._robot_geoms)
        part1, part2 = np.isin(g1, self._tracked_contact_geoms), np.isin(g2, self._tracked_contact_geoms)
        return bool(np.any((robot1 & part2) | (robot2 & part1)))

    def _expert_rollout(self, horizon: int, stop_at_success: bool) -> tuple[
            list[np.ndarray], list[np.ndarray], list[np.ndarray], list[np.ndarray], int | None, int | None]:
        """Run the scripted expert from the current state and restore the state afterwards.

        Returns per env step (0 = now): qpos, mocap pos, mocap quat, tracked body pose; the first success step and the
        first step at which a robot geom touches the tracked body (None when it never happens).
        """
        env = self._env
        data = env.data
        saved = self._save_sim()
        snapshot = self._snapshot_env()
        body = self._tracked_body_id
        qpos = [data.qpos.copy()]
        mocap_pos = [data.mocap_pos.copy()]
        mocap_quat = [data.mocap_quat.copy()]
        poses = [self._body_pose(data, body)]
        success_step: int | None = None
        contact_step: int | None = 0 if self._robot_touches_part() else None
        try:
            policy = self._policy_cls()
            obs = self._current_obs()
            env.curr_path_length = 0
            env.max_path_length = horizon
            for k in range(1, horizon + 1):
                with warnings.catch_warnings():  # "Constant(s) may be too high": the experts' own gains, harmless
                    warnings.simplefilter("ignore", UserWarning)
                    action = np.clip(policy.get_action(obs.copy()), -1.0, 1.0)
                obs, _, _, truncated, info = env.step(action)
                qpos.append(data.qpos.copy())
                mocap_pos.append(data.mocap_pos.copy())
                mocap_quat.append(data.mocap_quat.copy())
                poses.append(self._body_pose(data, body))
                if contact_step is None and self._robot_touches_part():
                    contact_step = k
                if info["success"] and success_step is None:
                    success_step = k
                    if stop_at_success:
                        break
                if truncated or env._did_see_sim_exception:
                    break
        finally:
            self._restore_sim(saved)
            self._restore_env(snapshot)
        return qpos, mocap_pos, mocap_quat, poses, success_step, contact_step
