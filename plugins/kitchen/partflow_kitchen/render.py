"""Fast robot-less perception renders of the kitchen: RGB, metric depth and geom-id segmentation.

``mujoco.Renderer`` with shadows and reflections off and multisampling off renders 320x240 in ~25-35 ms on CPU,
against ~1.1 s for gymnasium's ``env.render``. Depth is metric z-depth; background and far pixels are 0; the
segmentation holds geom ids (int32), -1 for background.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import weakref

import mujoco
import numpy as np

from partflow.errors import PluginError
from partflow_kitchen.model import HIDDEN_GROUP, VISUAL_GROUPS

_GEOM = int(mujoco.mjtObj.mjOBJ_GEOM)
_LIVE: weakref.WeakSet[KitchenRenderer] = weakref.WeakSet()
_ATEXIT_REGISTERED = False


def _close_live() -> None:
    """Close the renderers still open at exit, before MuJoCo's EGL display is terminated (its atexit runs later)."""
    for renderer in list(_LIVE):
        with contextlib.suppress(Exception):  # best effort at interpreter exit
            renderer.close()


class KitchenRenderer:
    """One offscreen renderer of a compiled kitchen model (a GL context: close it)."""

    def __init__(self, model: mujoco.MjModel, width: int, height: int, max_depth: float) -> None:
        global _ATEXIT_REGISTERED
        try:
            self._renderer: mujoco.Renderer | None = mujoco.Renderer(model, height=height, width=width)
        except mujoco.FatalError as exc:
            raise PluginError(f"MuJoCo could not create an offscreen OpenGL context ({exc}); set MUJOCO_GL=egl before "
                              f"mujoco is first imported (now {os.environ.get('MUJOCO_GL')!r})") from exc
        _LIVE.add(self)
        if not _ATEXIT_REGISTERED:  # after the first GL context exists, so it runs before mujoco's eglTerminate
            atexit.register(_close_live)
            _ATEXIT_REGISTERED = True
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        self.max_depth = float(max_depth)
        self._perception = mujoco.MjvOption()
        self._perception.geomgroup[:] = 0
        self._perception.geomgroup[list(VISUAL_GROUPS)] = 1
        self._perception.sitegroup[:] = 0
        self._view = mujoco.MjvOption()
        self._view.geomgroup[:] = self._perception.geomgroup
        self._view.geomgroup[HIDDEN_GROUP] = 1
        self._view.sitegroup[:] = 0

    def perceive(self, data: mujoco.MjData, camera: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Robot-less RGB (uint8), depth (float32 metres, 0 = none) and geom ids (int32, -1 = background)."""
        r = self._live()
        r.update_scene(data, camera=camera, scene_option=self._perception)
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
        depth[(ids < 0) | ~np.isfinite(depth) | (depth > self.max_depth)] = 0.0
        return rgb, depth, ids

    def view(self, data: mujoco.MjData, camera: int) -> np.ndarray:
        """An RGB picture for people, robot shown."""
        r = self._live()
        r.update_scene(data, camera=camera, scene_option=self._view)
        return r.render()

    def close(self) -> None:
        """Free the GL and MuJoCo render contexts now (idempotent)."""
        renderer, self._renderer = self._renderer, None
        _LIVE.discard(self)
        if renderer is None:
            return
        try:
            renderer.close()
        finally:
            # never let mujoco.Renderer.__del__ retry a failed free later: it would print EGL errors at exit
            renderer._gl_context = None
            renderer._mjr_context = None

    def _live(self) -> mujoco.Renderer:
        if self._renderer is None:
            raise PluginError("the kitchen renderer was closed")
        return self._renderer
