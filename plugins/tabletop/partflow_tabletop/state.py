"""Reading and writing object state, the same way in every simulator.

Judges and the render twin read only :class:`ObjectState`; each simulator's world implements it once
(:mod:`partflow_tabletop.pybullet_world`, :mod:`partflow_tabletop.mujoco_world`), and :class:`KinematicState` implements
it without any simulator (the oracle's scripted futures). Poses are URDF link frames in the world (never centres of
mass)."""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from partflow.errors import PlanningError
from partflow_tabletop.layout import Layout


class ObjectState(ABC):
    """Link poses and joint positions of a layout's objects."""

    layout: Layout

    @abstractmethod
    def link_pose(self, obj: str, link: str) -> np.ndarray:
        """World pose (4x4) of ``obj``'s ``link`` frame."""

    @abstractmethod
    def joint_position(self, obj: str, joint: str) -> float:
        """Position of ``obj``'s ``joint`` (metres or radians)."""

    def link_poses(self) -> dict[tuple[str, str], np.ndarray]:
        """Every object link's world pose, keyed (object, link)."""
        return {(p.model.name, k.name): self.link_pose(p.model.name, k.name)
                for p in self.layout.objects for k in p.model.links}


class PhysicsWorld(ObjectState):
    """A simulator running a layout: state writes and free stepping besides the reads."""

    steps_taken: int
    """Control steps taken (:meth:`~partflow.robots.Host.step` calls) since the world was built."""

    max_steps: int
    """The episode's cap on control steps."""

    def count_step(self) -> None:
        """Count one control step; past the episode's cap a named error (both worlds' ``step`` start here)."""
        if self.steps_taken >= self.max_steps:
            raise PlanningError(f"the episode is over: {self.steps_taken} of {self.max_steps} control steps taken; "
                                "reset() the scene before stepping again")
        self.steps_taken += 1

    def finish_build(self) -> None:
        """End the build phase, after every robot was inserted (MuJoCo compiles here; nothing by default)."""
        return None

    @abstractmethod
    def set_root_pose(self, obj: str, pose: np.ndarray) -> None:
        """Teleport a loose object (its root link frame) to ``pose``, at rest."""

    @abstractmethod
    def set_joint_position(self, obj: str, joint: str, value: float) -> None:
        """Set ``obj``'s ``joint`` to ``value``, at rest."""

    @abstractmethod
    def advance(self, seconds: float) -> None:
        """Run the physics for ``seconds`` without counting control steps (settling)."""

    @abstractmethod
    def render_view(self, camera: str) -> np.ndarray:
        """An RGB picture of everything, robot included (for people)."""

    @abstractmethod
    def close(self) -> None:
        """Release the simulator (idempotent)."""


class KinematicState(ObjectState):
    """Object state without a simulator: root poses and joint positions set by hand (scripted futures)."""

    def __init__(self, layout: Layout, roots: dict[str, np.ndarray], joints: dict[str, dict[str, float]]) -> None:
        self.layout = layout
        self.roots = {k: np.asarray(v, float).copy() for k, v in roots.items()}
        self.joints = {k: dict(v) for k, v in joints.items()}

    @classmethod
    def of(cls, state: ObjectState) -> KinematicState:
        """A copy of ``state`` (its root poses and every joint position)."""
        roots = {p.model.name: state.link_pose(p.model.name, p.model.links[0].name) for p in state.layout.objects}
        joints = {p.model.name: {j.name: state.joint_position(p.model.name, j.name) for j in p.model.joints}
                  for p in state.layout.objects}
        return cls(state.layout, roots, joints)

    def link_pose(self, obj: str, link: str) -> np.ndarray:
        model = self.layout.placed(obj).model
        return model.link_poses(self.roots[obj], self.joints.get(obj, {}))[link].copy()

    def joint_position(self, obj: str, joint: str) -> float:
        return float(self.joints.get(obj, {}).get(joint, 0.0))
