"""A layout in MuJoCo: the :class:`~partflow.robots.MuJoCoHost` an inserted robot lives in.

While the scene is built, :attr:`MuJoCoWorld.spec` is the world spec (each object's URDF attached under the prefix
``<object>/``; an embodiment attaches its robot too); :meth:`MuJoCoWorld.finish_build` compiles the model and data. MuJoCo
facts this follows (notes): ``compiler.degree = False`` on the world spec, free joints for loose objects, MULTICCD."""

from __future__ import annotations

import contextlib
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from partflow.errors import ConfigError, SceneClosedError  # noqa: E402
from partflow.robots import MuJoCoHost  # noqa: E402
from partflow_tabletop.cameras import CameraSpec  # noqa: E402
from partflow_tabletop.layout import Layout  # noqa: E402
from partflow_tabletop.objects import quat_wxyz, write_urdf  # noqa: E402
from partflow_tabletop.state import PhysicsWorld  # noqa: E402
from partflow_tabletop.twin import add_camera, add_floor_and_light  # noqa: E402

PREFIX = "{}/"
"""Name prefix of an object's bodies, joints and geoms in the world (``cabinet/drawer``)."""


class MuJoCoWorld(MuJoCoHost, PhysicsWorld):
    """One episode's objects in a MuJoCo world spec, then its compiled model; :meth:`step` is one control step."""

    def __init__(self, layout: Layout, *, timestep: float, physics_steps: int, max_steps: int,
                 cameras: dict[str, CameraSpec], size: tuple[int, int]) -> None:
        self.layout = layout
        self._timestep, self._physics_steps, self.max_steps = timestep, physics_steps, max_steps
        self._size = size
        self.steps_taken = 0
        spec = mujoco.MjSpec()
        spec.compiler.degree = False
        spec.option.timestep = timestep
        spec.option.enableflags |= int(mujoco.mjtEnableBit.mjENBL_MULTICCD)
        # elliptic friction cones with a high impedance ratio: MuJoCo's advice for grasping (with the default
        # pyramidal cones a part held between two fingers creeps out of them under its own weight)
        spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
        spec.option.impratio = 10.0
        spec.visual.global_.offwidth = max(640, size[0])
        spec.visual.global_.offheight = max(480, size[1])
        spec.visual.quality.offsamples = 0
        add_floor_and_light(spec.worldbody)
        for cam in cameras.values():
            add_camera(spec.worldbody, cam)
        self._children = []
        for placed in layout.objects:
            child = mujoco.MjSpec.from_file(str(write_urdf(placed.model)))
            frame = spec.worldbody.add_frame(pos=list(placed.pose[:3, 3]), quat=list(quat_wxyz(placed.pose[:3, :3])))
            body = frame.attach_body(child.worldbody.first_body(), PREFIX.format(placed.model.name), "")
            if not placed.model.fixed:
                body.add_freejoint()
            self._children.append(child)
        self._spec: mujoco.MjSpec | None = spec
        self._model: mujoco.MjModel | None = None
        self._data: mujoco.MjData | None = None
        self._renderer: mujoco.Renderer | None = None
        self._closed = False

    def finish_build(self) -> None:
        """Compile the world (after every robot was attached to :attr:`spec`)."""
        self._model = self.spec.compile()
        self._data = mujoco.MjData(self._model)
        mujoco.mj_forward(self._model, self._data)

    # --- MuJoCoHost
    @property
    def spec(self) -> mujoco.MjSpec:
        self._check_open()
        return self._spec

    @property
    def model(self) -> mujoco.MjModel:
        self._check_open()
        if self._model is None:
            raise ConfigError("the tabletop MuJoCo world is still being built: its model exists after finish_build()")
        return self._model

    @property
    def data(self) -> mujoco.MjData:
        self.model  # noqa: B018  (raises while building)
        return self._data

    @property
    def control_dt(self) -> float:
        return self._timestep * self._physics_steps

    def step(self) -> None:
        self.count_step()
        mujoco.mj_step(self.model, self.data, nstep=self._physics_steps)

    # --- ObjectState / PhysicsWorld
    def link_pose(self, obj: str, link: str) -> np.ndarray:
        b = self.model.body(PREFIX.format(obj) + link).id
        out = np.eye(4)
        out[:3, :3] = self.data.xmat[b].reshape(3, 3)
        out[:3, 3] = self.data.xpos[b]
        return out

    def _qpos_adr(self, obj: str, joint: str) -> int:
        return int(self.model.jnt_qposadr[self.model.joint(PREFIX.format(obj) + joint).id])

    def joint_position(self, obj: str, joint: str) -> float:
        return float(self.data.qpos[self._qpos_adr(obj, joint)])

    def set_root_pose(self, obj: str, pose: np.ndarray) -> None:
        body = self.model.body(PREFIX.format(obj) + self.layout.placed(obj).model.links[0].name)
        jnt = int(self.model.body_jntadr[body.id])
        adr, dof = int(self.model.jnt_qposadr[jnt]), int(self.model.jnt_dofadr[jnt])
        self.data.qpos[adr:adr + 3] = pose[:3, 3]
        self.data.qpos[adr + 3:adr + 7] = quat_wxyz(pose[:3, :3])
        self.data.qvel[dof:dof + 6] = 0.0
        mujoco.mj_forward(self.model, self.data)

    def set_joint_position(self, obj: str, joint: str, value: float) -> None:
        jid = self.model.joint(PREFIX.format(obj) + joint).id
        self.data.qpos[self.model.jnt_qposadr[jid]] = value
        self.data.qvel[self.model.jnt_dofadr[jid]] = 0.0
        mujoco.mj_forward(self.model, self.data)

    def advance(self, seconds: float) -> None:
        mujoco.mj_step(self.model, self.data, nstep=int(round(seconds / self._timestep)))

    def render_view(self, camera: str) -> np.ndarray:
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, height=self._size[1], width=self._size[0])
            self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
            self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        self._renderer.update_scene(self.data, camera=camera)
        return self._renderer.render().copy()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        renderer, self._renderer = self._renderer, None
        if renderer is not None:
            with contextlib.suppress(Exception):
                renderer.close()
            renderer._gl_context = None
            renderer._mjr_context = None
        self._spec = self._model = self._data = None
        self._children = []

    def _check_open(self) -> None:
        if self._closed:
            raise SceneClosedError("this tabletop MuJoCo world was closed")
