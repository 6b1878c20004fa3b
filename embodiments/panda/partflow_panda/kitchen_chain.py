"""The kitchen Franka's arm as a serial chain read from its compiled MuJoCo model, for batched IK: forward kinematics
and Jacobians of many joint vectors at once in numpy (a multi-start solve runs all its starts together).

Each arm link hangs from the previous one at a fixed pose (``body_pos``, ``body_quat``) and turns about its own z
axis through the origin (checked when the chain is read). The poses are in the base frame (``panda0_link0``)."""

from __future__ import annotations

import mujoco
import numpy as np

from partflow.errors import ConfigError
from partflow_panda.kitchen_model import quat_matrix


def rotation_errors(rotations: np.ndarray) -> np.ndarray:
    """Rotation vectors (N, 3) of rotations (N, 3, 3): their log maps, vectorised."""
    skew = np.stack([rotations[:, 2, 1] - rotations[:, 1, 2], rotations[:, 0, 2] - rotations[:, 2, 0],
                     rotations[:, 1, 0] - rotations[:, 0, 1]], axis=1)
    angle = np.arccos(np.clip((np.trace(rotations, axis1=1, axis2=2) - 1) / 2, -1.0, 1.0))
    sine = np.sin(angle)
    scale = np.where(sine > 1e-6, angle / (2 * np.maximum(sine, 1e-12)), 0.5)
    out = skew * scale[:, None]
    flip = (sine <= 1e-6) & (angle > 1.0)  # a half turn: the skew part vanishes, the axis is a column of R + I
    for k in np.flatnonzero(flip):
        columns = rotations[k] + np.eye(3)
        axis = columns[:, int(np.argmax(np.linalg.norm(columns, axis=0)))]
        out[k] = angle[k] * axis / np.linalg.norm(axis)
    return out


class SerialChain:
    """Seven hinge links from the base body to the wrist, then a fixed wrist-to-flange pose."""

    def __init__(self, m: mujoco.MjModel, joints: np.ndarray, base: int, wrist_from_flange: np.ndarray) -> None:
        bodies = m.jnt_bodyid[joints]
        parents = np.concatenate([[base], bodies[:-1]])
        if np.any(m.body_parentid[bodies] != parents):
            raise ConfigError("the kitchen Franka's arm joints are not one chain from its base")
        if np.any(np.abs(m.jnt_pos[joints]) > 1e-12) or np.any(np.abs(m.jnt_axis[joints] - [0, 0, 1]) > 1e-12):
            raise ConfigError("the kitchen Franka's arm joints do not turn about their bodies' z axes")
        self.fixed = np.tile(np.eye(4), (len(joints), 1, 1))
        for i, body in enumerate(bodies):
            self.fixed[i, :3, :3] = quat_matrix(m.body_quat[body])
            self.fixed[i, :3, 3] = m.body_pos[body]
        self.wrist_from_flange = np.asarray(wrist_from_flange, dtype=np.float64)

    def forward(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For joints (N, 7): the flange poses (N, 4, 4), and each hinge's axis and origin (N, 7, 3), base frame."""
        n = len(q)
        pose = np.tile(np.eye(4), (n, 1, 1))
        axes, origins = np.empty((n, 7, 3)), np.empty((n, 7, 3))
        c, s = np.cos(q), np.sin(q)
        for i in range(7):
            pose = pose @ self.fixed[i]
            turn = np.tile(np.eye(4), (n, 1, 1))
            turn[:, 0, 0], turn[:, 0, 1], turn[:, 1, 0], turn[:, 1, 1] = c[:, i], -s[:, i], s[:, i], c[:, i]
            axes[:, i], origins[:, i] = pose[:, :3, 2], pose[:, :3, 3]
            pose = pose @ turn
        return pose @ self.wrist_from_flange, axes, origins

    @staticmethod
    def jacobians(flange: np.ndarray, axes: np.ndarray, origins: np.ndarray) -> np.ndarray:
        """(N, 6, 7) Jacobians (linear over angular) of the flange origin."""
        linear = np.cross(axes, flange[:, None, :3, 3] - origins)
        return np.concatenate([linear.transpose(0, 2, 1), axes.transpose(0, 2, 1)], axis=1)
