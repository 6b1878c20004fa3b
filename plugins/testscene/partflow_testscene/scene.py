"""The MuJoCo scene of the ``testscene`` suite: a textured part moved kinematically along a scripted motion.

Nothing is simulated: the part is a mocap body whose pose is written and propagated with ``mj_forward``. Images come
from one offscreen :class:`mujoco.Renderer` per scene (shadows, reflections and multisampling off), created on first use
and freed by :meth:`TestScene.close`, which also drops the model and data: a closed scene raises
:class:`~partflow.errors.SceneClosedError` when it is used again.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import weakref

os.environ.setdefault("MUJOCO_GL", "egl")  # must precede the mujoco import; an explicit user choice wins

from typing import Any  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from partflow.errors import ConfigError, InputError, PluginError, SceneClosedError  # noqa: E402
from partflow.interfaces import Scene  # noqa: E402
from partflow.types import CameraIntrinsics, Observation, RGBDVideo, check_pose  # noqa: E402
from partflow_testscene.mjcf import CAMERAS, NOMINAL_PART_POS, scene_xml  # noqa: E402
from partflow_testscene.motion import TASK_SENTENCES, TASKS, PartMotion, pose_error, rot_z  # noqa: E402
from partflow_testscene.params import TestSceneParams  # noqa: E402

SUCCESS_POS_TOL_M = 0.01
"""Largest distance between the part's body origin and its final pose for :meth:`TestScene.success`."""
SUCCESS_ROT_TOL_DEG = 3.0
"""Largest rotation between the part's body and its final pose for :meth:`TestScene.success`."""
OPENCV_FROM_MUJOCO_CAMERA = np.diag([1.0, -1.0, -1.0])
"""MuJoCo cameras look along -z with +y up; OpenCV cameras look along +z with +y down."""
ORACLE_SOURCE = "testscene-oracle"

_RENDERING: weakref.WeakSet[TestScene] = weakref.WeakSet()
"""Scenes that hold a renderer; closed by an exit hook that runs before MuJoCo's own EGL clean-up."""
_EXIT_HOOK_REGISTERED = False


def _close_renderers_at_exit() -> None:
    for scene in list(_RENDERING):
        with contextlib.suppress(Exception):  # best effort at interpreter exit
            scene.close()


def _free_renderer(renderer: mujoco.Renderer) -> None:
    """Free a renderer's GL and MuJoCo render contexts now."""
    try:
        renderer.close()
    finally:
        # never let mujoco.Renderer.__del__ retry a failed free later (it prints EGL errors at exit)
        renderer._gl_context = None
        renderer._mjr_context = None


class TestScene(Scene):
    """One episode of a ``testscene`` task: the part starts at a seeded pose and its motion is known exactly.

    The state of the part is its progress ``t`` in [0, 1] along the task's motion (0 after :meth:`reset`, 1 at the
    goal), unless it was placed freely with :meth:`set_part_pose`.
    """

    __test__ = False  # not a pytest test class, despite its name

    def __init__(self, task: str, params: TestSceneParams | None = None, *, seed: int | None = None) -> None:
        if task not in TASKS:
            raise ConfigError(f"unknown testscene task {task!r}; tasks are {', '.join(TASKS)}")
        self.params = params if params is not None else TestSceneParams()
        self.task_name = task
        self.task = TASK_SENTENCES[task]
        p = self.params
        self._closed = False
        self._model = mujoco.MjModel.from_xml_string(scene_xml(width=p.width, height=p.height, fovy_deg=p.fovy_deg))
        self._data = mujoco.MjData(self._model)
        self._renderer: mujoco.Renderer | None = None
        self._option = mujoco.MjvOption()
        self._far = float(self._model.vis.map.zfar * self._model.stat.extent)
        self._body = mujoco.mj_name2id(self._model, mujoco.mjtObj.mjOBJ_BODY, "part")
        self._mocap = int(self._model.body_mocapid[self._body])
        self._part_geoms = np.flatnonzero(self._model.geom_bodyid == self._body).astype(np.int32)
        self._camera_ids = {name: mujoco.mj_name2id(self._model, mujoco.mjtObj.mjOBJ_CAMERA, name) for name in CAMERAS}
        self._progress: float | None = 0.0
        self.seed = 0
        self._motion = PartMotion(task, np.eye(4))
        self._noise_rng = np.random.default_rng(0)
        self.reset(self.params.seed if seed is None else seed)

    # ------------------------------------------------------------------------------------------------------------------
    # Scene interface

    @property
    def cameras(self) -> tuple[str, ...]:
        """Camera names: ``"front"`` (the default view) and ``"side"``."""
        return tuple(CAMERAS)

    def reset(self, seed: int) -> None:
        """Jitter the part's start pose with ``numpy.random.default_rng(seed)`` and put it there (progress 0)."""
        seed = int(seed)
        self.seed = seed
        rng = np.random.default_rng(seed)
        j = self.params.jitter_pos_m
        offset = rng.uniform(-1.0, 1.0, 3) * np.array([j, j, 0.5 * j])
        yaw = np.deg2rad(self.params.jitter_yaw_deg) * rng.uniform(-1.0, 1.0)
        start = rot_z(yaw)
        start[:3, 3] = NOMINAL_PART_POS + offset
        self._motion = PartMotion(self.task_name, start)
        self._noise_rng = np.random.default_rng([seed, 1])
        self.set_progress(0.0)

    @property
    def max_steps(self) -> int:
        """0: the scene holds no robot, so no control step is ever taken in it."""
        return 0

    def observe(self, camera: str = "front") -> Observation:
        """RGB, metric z-depth (0 where nothing is hit), geom-id segmentation (-1 off geoms) and calibration."""
        rgb, depth, seg = self._render(camera)
        return Observation(rgb=rgb, depth=depth, intrinsics=self.intrinsics(camera),
                           world_from_camera=self.world_from_camera(camera), segmentation=seg, camera=camera)

    def part_ids(self) -> np.ndarray:
        """Geom ids (int32) of the part: its textured panel and its handle."""
        return self._part_geoms.copy()

    def success(self) -> bool:
        """Whether the part is at the final pose of its motion within 1 cm and 3 degrees."""
        dist, angle = pose_error(self.part_pose(), self._motion.final)
        return dist <= SUCCESS_POS_TOL_M and angle <= SUCCESS_ROT_TOL_DEG

    def oracle_future(self, camera: str = "front", num_frames: int | None = None, **options: Any) -> RGBDVideo:
        """Frames 0..N rendered along the scripted motion, from the current progress (frame 0) to the goal (frame N).

        After :meth:`reset` frame 0 is the start pose and frames 1..N are evenly spaced along the whole motion.
        ``num_frames`` defaults to ``params.num_frames``; ``options`` (e.g. the oracle generator's ``spacing``) are
        accepted for interface compatibility and ignored: the scripted motion has no idle phase, every spacing is even.
        The video carries per-frame part masks and ``part_poses`` (world poses of the part's body); the part is put back
        where it was afterwards.
        """
        del options
        self._check_open()
        n = self._num_frames(num_frames)
        if self._progress is None:  # a caller's misuse, not a planning outcome
            raise InputError("the testscene part was placed off its scripted motion with set_part_pose(); call "
                             "reset() or set_progress() before asking for the oracle future")
        self._check_camera(camera)
        t0 = self._progress
        ids = self._part_geoms
        rgbs, depths, masks, poses = [], [], [], []
        try:
            for t in np.linspace(t0, 1.0, n + 1):
                self._apply_pose(self._motion.pose(float(t)))
                rgb, depth, seg = self._render(camera)
                rgbs.append(rgb)
                depths.append(depth)
                masks.append(np.isin(seg, ids))
                poses.append(self.part_pose())
        finally:
            self.set_progress(t0)
        return RGBDVideo(rgb=np.stack(rgbs), depth=np.stack(depths), intrinsics=self.intrinsics(camera),
                         world_from_camera=self.world_from_camera(camera), masks=np.stack(masks),
                         source=ORACLE_SOURCE, oracle=True, part_poses=np.stack(poses))

    # ------------------------------------------------------------------------------------------------------------------
    # ground truth and state

    def ground_truth_motion(self, num_frames: int | None = None) -> np.ndarray:
        """``(N+1, 4, 4)`` world-frame displacements ``D_n`` of the part from frame 0, ``X_n = D_n @ X_0``.

        The frames are those of :meth:`oracle_future`: from the current progress (the start pose after :meth:`reset`)
        to the goal, evenly spaced; ``D_0`` is the identity.
        """
        n = self._num_frames(num_frames)
        if self._progress is None:
            raise InputError("the testscene part was placed off its scripted motion with set_part_pose(); call "
                             "reset() or set_progress() first")
        return self._motion.displacements(n, self._progress)

    @property
    def motion(self) -> PartMotion:
        """The scripted motion of this episode (anchored at the seeded start pose)."""
        return self._motion

    @property
    def start_pose(self) -> np.ndarray:
        """World pose of the part's body at progress 0."""
        return self._motion.start.copy()

    @property
    def final_pose(self) -> np.ndarray:
        """World pose of the part's body at progress 1 (the goal judged by :meth:`success`)."""
        return self._motion.final

    @property
    def progress(self) -> float | None:
        """Progress along the motion, or ``None`` when the part was placed with :meth:`set_part_pose`."""
        return self._progress

    def set_progress(self, t: float) -> None:
        """Move the part to progress ``t`` in [0, 1] of its motion (0 = start pose, 1 = goal)."""
        t = float(t)
        if not (np.isfinite(t) and 0.0 <= t <= 1.0):
            raise InputError(f"progress must be in [0, 1], got {t!r}")
        self._apply_pose(self._motion.pose(t))
        self._progress = t

    def set_part_pose(self, pose: np.ndarray) -> None:
        """Place the part's body at the world pose ``pose`` (4x4), off the scripted motion."""
        self._apply_pose(check_pose("testscene part pose", pose))
        self._progress = None

    def part_pose(self) -> np.ndarray:
        """Current world pose (4x4 float64) of the part's body."""
        data = self.data
        out = np.eye(4)
        out[:3, :3] = data.xmat[self._body].reshape(3, 3)
        out[:3, 3] = data.xpos[self._body]
        return out

    # ------------------------------------------------------------------------------------------------------------------
    # cameras

    def intrinsics(self, camera: str = "front") -> CameraIntrinsics:
        """Pinhole intrinsics of ``camera``: ``f = 0.5 H / tan(fovy / 2)``, principal point at the image centre.

        Pixel ``(x, y)`` is the centre of column x and row y, so the centre of the image is ``((W-1)/2, (H-1)/2)``.
        """
        cid = self._check_camera(camera)
        return CameraIntrinsics.from_fovy(float(self.model.cam_fovy[cid]), self.params.width, self.params.height)

    def world_from_camera(self, camera: str = "front") -> np.ndarray:
        """4x4 pose of ``camera`` in the world, in OpenCV axes (+x right, +y down, +z forward)."""
        cid = self._check_camera(camera)
        data = self.data
        out = np.eye(4)
        out[:3, :3] = data.cam_xmat[cid].reshape(3, 3) @ OPENCV_FROM_MUJOCO_CAMERA
        out[:3, 3] = data.cam_xpos[cid]
        return out

    @property
    def model(self) -> mujoco.MjModel:
        """The MuJoCo model (read it; do not edit it)."""
        self._check_open()
        return self._model

    @property
    def data(self) -> mujoco.MjData:
        """The MuJoCo data, kinematics up to date (use the scene's setters to move the part)."""
        self._check_open()
        return self._data

    @property
    def far(self) -> float:
        """Far clipping distance (metres): depth there and beyond is reported as 0 (invalid)."""
        return self._far

    # ------------------------------------------------------------------------------------------------------------------
    # life cycle

    def close(self) -> None:
        """Free the offscreen renderer (its GL and MuJoCo render contexts) and drop the model and data. Idempotent;
        using the scene afterwards raises :class:`~partflow.errors.SceneClosedError`."""
        if self._closed:
            return
        self._closed = True
        _RENDERING.discard(self)
        renderer, self._renderer = self._renderer, None
        self._model = self._data = None
        if renderer is not None:
            _free_renderer(renderer)

    # ------------------------------------------------------------------------------------------------------------------
    # internals

    def _check_open(self) -> None:
        if self._closed:
            raise SceneClosedError(f"the testscene {self.task_name!r} scene was closed; make a new one with "
                                   "make_scene() to keep using it")

    def _num_frames(self, num_frames: int | None) -> int:
        n = self.params.num_frames if num_frames is None else num_frames
        if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
            raise InputError(f"num_frames must be an integer >= 1 (future frames after frame 0), got {num_frames!r}")
        return int(n)

    def _check_camera(self, camera: str) -> int:
        cid = self._camera_ids.get(camera, -1)
        if cid < 0:
            raise ConfigError(f"unknown testscene camera {camera!r}; cameras are {', '.join(CAMERAS)}")
        return cid

    def _apply_pose(self, pose: np.ndarray) -> None:
        model, data = self.model, self.data
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, np.ascontiguousarray(pose[:3, :3]).reshape(-1))
        data.mocap_pos[self._mocap] = pose[:3, 3]
        data.mocap_quat[self._mocap] = quat
        mujoco.mj_forward(model, data)

    def _get_renderer(self) -> mujoco.Renderer:
        global _EXIT_HOOK_REGISTERED
        self._check_open()
        if self._renderer is None:
            try:
                renderer = mujoco.Renderer(self._model, self.params.height, self.params.width)
            except Exception as exc:  # noqa: BLE001 - GL set-up fails in several ways, all reported the same
                raise PluginError(
                    f"testscene could not create a MuJoCo offscreen renderer ({type(exc).__name__}: {exc}). Rendering "
                    f"without a display needs MUJOCO_GL=egl (or osmesa) set before anything imports mujoco; it is "
                    f"{os.environ.get('MUJOCO_GL')!r} here.") from exc
            renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
            renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
            self._renderer = renderer
            _RENDERING.add(self)
            if not _EXIT_HOOK_REGISTERED:  # registered after MuJoCo's EGL exit hook, so it runs before it
                atexit.register(_close_renderers_at_exit)
                _EXIT_HOOK_REGISTERED = True
        return self._renderer

    def _render(self, camera: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """RGB uint8, depth float32 (metres, 0 = invalid) and geom-id segmentation int32 of ``camera``."""
        self._check_camera(camera)
        r = self._get_renderer()
        r.update_scene(self._data, camera=camera, scene_option=self._option)
        rgb = r.render()
        r.enable_depth_rendering()
        try:
            depth = r.render()
        finally:
            r.disable_depth_rendering()
        r.enable_segmentation_rendering()
        try:
            objects = r.render()
        finally:
            r.disable_segmentation_rendering()
        seg = np.where(objects[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), objects[..., 0], -1).astype(np.int32)
        depth = np.asarray(depth, dtype=np.float32)
        valid = np.isfinite(depth) & (depth > 0) & (depth < 0.99 * self._far)
        if self.params.noise_depth_m > 0:
            noise = self._noise_rng.normal(0.0, self.params.noise_depth_m, depth.shape).astype(np.float32)
            depth = np.maximum(depth + noise, np.float32(1e-4))
        depth = np.where(valid, depth, np.float32(0.0)).astype(np.float32)
        return np.ascontiguousarray(rgb), depth, seg
