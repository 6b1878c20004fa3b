"""The kitchen Franka's arm as a serial chain read from its compiled MuJoCo model, for batched IK: forward kinematics
and Jacobians of joint vectors on an arm-only MuJoCo model (a multi-start solve runs all its starts together).

Each arm link hangs from the previous one at a fixed pose (``body_pos``, ``body_quat``) and turns about its own z
axis through the origin (checked when the chain is read). The poses are in the base frame (``panda0_link0``)."""

from __future__ import annotations

import mujoco
import numpy as np

from partflow.errors import ConfigError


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
    """Seven hinge links from the base body to the wrist, then a fixed wrist-to-flange pose: an arm-only MuJoCo model
    of them (eight bodies instead of the kitchen's hundreds), so that one pose's FK and Jacobian cost microseconds."""

    def __init__(self, m: mujoco.MjModel, joints: np.ndarray, base: int, wrist_from_flange: np.ndarray) -> None:
        bodies = m.jnt_bodyid[joints]
        parents = np.concatenate([[base], bodies[:-1]])
        if np.any(m.body_parentid[bodies] != parents):
            raise ConfigError("the kitchen Franka's arm joints are not one chain from its base")
        if np.any(np.abs(m.jnt_pos[joints]) > 1e-12) or np.any(np.abs(m.jnt_axis[joints] - [0, 0, 1]) > 1e-12):
            raise ConfigError("the kitchen Franka's arm joints do not turn about their bodies' z axes")
        self.model = _arm_model(m, bodies, np.asarray(wrist_from_flange, dtype=np.float64))
        self.data = mujoco.MjData(self.model)
        self._jacp, self._jacr = np.zeros((3, 7)), np.zeros((3, 7))

    def forward(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For joints (N, 7): the flange poses (N, 4, 4) and their Jacobians (N, 6, 7; linear over angular), in the
        base frame."""
        n = len(q)
        flange, jac = np.tile(np.eye(4), (n, 1, 1)), np.empty((n, 6, 7))
        m, d = self.model, self.data
        for k in range(n):
            d.qpos[:] = q[k]
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)  # the joint axes in the com frame that mj_jacSite reads
            flange[k, :3, :3] = d.site_xmat[0].reshape(3, 3)
            flange[k, :3, 3] = d.site_xpos[0]
            mujoco.mj_jacSite(m, d, self._jacp, self._jacr, 0)
            jac[k, :3], jac[k, 3:] = self._jacp, self._jacr
        return flange, jac


def _arm_model(m: mujoco.MjModel, bodies: np.ndarray, wrist_from_flange: np.ndarray) -> mujoco.MjModel:
    """The chain of ``bodies`` (each on a z hinge, at its pose in the parent) with a site at the flange, in the
    frame of the first body's parent (the robot's base)."""
    spec = mujoco.MjSpec()
    parent = spec.worldbody
    for body in bodies:
        parent = parent.add_body(pos=m.body_pos[body], quat=m.body_quat[body], mass=1.0, inertia=[1e-3] * 3)
        parent.add_joint(type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0.0, 0.0, 1.0], range=[-10.0, 10.0])
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, wrist_from_flange[:3, :3].flatten())
    parent.add_site(pos=wrist_from_flange[:3, 3], quat=quat)
    return spec.compile()
