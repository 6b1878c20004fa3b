"""IK of the kitchen's own Franka: damped least squares on the kitchen's MuJoCo model, all starts at once.

The arm is read from the model the kitchen scene compiled (:class:`~partflow_panda.kitchen_chain.SerialChain`, batched
numpy FK and Jacobians); a private copy of that model with its own ``MjData`` checks every answer by MuJoCo's FK.
Nothing else touches either, so an answer depends only on the call's arguments (and the parameters). Poses are in
the robot's base frame (``panda0_link0``, which the kitchen never moves). Multi-start like
:class:`~partflow_panda.kinematics.PandaKinematics`: the caller's start, fixed rest poses, then seeded random starts;
an unreached pose is an :class:`~partflow.errors.UnreachableError` with the best residual.
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np

from partflow.errors import ConfigError, InputError, UnreachableError
from partflow_panda import kitchen_model as km
from partflow_panda.kinematics import REST_POSES as PANDA_REST_POSES
from partflow_panda.kinematics import ROTATION_WEIGHT, check_joints, pose_error
from partflow_panda.kitchen_chain import SerialChain, rotation_errors
from partflow_panda.params import PandaParams

URDF_JOINT_OFFSET = np.array([0.0, 0.0, 0.0, 0.0, 0.0, -np.pi / 2, -np.pi / 4])
"""Kitchen joints = URDF joints + this (measured: FK of the two models then agrees to 0.07 deg, the kitchen MJCF's
``euler='1.57 ...'`` rounding; positions to 1e-6 m). Its joint 6 range -1.657..2.113 is the URDF's -0.087..3.684."""
REST_POSES = (km.HOME, *(tuple(np.add(q, URDF_JOINT_OFFSET)) for q in PANDA_REST_POSES))
"""Fixed starts: the kitchen's keyframe arm, then the Panda's own rest poses in the kitchen's joint convention."""
EXTRA_RANDOM_STARTS = 8
"""Random starts beyond the Panda's ``ik_random_starts``: the kitchen's joint 6 range (-1.66..2.11, against the
URDF's -0.02..3.75 with another zero) makes fixed starts reach fewer wrist pitches, so more of them are drawn."""
DLS_ITERATIONS = 100
DLS_DAMPING = 0.05
"""Damping (lambda) of the least-squares step: small enough to converge in tens of iterations, large enough that
a start near a singularity does not throw the joints across their range."""
MAX_STEP_RAD = 0.3
"""The largest joint change of one iteration (the linearisation holds only nearby)."""
MIN_LIMIT_MARGIN = 0.05
"""Fraction of a joint's range a cold answer keeps from each limit to count as roomy (see ``_preferred``)."""
HOPELESS_AFTER = 30
HOPELESS_COST_M = 0.05
"""A start still this far off (metres, rotation weighted in) after ``HOPELESS_AFTER`` iterations is given up:
converging starts are within millimetres by then (measured on the kitchen tasks' grasps), and unreachable poses are
most of a plan's IK time otherwise."""
REFINE_FRACTION = 0.05
STALL_ITERATIONS = 15
"""A start whose best residual has not improved by 1 % in this many iterations is given up (a joint limit or a
local minimum holds it)."""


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
        self.chain = SerialChain(m, joints, base, self.wrist_from_flange)

    def forward(self, joints: np.ndarray) -> np.ndarray:
        """The flange's 4x4 pose in the base frame for arm ``joints`` (MuJoCo's FK on the private copy)."""
        q = check_joints(joints)
        self.data.qpos[self.qpos_adr] = q
        mujoco.mj_kinematics(self.model, self.data)
        wrist = np.eye(4)
        wrist[:3, :3] = self.data.xmat[self._wrist].reshape(3, 3)
        wrist[:3, 3] = self.data.xpos[self._wrist]
        return self._base_inv @ wrist @ self.wrist_from_flange

    def _from(self, target: np.ndarray, starts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Damped least squares from each of ``starts`` (N, 7) together, clipped to the limits every iteration: the
        best joints each reached (N, 7) and their residuals (m, deg), the best checked by MuJoCo's FK."""
        tol_m, tol_deg = self.params.ik_tolerance_m, self.params.ik_tolerance_deg
        q = np.clip(starts, self.lower, self.upper)
        best_q, best_cost = q.copy(), np.full(len(q), np.inf)
        since, active = np.zeros(len(q), dtype=int), np.ones(len(q), dtype=bool)
        for iteration in range(DLS_ITERATIONS):
            rows = np.flatnonzero(active)
            flange, jacobians = self.chain.forward(q[rows])
            dp_vec = target[:3, 3] - flange[:, :3, 3]
            dr_vec = rotation_errors(target[:3, :3] @ flange[:, :3, :3].transpose(0, 2, 1))
            dp, dr = np.linalg.norm(dp_vec, axis=1), np.linalg.norm(dr_vec, axis=1)
            cost = dp + dr * ROTATION_WEIGHT
            better = cost < best_cost[rows]
            since[rows] = np.where(better & (cost < 0.99 * best_cost[rows]), 0, since[rows] + 1)
            best_q[rows[better]], best_cost[rows[better]] = q[rows[better]], cost[better]
            done = ((dp <= REFINE_FRACTION * tol_m) & (np.rad2deg(dr) <= REFINE_FRACTION * tol_deg)) | (
                since[rows] >= STALL_ITERATIONS)
            if iteration == HOPELESS_AFTER:  # far off by now: a start that converges has closed most of the gap
                done |= best_cost[rows] > HOPELESS_COST_M
            active[rows[done]] = False
            if not active.any():
                break
            keep = ~done
            jac = jacobians[keep]
            error = np.concatenate([dp_vec[keep], dr_vec[keep]], axis=1)
            step = self._limited_step(q[rows[keep]], jac, error)
            step *= np.minimum(1.0, MAX_STEP_RAD / np.maximum(np.abs(step).max(axis=1), 1e-12))[:, None]
            q[rows[keep]] = np.clip(q[rows[keep]] + step, self.lower, self.upper)
        residuals = np.array([pose_error(self.forward(b), target) for b in best_q])
        return best_q, residuals[:, 0], residuals[:, 1]

    def _limited_step(self, q: np.ndarray, jac: np.ndarray, error: np.ndarray) -> np.ndarray:
        """The damped least-squares step (N, 7) toward ``error``, with the joints held at a limit they would pass
        taken out of the solve: clipping them instead stalls the solver there, though the other six joints could
        still reach the pose (a warm start following the part's motion would fail to a cold restart's far branch)."""
        free = np.ones_like(q)
        for _ in range(2):  # a second pass: freeing joints can push others against theirs
            masked = jac * free[:, None, :]
            gram = masked @ masked.transpose(0, 2, 1) + DLS_DAMPING**2 * np.eye(6)
            step = np.einsum("nji,nj->ni", masked, np.linalg.solve(gram, error[..., None])[..., 0])
            blocked = ((q <= self.lower + 1e-9) & (step < 0)) | ((q >= self.upper - 1e-9) & (step > 0))
            if not (blocked & (free > 0)).any():
                break
            free = np.where(blocked, 0.0, free)
        return step * free

    def _starts(self) -> np.ndarray:
        starts = [np.clip(np.asarray(q), self.lower, self.upper) for q in REST_POSES]
        rng = np.random.default_rng(self.params.ik_seed)  # the same random starts on every call
        count = self.params.ik_random_starts + EXTRA_RANDOM_STARTS
        return np.array(starts + [rng.uniform(self.lower, self.upper) for _ in range(count)])

    def solve(self, target: np.ndarray, initial: np.ndarray | None = None) -> np.ndarray:
        """Arm joints putting the flange at ``target`` (base frame): from ``initial``, its answer when it gets
        there; else, of the rest poses' and random starts' answers that get there, the one furthest from the joint
        limits. :class:`UnreachableError` with the best residual when none does."""
        target = _check_target(target)
        if initial is not None:
            q, dp, dr = self._from(target, check_joints(initial)[None])
            if self._within(dp[0], dr[0]):
                return q[0]
        q, dp, dr = self._from(target, self._starts())
        found = [s for s, e_p, e_r in zip(q, dp, dr, strict=True) if self._within(e_p, e_r)]
        if found:
            return self._preferred(found)
        k = int(np.argmin(dp + np.deg2rad(dr) * ROTATION_WEIGHT))
        p = self.params
        raise UnreachableError(
            f"kitchen Franka IK: no joints put the flange at {np.round(target[:3, 3], 3).tolist()} m, approach "
            f"{np.round(target[:3, 2], 3).tolist()} (base frame): best of {len(q) + (initial is not None)} starts "
            f"is {1000 * dp[k]:.1f} mm / {dr[k]:.2f} deg off (tolerance {1000 * p.ik_tolerance_m:.1f} mm / "
            f"{p.ik_tolerance_deg} deg)")

    def track(self, target: np.ndarray, current: np.ndarray) -> np.ndarray:
        """Joints for a driver following a commanded pose from ``current``: the solver from there; when that falls
        short, the multi-start solution nearest ``current``; when none gets there, the nearest approach from
        ``current``. Never raises."""
        target = _check_target(target)
        current = check_joints(current)
        q, dp, dr = self._from(target, current[None])
        if self._within(dp[0], dr[0]):
            return q[0]
        many, e_p, e_r = self._from(target, self._starts())
        solutions = [s for s, a, b in zip(many, e_p, e_r, strict=True) if self._within(a, b)]
        if not solutions:
            return q[0]
        return min(solutions, key=lambda s: float(np.max(np.abs(s - current))))

    def _preferred(self, found: list[np.ndarray]) -> np.ndarray:
        """Of several cold answers, the one nearest the kitchen's home pose among those with a margin to every limit
        (the arm starts each episode near home, so its transit is short and its posture the usual elbow-up one;
        an answer pressed against a limit cannot follow the part's motion on); the largest margin if none has one."""
        roomy = [q for q in found if self.limit_margin(q) >= MIN_LIMIT_MARGIN]
        if not roomy:
            return max(found, key=self.limit_margin)
        home = np.asarray(km.HOME, dtype=np.float64)
        return min(roomy, key=lambda q: float(np.linalg.norm(q - home)))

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
