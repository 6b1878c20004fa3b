"""The tabletop's fixed cameras: where they stand, what they look at, and their OpenCV-axes pose (no simulator here)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from partflow_tabletop.layout import TABLE_TOP


@dataclass(frozen=True)
class CameraSpec:
    """A camera at ``eye`` looking at ``target`` (world z up), vertical field of view ``fovy`` degrees."""

    name: str
    eye: tuple[float, float, float]
    target: tuple[float, float, float]
    fovy: float = 50.0

    def world_from_camera(self) -> np.ndarray:
        """4x4 pose in OpenCV axes (+x right, +y down, +z forward)."""
        eye, target = np.asarray(self.eye, float), np.asarray(self.target, float)
        z = target - eye
        z /= np.linalg.norm(z)
        x = np.cross(z, [0.0, 0.0, 1.0])
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        out = np.eye(4)
        out[:3, :3] = np.stack([x, y, z], axis=1)
        out[:3, 3] = eye
        return out


CAMERAS: dict[str, CameraSpec] = {
    "front": CameraSpec("front", (-0.02, 0.32, TABLE_TOP + 0.68), (0.55, 0.0, TABLE_TOP + 0.10)),
    "side": CameraSpec("side", (0.02, -0.62, TABLE_TOP + 0.56), (0.55, 0.0, TABLE_TOP + 0.11)),
    "overhead": CameraSpec("overhead", (0.20, 0.0, TABLE_TOP + 0.95), (0.53, 0.0, TABLE_TOP)),
}
"""Every camera a tabletop scene renders; ``front`` and ``side`` are the defaults."""

DEFAULT_CAMERAS = ("front", "side")
