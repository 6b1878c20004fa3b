"""The ``testscene`` suite: builds :class:`~partflow_testscene.scene.TestScene` episodes for its three tasks."""

from __future__ import annotations

import weakref

from partflow.errors import ConfigError
from partflow.interfaces import Embodiment, Suite
from partflow_testscene.motion import TASKS
from partflow_testscene.params import TestSceneParams
from partflow_testscene.scene import TestScene


class TestSceneSuite(Suite):
    """A MuJoCo test suite: a textured door/drawer/box front that swings (``hinge``), slides (``slide``) or rises
    while turning (``lift``) along a known motion, rendered in RGB-D with segmentation from two cameras."""

    __test__ = False  # not a pytest test class, despite its name

    def __init__(self, params: TestSceneParams | None = None) -> None:
        super().__init__(params if params is not None else TestSceneParams())
        self._scenes: list[weakref.ref[TestScene]] = []

    @property
    def tasks(self) -> tuple[str, ...]:
        """``("hinge", "slide", "lift")``."""
        return TASKS

    def make_scene(self, task: str, embodiment: Embodiment | None = None) -> TestScene:
        """A scene of ``task``, reset with ``params.seed``; close it (or use it as a context manager) when done.

        The scenes hold no robot (:meth:`robot_support` is None): an ``embodiment`` is not placed in them (it may still
        plan, its IK runs on its own model), and their :attr:`~partflow.interfaces.Scene.driver` is a ConfigError."""
        if task not in TASKS:
            raise ConfigError(f"unknown testscene task {task!r}; tasks are {', '.join(TASKS)}")
        scene = TestScene(task, self.params)
        self._scenes = [ref for ref in self._scenes if ref() is not None]
        self._scenes.append(weakref.ref(scene))
        return scene

    def close(self) -> None:
        """Free the renderers of every scene this suite made that is still alive."""
        for ref in self._scenes:
            scene = ref()
            if scene is not None:
                scene.close()
        self._scenes = []
