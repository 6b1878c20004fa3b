"""A layout in PyBullet: a DIRECT client that is the :class:`~partflow.robots.PyBulletHost` an inserted robot lives in.

PyBullet facts this follows (../shared/notes/dependencies.md): inertia from the URDF, default joint motors off, and base
poses that PyBullet reports at the centre of mass (converted to link frames here)."""

from __future__ import annotations

import numpy as np
import pybullet as pb

from partflow.errors import SceneClosedError
from partflow.robots import PyBulletHost
from partflow_tabletop.cameras import CameraSpec
from partflow_tabletop.layout import Layout
from partflow_tabletop.objects import quat_matrix, quat_wxyz, write_urdf
from partflow_tabletop.state import PhysicsWorld

FRICTION = 1.0
"""Sliding friction of every object, as MuJoCo's default for the geoms it imports from the URDF (PyBullet's own
default is 0.5): a grip holds the same in both."""


def _xyzw(r: np.ndarray) -> list[float]:
    w, x, y, z = quat_wxyz(r)
    return [x, y, z, w]


def _matrix(pos: tuple[float, ...], xyzw: tuple[float, ...]) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = quat_matrix(np.array([xyzw[3], xyzw[0], xyzw[1], xyzw[2]]))
    out[:3, 3] = pos
    return out


class PyBulletWorld(PyBulletHost, PhysicsWorld):
    """One episode's objects in a fresh DIRECT client; :meth:`step` is one control step of ``physics_steps``."""

    def __init__(self, layout: Layout, *, timestep: float, physics_steps: int, max_steps: int,
                 cameras: dict[str, CameraSpec], size: tuple[int, int]) -> None:
        self.layout = layout
        self._timestep, self._physics_steps, self.max_steps = timestep, physics_steps, max_steps
        self._cameras, self._size = cameras, size
        self.steps_taken = 0
        self._client: int | None = pb.connect(pb.DIRECT)
        c = self._client
        pb.setGravity(0, 0, -9.81, physicsClientId=c)
        pb.setTimeStep(timestep, physicsClientId=c)
        plane = pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=c)
        self.floor = pb.createMultiBody(0, plane, physicsClientId=c)
        self.bodies: dict[str, int] = {}
        self._links: dict[str, dict[str, int]] = {}
        self._joints: dict[str, dict[str, int]] = {}
        self._inertial: dict[str, np.ndarray] = {}
        for placed in layout.objects:
            m = placed.model
            body = pb.loadURDF(str(write_urdf(m)), list(placed.pose[:3, 3]), _xyzw(placed.pose[:3, :3]),
                               useFixedBase=m.fixed, flags=pb.URDF_USE_INERTIA_FROM_FILE, physicsClientId=c)
            self.bodies[m.name] = body
            self._links[m.name] = {m.links[0].name: -1}
            self._joints[m.name] = {}
            for j in range(pb.getNumJoints(body, physicsClientId=c)):
                info = pb.getJointInfo(body, j, physicsClientId=c)
                self._joints[m.name][info[1].decode()] = j
                self._links[m.name][info[12].decode()] = j
                pb.setJointMotorControl2(body, j, pb.VELOCITY_CONTROL, force=0, physicsClientId=c)
            for link in self._links[m.name].values():
                pb.changeDynamics(body, link, lateralFriction=FRICTION, physicsClientId=c)
            dyn = pb.getDynamicsInfo(body, -1, physicsClientId=c)
            self._inertial[m.name] = _matrix(dyn[3], dyn[4])

    # --- PyBulletHost
    @property
    def client(self) -> int:
        if self._client is None:
            raise SceneClosedError("this tabletop PyBullet world was closed")
        return self._client

    @property
    def physics_steps(self) -> int:
        return self._physics_steps

    @property
    def control_dt(self) -> float:
        return self._timestep * self._physics_steps

    def step(self) -> None:
        self.count_step()
        c = self.client
        for _ in range(self._physics_steps):
            pb.stepSimulation(physicsClientId=c)

    # --- ObjectState / PhysicsWorld
    def link_pose(self, obj: str, link: str) -> np.ndarray:
        body, index = self.bodies[obj], self._links[obj][link]
        if index < 0:
            pos, orn = pb.getBasePositionAndOrientation(body, physicsClientId=self.client)
            return _matrix(pos, orn) @ np.linalg.inv(self._inertial[obj])
        state = pb.getLinkState(body, index, computeForwardKinematics=True, physicsClientId=self.client)
        return _matrix(state[4], state[5])

    def joint_position(self, obj: str, joint: str) -> float:
        return float(pb.getJointState(self.bodies[obj], self._joints[obj][joint], physicsClientId=self.client)[0])

    def set_root_pose(self, obj: str, pose: np.ndarray) -> None:
        com = np.asarray(pose, float) @ self._inertial[obj]
        body = self.bodies[obj]
        pb.resetBasePositionAndOrientation(body, list(com[:3, 3]), _xyzw(com[:3, :3]), physicsClientId=self.client)
        pb.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0], physicsClientId=self.client)

    def set_joint_position(self, obj: str, joint: str, value: float) -> None:
        pb.resetJointState(self.bodies[obj], self._joints[obj][joint], float(value), 0.0, physicsClientId=self.client)

    def advance(self, seconds: float) -> None:
        c = self.client
        for _ in range(int(round(seconds / self._timestep))):
            pb.stepSimulation(physicsClientId=c)

    def render_view(self, camera: str) -> np.ndarray:
        cam = self._cameras[camera]
        w, h = self._size
        view = pb.computeViewMatrix(cam.eye, cam.target, [0, 0, 1])
        proj = list(pb.computeProjectionMatrixFOV(cam.fovy, w / h, 0.05, 10.0))
        proj[8] += 1.0 / w  # TinyRenderer is half a pixel off (notes)
        proj[9] += 1.0 / h
        img = pb.getCameraImage(w, h, view, proj, renderer=pb.ER_TINY_RENDERER, physicsClientId=self.client)
        return np.asarray(img[2], dtype=np.uint8).reshape(h, w, 4)[..., :3].copy()

    def close(self) -> None:
        client, self._client = self._client, None
        if client is not None:
            pb.disconnect(physicsClientId=client)
