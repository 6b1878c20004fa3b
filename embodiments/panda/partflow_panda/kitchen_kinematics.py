"""IK of the kitchen's own Franka: damped least squares on a private copy of the kitchen's MuJoCo model.

The copy holds the model the kitchen scene compiled; its own ``MjData`` is touched by nothing else, so an answer
depends only on the call's arguments (and the parameters). Poses are in the robot's base frame (``panda0_link0``,
which the kitchen never moves). Multi-start like :class:`~partflow_panda.kinematics.PandaKinematics`: the caller's
start, fixed rest poses, then seeded random starts; every answer is checked by FK, and an unreached pose is an
:class:`~partflow.errors.UnreachableError` with the best residual.
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np

from partflow.errors import ConfigError, InputError, UnreachableError
from partflow_panda import kitchen_model as km
from partflow_panda.kinematics import REST_POSES as PANDA_REST_POSES
from partflow_panda.kinematics import ROTATION_WEIGHT, check_joints, pose_error
from partflow_panda.params import PandaParams

URDF_JOINT_OFFSET = np.array([0.0, 0.0, 0.0, 0.0, 0.0, -np.pi / 2, -np.pi / 4])
"""Kitchen joints = URDF joints + this (measured: FK of the two models then agrees to 0.07 deg, the kitchen MJCF's
``euler='1.57 ...'`` rounding; positions to 1e-6 m). Its joint 6 range -1.657..2.113 is the URDF's -0.087..3.684."""
REST_POSES = (km.HOME, *(tuple(np.add(q, URDF_JOINT_OFFSET)) for q in PANDA_REST_POSES))
"""Fixed starts: the kitchen's keyframe arm, then the Panda's own rest poses in the kitchen's joint convention."""
DLS_ITERATIONS = 100
DLS_DAMPING = 0.05
"""Damping (lambda) of the least-squares step: small enough to converge in tens of iterations, large enough that
a start near a singularity does not throw the joints across their range."""
MAX_STEP_RAD = 0.3
"""The largest joint change of one iteration (the linearisation holds only nearby)."""
REFINE_FRACTION = 0.05
STALL_ITERATIONS = 15
"""A start whose best residual has not improved by 1 % in this many iterations is given up (a joint limit or a
local minimum holds it)."""


EXTRA_RANDOM_STARTS = 8
"""Random starts beyond the Panda's ``ik_random_starts``: the kitchen's joint 6 range (-1.66..2.11, against the
URDF's -0.02..3.75 with another zero) makes fixed starts reach fewer wrist pitches, so more of them are drawn."""


def rotation_error(rotation: np.ndarray) -> np.ndarray:
    """The rotation vector of a 3x3 rotation (its log map), without scipy's per-call overhead (the IK loop's own)."""
    skew = np.array([rotation[2, 1] - rotation[1, 2], rotation[0, 2] - rotation[2, 0], rotation[1, 0] - rotation[0, 1]])
    angle = float(np.arccos(np.clip((np.trace(rotation) - 1) / 2, -1.0, 1.0)))
    sine = np.sin(angle)
    if sine > 1e-6:
        return skew * (angle / (2 * sine))
    if angle < 1.0:  # near identity: the skew part is twice the rotation vector
        return skew / 2
    # near a half turn: the axis is the column of R + I with the largest norm
    columns = rotation + np.eye(3)
    axis = columns[:, int(np.argmax(np.linalg.norm(columns, axis=0)))]
    return angle * axis / np.linalg.norm(axis)


def named_ids(m: mujoco.MjModel, kind: mujoco.mjtObj, names: tuple[str, ...]) -> np.ndarray:
    """The ids of named kitchen objects, or a ConfigError naming the missing ones."""
    ids = [mujoco.mj_name2id(m, kind, name) for name in names]
    missing = [n for n, i in zip(names, ids, strict=True) if i < 0]
    if missing:
        raise ConfigError(f"the MuJoCo model holds no {missing}: it is not Franka Kitchen's robot "
                          f"(expected gymnasium-robotics 1.4.2's kitchen_env_model.xml)")
    return np.array(ids)


class KitchenKinematics:
    """FK and IK of the flange over the kitchen Franka's seven arm joints, in its base frame."""

    def __init__(self, kitchen_model: mujoco.MjModel, params: PandaParams) -> None:
        self.params = params
        self.model = copy.copy(kitchen_model)  # private: the scene's model may be changed (hidden geoms) later
        self.data = mujoco.MjData(self.model)
        m = self.model
        joints = named_ids(m, mujoco.mjtObj.mjOBJ_JOINT, km.ARM_JOINTS)
        self.qpos_adr = m.jnt_qposadr[joints]
        self.lower, self.upper = m.jnt_range[joints, 0].copy(), m.jnt_range[joints, 1].copy()
        self._wrist = int(named_ids(m, mujoco.mjtObj.mjOBJ_BODY, (km.WRIST_BODY,))[0])
        finger = int(named_ids(m, mujoco.mjtObj.mjOBJ_BODY, km.FINGER_BODIES[:1])[0])
        self.wrist_from_flange = km.wrist_from_flange(m.body_pos[finger], m.body_quat[finger])
        base = int(named_ids(m, mujoco.mjtObj.mjOBJ_BODY, (km.BASE_BODY,))[0])
        mujoco.mj_kinematics(m, self.data)
        self.base_pose = np.eye(4)
        self.base_pose[:3, :3] = self.data.xmat[base].reshape(3, 3)
        self.base_pose[:3, 3] = self.data.xpos[base]
        self._base_inv = np.linalg.inv(self.base_pose)
        self._joints = joints

    def forward(self, joints: np.ndarray) -> np.ndarray:
        """The flange's 4x4 pose in the base frame for arm ``joints``."""
        return self._forward(check_joints(joints))

    def _forward(self, q: np.ndarray) -> np.ndarray:
        self.data.qpos[self.qpos_adr] = q
        mujoco.mj_kinematics(self.model, self.data)
        wrist = np.eye(4)
        wrist[:3, :3] = self.data.xmat[self._wrist].reshape(3, 3)
        wrist[:3, 3] = self.data.xpos[self._wrist]
        return self._base_inv @ wrist @ self.wrist_from_flange

    def _jacobian(self, flange: np.ndarray) -> np.ndarray:
        """The 6x7 base-frame Jacobian (linear, angular) of the flange at the last :meth:`_forward`'s joints: each
        hinge's world axis and anchor (from ``mj_kinematics``; cheaper than ``mj_comPos`` + ``mj_jac`` on the
        whole kitchen)."""
        rot = self._base_inv[:3, :3]
        axes = self.data.xaxis[self._joints] @ rot.T
        anchors = self.data.xanchor[self._joints] @ rot.T + self._base_inv[:3, 3]
        return np.vstack([np.cross(axes, flange[:3, 3] - anchors).T, axes.T])

    def _from(self, target: np.ndarray, start: np.ndarray) -> tuple[np.ndarray, float, float]:
        """Damped least squares from ``start`` (clipped to the limits each iteration); the best joints seen and
        their residual (m, deg)."""
        tol_m, tol_deg = self.params.ik_tolerance_m, self.params.ik_tolerance_deg
        q = np.clip(start, self.lower, self.upper)
        best, best_cost, since = (q, np.inf, np.inf), np.inf, 0
        for _ in range(DLS_ITERATIONS):
            flange = self._forward(q)
            dp, dr = pose_error(flange, target)
            cost = dp + np.deg2rad(dr) * ROTATION_WEIGHT
            if cost < best_cost:
                best, since = (q.copy(), dp, dr), 0 if cost < 0.99 * best_cost else since + 1
                best_cost = cost
            else:
                since += 1
            if (dp <= REFINE_FRACTION * tol_m and dr <= REFINE_FRACTION * tol_deg) or since >= STALL_ITERATIONS:
                break
            error = np.concatenate([target[:3, 3] - flange[:3, 3], rotation_error(target[:3, :3] @ flange[:3, :3].T)])
            jac = self._jacobian(flange)
            step = jac.T @ np.linalg.solve(jac @ jac.T + DLS_DAMPING**2 * np.eye(6), error)
            step *= min(1.0, MAX_STEP_RAD / max(float(np.max(np.abs(step))), 1e-12))
            q = np.clip(q + step, self.lower, self.upper)
        return best

    def _starts(self) -> list[np.ndarray]:
        starts = [np.clip(np.asarray(q), self.lower, self.upper) for q in REST_POSES]
        rng = np.random.default_rng(self.params.ik_seed)  # the same random starts on every call
        count = self.params.ik_random_starts + EXTRA_RANDOM_STARTS
        return starts + [rng.uniform(self.lower, self.upper) for _ in range(count)]

    def solve(self, target: np.ndarray, initial: np.ndarray | None = None) -> np.ndarray:
        """Arm joints putting the flange at ``target`` (base frame): from ``initial``, its answer when it gets
        there; else, of the rest poses' and random starts' answers that get there, the one furthest from the joint
        limits. :class:`UnreachableError` with the best residual when none does."""
        target = _check_target(target)
        if initial is not None:
            q, dp, dr = self._from(target, check_joints(initial))
            if self._within(dp, dr):
                return q
        found, best, starts = [], (np.inf, np.inf, np.inf), self._starts()
        for start in starts:
            q, dp, dr = self._from(target, start)
            if self._within(dp, dr):
                found.append(q)
            best = min(best, (dp + np.deg2rad(dr) * ROTATION_WEIGHT, dp, dr))
        if found:
            return max(found, key=self.limit_margin)
        p = self.params
        raise UnreachableError(
            f"kitchen Franka IK: no joints put the flange at {np.round(target[:3, 3], 3).tolist()} m, approach "
            f"{np.round(target[:3, 2], 3).tolist()} (base frame): best of {len(starts) + (initial is not None)} "
            f"starts is {1000 * best[1]:.1f} mm / {best[2]:.2f} deg off (tolerance {1000 * p.ik_tolerance_m:.1f} mm "
            f"/ {p.ik_tolerance_deg} deg)")

    def track(self, target: np.ndarray, current: np.ndarray) -> np.ndarray:
        """Joints for a driver following a commanded pose from ``current``: the solver from there; when that falls
        short, the multi-start solution nearest ``current``; when none gets there, the nearest approach from
        ``current``. Never raises."""
        target = _check_target(target)
        q, dp, dr = self._from(target, check_joints(current))
        if self._within(dp, dr):
            return q
        solutions = [s for s, e_p, e_r in (self._from(target, start) for start in self._starts())
                     if self._within(e_p, e_r)]
        if not solutions:
            return q
        return min(solutions, key=lambda s: float(np.max(np.abs(s - current))))

    def limit_margin(self, q: np.ndarray) -> float:
        """The smallest distance of any joint from its limits, as a fraction of its range."""
        return float(np.min(np.minimum(q - self.lower, self.upper - q) / (self.upper - self.lower)))

    def _within(self, dp: float, dr: float) -> bool:
        return dp <= self.params.ik_tolerance_m and dr <= self.params.ik_tolerance_deg


def _check_target(target: np.ndarray) -> np.ndarray:
    target = np.asarray(target, dtype=np.float64)
    if target.shape != (4, 4) or not np.all(np.isfinite(target)):
        raise InputError(f"a kitchen Franka IK target must be a finite 4x4 pose, got shape {target.shape}")
    return target
