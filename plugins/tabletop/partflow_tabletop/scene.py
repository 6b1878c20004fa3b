"""One tabletop episode: its layout in a physics world (PyBullet, MuJoCo or SAPIEN), an optional inserted robot, and
the render twin every perception image comes from.

Reset order: the objects settle alone in a world of the configured simulator; the episode's world is then built
again with the robot inserted at the layout's mount (MuJoCo: attached before the world compiles; SAPIEN: loaded into
its scene), the settled object state is written into it, the embodiment connects its driver and the driver homes.
So the settled layout is the same with any robot or none, and the same within about a millimetre in every simulator.
"""

from __future__ import annotations

import atexit
import contextlib
import time
import weakref
from typing import Any

import numpy as np

from partflow.errors import ConfigError, InputError, SceneClosedError
from partflow.interfaces import Embodiment, Scene, check_oracle_request
from partflow.robots import Meeting, RobotDriver, RobotSlot, SapienHost, Support
from partflow.types import CameraIntrinsics, Observation, RGBDVideo
from partflow_tabletop import judges
from partflow_tabletop.cameras import CAMERAS
from partflow_tabletop.layout import Layout, make_layout
from partflow_tabletop.motions import scripted_motion
from partflow_tabletop.params import TabletopParams
from partflow_tabletop.state import KinematicState, PhysicsWorld
from partflow_tabletop.twin import RenderTwin

_LIVE_SCENES: weakref.WeakSet[TabletopScene] = weakref.WeakSet()
_ATEXIT = []


def _close_live_scenes() -> None:
    """Close scenes still open at exit, before MuJoCo's EGL display goes (its atexit runs after ours)."""
    for scene in list(_LIVE_SCENES):
        with contextlib.suppress(Exception):  # best effort at interpreter exit
            scene.close()


def _track(scene: TabletopScene) -> None:
    _LIVE_SCENES.add(scene)
    if not _ATEXIT:  # registered after the first GL context exists, so that it runs before eglTerminate (LIFO)
        atexit.register(_close_live_scenes)
        _ATEXIT.append(True)


ORACLE_OPTIONS = ("spacing",)
"""Keyword options :meth:`TabletopScene.oracle_future` accepts (``spacing``: ``motion`` or ``uniform``; the scripted
motion has no approach phase, so both space frames evenly over the part's motion)."""


def make_world(layout: Layout, params: TabletopParams) -> PhysicsWorld:
    """A world of ``params.simulator`` holding ``layout``'s objects (MuJoCo: not compiled yet)."""
    kw: dict[str, Any] = dict(timestep=params.timestep, physics_steps=params.physics_steps,
                              max_steps=params.max_steps, cameras=CAMERAS, size=(params.width, params.height))
    if params.simulator == "pybullet":
        from partflow_tabletop.pybullet_world import PyBulletWorld

        return PyBulletWorld(layout, **kw)
    if params.simulator == "sapien":
        from partflow_tabletop.sapien_world import SapienWorld

        return SapienWorld(layout, **kw)
    from partflow_tabletop.mujoco_world import MuJoCoWorld

    return MuJoCoWorld(layout, **kw)


def write_state(world: PhysicsWorld, state: KinematicState) -> None:
    """Put ``state``'s loose-object poses and joint positions into ``world``."""
    for placed in state.layout.objects:
        name = placed.model.name
        if not placed.model.fixed:
            world.set_root_pose(name, state.roots[name])
        for joint in placed.model.joints:
            world.set_joint_position(name, joint.name, state.joint_position(name, joint.name))


class TabletopScene(Scene):
    """A tabletop task in PyBullet, MuJoCo or SAPIEN, robot-less RGBD from the render twin, success from object state."""

    def __init__(self, task: str, params: TabletopParams, support: Support, embodiment: Embodiment | None) -> None:
        self.task_name = task
        self.params = params
        self.support = support
        self.embodiment = embodiment
        self.task = make_layout(task, 0).sentence
        self.layout: Layout | None = None
        self.world: PhysicsWorld | None = None
        self._twin: RenderTwin | None = None
        self._view: Any = None  # SAPIEN only: the picture's view model (partflow_tabletop.sapien_view.SapienView)
        self._driver: RobotDriver | None = None
        self._closed = False
        self.last_oracle_info: dict[str, Any] = {}
        """Diagnostics of the last :meth:`oracle_future` (``expert_success``: the scripted end state is judged)."""
        self.last_reset_s = 0.0

    # --- episode
    def reset(self, seed: int) -> None:
        """Build the episode of ``seed`` (see the module docstring for the order)."""
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise InputError(f"seed must be a non-negative integer, got {seed!r}")
        self._check_open()
        t0 = time.perf_counter()
        self._release()
        layout = make_layout(self.task_name, int(seed))
        settling = make_world(layout, self.params)
        try:
            settling.finish_build()
            settling.advance(self.params.settle_s)
            settled = KinematicState.of(settling)
        finally:
            settling.close()
        world = make_world(layout, self.params)
        self.layout, self.world, self.task = layout, world, layout.sentence
        slot = RobotSlot(self.support, layout.mount) if self.embodiment is not None else None
        if slot is not None:
            self.embodiment.insert(world, slot)
        world.finish_build()
        write_state(world, settled)
        if slot is not None:
            self._driver = self.embodiment.connect(world, slot)
            self._driver.home()
        if self._twin is None or not self._twin.reload(layout.objects):
            self._close_twin()
            self._twin = RenderTwin(layout.objects, CAMERAS, self.params.width, self.params.height,
                                    self.params.max_depth)
            _track(self)
        self.last_oracle_info = {}
        self.last_reset_s = time.perf_counter() - t0

    def success(self) -> bool:
        """The task's judge on the live object state."""
        return judges.success(self._world(), self.params)

    @property
    def max_steps(self) -> int:
        return int(self.params.max_steps)

    @property
    def steps_taken(self) -> int:
        """Control steps taken since the reset."""
        return int(self._world().steps_taken)

    @property
    def driver(self) -> RobotDriver:
        if self._driver is None:
            if self.embodiment is None:
                return super().driver
            raise ConfigError("the tabletop scene has no driver yet: call reset(seed) first")
        return self._driver

    # --- perception
    @property
    def cameras(self) -> tuple[str, ...]:
        return tuple(self.params.cameras)

    @property
    def all_cameras(self) -> tuple[str, ...]:
        return tuple(CAMERAS)

    def intrinsics(self, camera: str) -> CameraIntrinsics:
        """Pinhole intrinsics of ``camera`` at the scene's image size."""
        return CameraIntrinsics.from_fovy(self._camera(camera).fovy, self.params.width, self.params.height)

    def observe(self, camera: str) -> Observation:
        """Robot-less RGB, metric depth and segmentation (render-twin geom ids, -1 background) of the live state."""
        self._camera(camera)
        twin = self._render_twin()
        twin.set_poses(self._world().link_poses())
        rgb, depth, seg = twin.render(camera)
        return Observation(rgb=rgb, depth=depth, intrinsics=self.intrinsics(camera),
                           world_from_camera=twin.world_from_camera(camera), segmentation=seg, camera=camera)

    def part_ids(self) -> np.ndarray:
        obj, link, role = self._layout().part
        return self._render_twin().geom_ids(obj, link, role)

    def tracked_ids(self) -> np.ndarray:
        obj, link = self._layout().tracked
        return self._render_twin().geom_ids(obj, link)

    def tracked_pose(self) -> np.ndarray:
        """World pose of the body that carries the part, now."""
        return self._world().link_pose(*self._layout().tracked)

    def render_view(self, camera: str) -> np.ndarray:
        """A picture for people, robot shown: MuJoCo's renderer, PyBullet's TinyRenderer, or in SAPIEN (which cannot
        render on CPU) a MuJoCo view of the objects and, in grey, of the robot's collision shapes
        (:mod:`partflow_tabletop.sapien_view`; the scene keeps that view across episodes: its GL context is costly).
        Perception never sees it: :meth:`observe` draws the render twin."""
        self._camera(camera)
        world = self._world()
        if isinstance(world, SapienHost):
            from partflow_tabletop.sapien_world import SapienWorld  # sapien is loaded: the world runs on it

            if isinstance(world, SapienWorld):
                self._view = world.view(self._view)
                return self._view.render(camera, world.link_poses())
        return world.render_view(camera)

    def oracle_future(self, camera: str, num_frames: int = 16, **options: Any) -> RGBDVideo:
        """The part moved along its scripted motion (no robot), rendered by the twin: frame 0 is now, frames 1..N
        are evenly spaced over the motion; ``part_poses`` holds the tracked body's world pose per frame."""
        self._camera(camera)
        check_oracle_request(num_frames, options, ORACLE_OPTIONS)
        if options.get("spacing", "motion") not in ("motion", "uniform"):
            raise InputError(f"spacing must be 'motion' or 'uniform', got {options['spacing']!r}")
        t0 = time.perf_counter()
        motion = scripted_motion(self._world())
        twin = self._render_twin()
        n, h, w = int(num_frames) + 1, self.params.height, self.params.width
        rgb, depth = np.empty((n, h, w, 3), np.uint8), np.empty((n, h, w), np.float32)
        masks, poses = np.empty((n, h, w), bool), np.empty((n, 4, 4))
        part = self.part_ids()
        state = None
        for i in range(n):
            state = motion(i / (n - 1))
            twin.set_poses(state.link_poses())
            rgb[i], depth[i], seg = twin.render(camera)
            masks[i] = np.isin(seg, part)
            poses[i] = state.link_pose(*self._layout().tracked)
        twin.set_poses(self._world().link_poses())
        info = {"expert": "scripted part motion", "expert_success": bool(judges.success(state, self.params))}
        self.last_oracle_info = {**info, "camera": camera, "total_s": time.perf_counter() - t0}
        return RGBDVideo(rgb=rgb, depth=depth, intrinsics=self.intrinsics(camera),
                         world_from_camera=twin.world_from_camera(camera), masks=masks, source="oracle-rollout",
                         oracle=True, part_poses=poses, info=info)

    # --- life cycle
    def close(self) -> None:
        """Release the physics world and the render twin's GL context (idempotent; a closed scene raises
        :class:`~partflow.errors.SceneClosedError` when used)."""
        if self._closed:
            return
        self._closed = True
        _LIVE_SCENES.discard(self)
        try:
            self._release()
        finally:
            self._close_twin()

    def _release(self) -> None:
        """Drop the episode's world and driver (the twin is kept: the next layout may reuse it)."""
        world, self.world, self._driver = self.world, None, None
        if world is not None:
            world.close()

    def _close_twin(self) -> None:
        """Free the GL contexts: the render twin's and the SAPIEN view's (a new twin means new objects anyway)."""
        twin, self._twin = self._twin, None
        view, self._view = self._view, None
        for context in (twin, view):
            if context is not None:
                context.close()

    def _check_open(self) -> None:
        if self._closed:
            raise SceneClosedError(f"the tabletop {self.task_name} scene was closed; make a new one with make_scene()")

    def _world(self) -> PhysicsWorld:
        self._check_open()
        if self.world is None:
            raise ConfigError("the tabletop scene is not built yet: call reset(seed) first")
        return self.world

    def _layout(self) -> Layout:
        self._world()
        return self.layout

    def _render_twin(self) -> RenderTwin:
        self._world()
        return self._twin

    def _camera(self, camera: str) -> Any:
        try:
            return CAMERAS[camera]
        except (KeyError, TypeError):
            raise InputError(f"unknown camera {camera!r}; tabletop scenes render {', '.join(CAMERAS)}") from None

    def __repr__(self) -> str:
        seed = None if self.layout is None else self.layout.seed
        return f"TabletopScene({self.task_name!r}, {self.params.simulator}, seed={seed})"


def robot_support(params: TabletopParams) -> Support:
    """How a robot meets scenes of ``params``: inserted into the configured simulator."""
    from partflow.robots import Simulator

    return Support(Simulator(params.simulator), Meeting.INSERT)
