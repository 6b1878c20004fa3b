"""The kitchen suite: the paper's five Franka Kitchen tasks rendered robot-less, with the resident Franka to adopt.

Conventions (see also :mod:`partflow.types`):

* Perception is robot-less: the Franka's drawn geoms are moved to a hidden geom group, so they are absent from RGB,
  depth and segmentation (physics does not read groups). Sites are not drawn.
* ``depth`` is metric z-depth; background and pixels beyond ``max_depth`` are 0. ``segmentation`` holds geom ids.
* ``world_from_camera`` is OpenCV-style: ``[cam_xmat @ diag(1, -1, -1) | cam_xpos]``; intrinsics are square pixels,
  ``f = 0.5 * H / tan(fovy / 2)``, principal point at the image centre.
* A reset starts from the model's keyframe (parts closed, light and burners off) with the seven arm joints offset
  by a seeded uniform draw (``joint_perturbation``); the arm's position servos hold that pose.

This module imports MuJoCo; it is imported only when the suite is built.
"""

from __future__ import annotations

import difflib
import time
from typing import Any

import mujoco
import numpy as np

from partflow.errors import ConfigError, InputError, SceneClosedError
from partflow.interfaces import Embodiment, Scene, Suite
from partflow.robots import Meeting, RobotDriver, RobotSlot, Simulator, Support, check_support
from partflow.types import CameraIntrinsics, Observation, RGBDVideo
from partflow_kitchen import model as kitchen_model
from partflow_kitchen import oracle
from partflow_kitchen.host import KitchenHost
from partflow_kitchen.params import KNOWN_CAMERAS, KitchenParams
from partflow_kitchen.render import KitchenRenderer
from partflow_kitchen.tasks import SUCCESS_THRESHOLD, TASKS, TaskSpec

KITCHEN_FRANKA = Support(Simulator.MUJOCO, Meeting.ADOPT, "kitchen-franka")
"""How a robot meets a kitchen scene: it adopts the resident Franka, in MuJoCo."""

_FLIP_YZ = np.diag([1.0, -1.0, -1.0])


class KitchenSuite(Suite):
    """The paper's five Franka Kitchen tasks (:data:`partflow_kitchen.tasks.TASKS`); an embodiment adopts the
    resident Franka (:data:`KITCHEN_FRANKA`). Scenes work without an embodiment too (planning, oracles, record)."""

    offers = (KITCHEN_FRANKA,)

    def __init__(self, params: KitchenParams | None = None) -> None:
        super().__init__(params if params is not None else KitchenParams())

    @property
    def tasks(self) -> tuple[str, ...]:
        """sliding-door, turning-light-on, opening-door, turning-knob, opening-microwave."""
        return tuple(TASKS)

    def robot_support(self) -> Support:
        """Every kitchen scene holds its Franka: embodiments adopt it."""
        return KITCHEN_FRANKA

    def make_scene(self, task: str, embodiment: Embodiment | None = None) -> KitchenScene:
        """A scene of ``task``, reset with seed 0; with ``embodiment``, its driver of the Franka is
        :attr:`KitchenScene.driver` after every reset (one that cannot adopt it is an UnsupportedPairError)."""
        if embodiment is not None:
            check_support(embodiment.label, type(embodiment).supports, self.label, KITCHEN_FRANKA)
        if task not in TASKS:
            hint = difflib.get_close_matches(str(task), list(TASKS), n=1)
            extra = f" Did you mean '{hint[0]}'?" if hint else ""
            raise ConfigError(f"unknown kitchen task {task!r}; tasks of this suite: {', '.join(TASKS)}.{extra}")
        return KitchenScene(TASKS[task], self.params, embodiment)


class KitchenScene(Scene):
    """One kitchen episode: seeded reset, robot-less RGBD from the suite's cameras, success from the task joint.

    A driver gets the simulator through :attr:`host` (a :class:`~partflow_kitchen.host.KitchenHost`); a scene made
    with an embodiment holds that embodiment's :attr:`driver`, connected anew after every reset.
    """

    def __init__(self, spec: TaskSpec, params: KitchenParams, embodiment: Embodiment | None = None) -> None:
        self.spec = spec
        self.params = params
        self.task = spec.sentence
        self._closed = False
        self._seed: int | None = None
        self._embodiment = embodiment
        self._driver: RobotDriver | None = None
        model = kitchen_model.build_model(params.width, params.height)
        self._robot_geoms = kitchen_model.hide_robot(model)
        self._parts = kitchen_model.find_parts(model, spec)
        self._cam_ids = {name: model.camera(name).id for name in KNOWN_CAMERAS}
        self._arm_qpos = np.array([model.jnt_qposadr[model.joint(j).id] for j in kitchen_model.ARM_JOINTS])
        self._arm_range = np.array([model.jnt_range[model.joint(j).id] for j in kitchen_model.ARM_JOINTS])
        data = mujoco.MjData(model)
        self._host = KitchenHost(model, data, params.max_steps)
        self._scratch: mujoco.MjData | None = mujoco.MjData(model)  # kinematic replays for the oracle, never stepped
        self._renderer: KitchenRenderer | None = KitchenRenderer(model, params.width, params.height, params.max_depth)
        self.reset(0)

    # --- identity and simulator access
    @property
    def task_name(self) -> str:
        """The suite's task key (``sliding-door``)."""
        return self.spec.name

    @property
    def host(self) -> KitchenHost:
        """The kitchen as a MuJoCo host: what a driver of the Franka steps and reads."""
        self._check_open()
        return self._host

    @property
    def driver(self) -> RobotDriver:
        """The embodiment's driver of the resident Franka (scenes made with an embodiment), connected at each reset."""
        self._check_open()
        if self._driver is None:
            raise ConfigError(f"this {self.spec.name} scene was made without an embodiment, so it holds no driver: "
                              "make it with suite.make_scene(task, embodiment) to execute plans")
        return self._driver

    @property
    def model(self) -> mujoco.MjModel:
        """The MuJoCo model (the robot's drawn geoms are in the hidden group)."""
        return self.host.model

    @property
    def data(self) -> mujoco.MjData:
        """The live MuJoCo data of the episode."""
        return self.host.data

    @property
    def seed(self) -> int | None:
        """The seed of the last reset."""
        return self._seed

    @property
    def cameras(self) -> tuple[str, ...]:
        """The default cameras (the suite's ``cameras``)."""
        return tuple(self.params.cameras)

    @property
    def all_cameras(self) -> tuple[str, ...]:
        """Every camera the kitchen model defines, whichever are the defaults."""
        return tuple(self._cam_ids)

    @property
    def max_steps(self) -> int:
        """The episode cap in control steps."""
        return int(self.params.max_steps)

    @property
    def steps_taken(self) -> int:
        """Control steps taken in this episode."""
        return self.host.steps_taken

    # --- parts
    def part_ids(self) -> np.ndarray:
        """Geom ids (int32) of the task's handle: the ground-truth part mask of the segmenter."""
        return self._parts.part_geoms.copy()

    def tracked_ids(self) -> np.ndarray:
        """Visual geom ids of the moving body that carries the handle (the door, the knob, the switch)."""
        return self._parts.tracked_geoms.copy()

    def robot_geom_ids(self) -> np.ndarray:
        """Geom ids of the Franka's drawn geoms, hidden from every perception render."""
        return self._robot_geoms.copy()

    @property
    def tracked_body(self) -> str:
        """Name of the body whose pose is the oracle's ``part_poses``."""
        return self.spec.body

    def tracked_pose(self) -> np.ndarray:
        """World pose (4x4) of :attr:`tracked_body` now."""
        return oracle.body_pose(self.data, self._parts.body)

    def task_joint(self) -> float:
        """The task joint's value now (rad; m for the slide)."""
        return float(self.data.qpos[self._parts.qpos_adr])

    # --- episode
    def reset(self, seed: int) -> None:
        """Start the episode of ``seed``: the keyframe with the arm's joints offset by the seed's draw, held there by
        the servos. The same seed gives the same state, bit for bit."""
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise InputError(f"seed must be a non-negative integer, got {seed!r}")
        self._check_open()
        model, data = self._host.model, self._host.data
        mujoco.mj_resetDataKeyframe(model, data, 0)
        spread = self.params.joint_perturbation
        offset = np.random.default_rng(int(seed)).uniform(-spread, spread, size=len(self._arm_qpos))
        data.qpos[self._arm_qpos] = np.clip(data.qpos[self._arm_qpos] + offset, *self._arm_range.T)
        for actuator in range(model.nu):  # every actuator is a joint position servo: hold the reset pose
            data.ctrl[actuator] = data.qpos[model.jnt_qposadr[model.actuator_trnid[actuator, 0]]]
        mujoco.mj_forward(model, data)
        self._host.reset()
        self._seed = int(seed)
        if self._embodiment is not None:
            self._driver = self._embodiment.connect(self._host, RobotSlot(KITCHEN_FRANKA))
            self._driver.home()

    def success(self) -> bool:
        """Whether the task joint is within :data:`~partflow_kitchen.tasks.SUCCESS_THRESHOLD` of its goal."""
        return self._judge(self.task_joint())

    def _judge(self, value: float) -> bool:
        return abs(value - self.spec.goal) < SUCCESS_THRESHOLD

    # --- perception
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
        cid = self._camera_id(camera)
        rgb, depth, seg = self._render().perceive(self.data, cid)
        return Observation(rgb=rgb, depth=depth, intrinsics=self.intrinsics(camera),
                           world_from_camera=self.world_from_camera(camera), segmentation=seg, camera=camera)

    def render_view(self, camera: str) -> np.ndarray:
        """The scene as people see it from ``camera``, robot shown (films of an execution)."""
        return self._render().view(self.data, self._camera_id(camera))

    def oracle_future(self, camera: str, num_frames: int = 16, **options: Any) -> RGBDVideo:
        """ORACLE: the task joint driven from its value now to its goal (:mod:`partflow_kitchen.oracle`), rendered
        robot-less from ``camera``; ``masks`` are the handle per frame and ``part_poses`` the world pose of
        :attr:`tracked_body`. ``info`` says whether the judge calls the start and the end a success."""
        cid = self._camera_id(camera)
        n = oracle.check_options(num_frames, options)
        t0 = time.perf_counter()
        model, scratch, renderer = self.model, self._scratch, self._render()
        values = oracle.joint_values(self.task_joint(), self.spec.goal, n)
        h, w = self.params.height, self.params.width
        rgb, depth = np.empty((n + 1, h, w, 3), np.uint8), np.empty((n + 1, h, w), np.float32)
        masks, poses = np.empty((n + 1, h, w), bool), np.empty((n + 1, 4, 4))
        for i, value in enumerate(values):
            scratch.qpos[:] = self.data.qpos
            scratch.qpos[self._parts.qpos_adr] = value
            kitchen_model.apply_joint_couplings(model, scratch.qpos, self._parts.joint)
            scratch.qvel[:] = 0.0
            mujoco.mj_forward(model, scratch)
            rgb[i], depth[i], seg = renderer.perceive(scratch, cid)
            masks[i] = np.isin(seg, self._parts.part_geoms)
            poses[i] = oracle.body_pose(scratch, self._parts.body)
        info = {"expert": oracle.SOURCE, "camera": camera, "joint": self.spec.joint,
                "joint_values": [float(v) for v in values], "start_success": self._judge(float(values[0])),
                "expert_success": self._judge(float(values[-1])), "total_s": time.perf_counter() - t0}
        return RGBDVideo(rgb=rgb, depth=depth, intrinsics=self.intrinsics(camera),
                         world_from_camera=self.world_from_camera(camera), masks=masks, source=oracle.SOURCE,
                         oracle=True, part_poses=poses, info=info)

    # --- life cycle
    def close(self) -> None:
        """Release the renderer's GL context, the model and data and the driver (idempotent; a closed scene raises
        :class:`~partflow.errors.SceneClosedError` when used)."""
        if self._closed:
            return
        self._closed = True
        renderer, self._renderer = self._renderer, None
        self._scratch = None
        self._driver = None
        self._embodiment = None
        self._host.close()
        if renderer is not None:
            renderer.close()

    def __repr__(self) -> str:
        if self._closed:
            return f"KitchenScene({self.spec.name!r}, closed)"
        return f"KitchenScene({self.spec.name!r}, seed={self._seed}, steps={self.steps_taken}/{self.max_steps})"

    def _check_open(self) -> None:
        if self._closed:
            raise SceneClosedError(f"the kitchen {self.spec.name} scene was closed; make a new one with make_scene()")

    def _render(self) -> KitchenRenderer:
        self._check_open()
        assert self._renderer is not None
        return self._renderer

    def _camera_id(self, camera: str) -> int:
        self._check_open()
        try:
            return self._cam_ids[camera]
        except (KeyError, TypeError):
            raise InputError(f"unknown camera {camera!r}; kitchen scenes render {', '.join(self._cam_ids)}") from None
