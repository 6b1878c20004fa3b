"""Sawyer arm kinematics on Meta-World's MuJoCo model: forward kinematics of the hand and damped-least-squares IK.

Pure: the kinematics run on a model of their own (:func:`standalone_model`, never an episode's) and on a private
MjData that every solve puts back in :data:`HOME_JOINTS` first, so a solution depends only on its arguments. The
Sawyer stands at the same place in every Meta-World scene, so hand poses are Meta-World world poses."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from partflow.errors import InputError, UnreachableError

os.environ.setdefault("MUJOCO_GL", "egl")
import mujoco  # noqa: E402

ARM_JOINTS = tuple(f"right_j{i}" for i in range(7))
HAND_BODY = "hand"
HOME_JOINTS = np.array([1.889, -0.576, -0.977, 1.642, 0.943, 1.044, 2.293])
"""The arm after Meta-World's reset with the hand at (0, 0.6, 0.2) pointing down (door-open, basketball, assembly,
shelf-place; measured, rounded to mrad): the start of every IK solve, besides a caller's warm start."""
INSERTED_HOME_HAND = (0.0, 0.35, 0.45)
"""Where an inserted Sawyer's hand waits (base frame, pointing down as at :data:`HOME_JOINTS`): 35 cm in front of
the base and 45 cm above the surface it stands on. Meta-World's own home (0.6 m out, 0.2 m up) is where a tabletop
cabinet stands."""
WORKSPACE_FLOOR_M = 0.05
"""The hand origin stays this high above the surface the base stands on (Meta-World's ``hand_low``: pointing down,
the fingertips 4.5 cm below the hand just clear a table at the base's height)."""
WORKSPACE_SAMPLES = 4096
"""Random arm configurations (seeded) whose hand positions bound the workspace box."""


def standalone_model() -> mujoco.MjModel:
    """The Sawyer in Meta-World's plain reach scene, for kinematics without an episode."""
    import metaworld

    path = Path(metaworld.__file__).parent / "assets" / "sawyer_xyz" / "sawyer_reach_v3.xml"
    return mujoco.MjModel.from_xml_path(str(path))


class SawyerKinematics:
    """FK/IK of the ``hand`` body over the seven arm joints, on a private MjData (the episode's state is untouched)."""

    def __init__(self, model: mujoco.MjModel) -> None:
        self.model = model
        self.data = mujoco.MjData(model)
        try:
            joints = [model.joint(name) for name in ARM_JOINTS]
            self.hand = model.body(HAND_BODY).id
        except KeyError as exc:
            raise InputError(f"the MuJoCo model has no Sawyer arm ({exc}); is this a Meta-World scene?") from exc
        self.qpos_adr = np.array([j.qposadr[0] for j in joints])
        self.dof_adr = np.array([j.dofadr[0] for j in joints])
        self.lower = np.array([j.range[0] for j in joints])
        self.upper = np.array([j.range[1] for j in joints])
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))

    def home(self) -> None:
        """Put the private data back in its home state (the model's qpos0, the arm at :data:`HOME_JOINTS`)."""
        self.data.qpos[:] = self.model.qpos0
        self.data.qpos[self.qpos_adr] = np.clip(HOME_JOINTS, self.lower, self.upper)

    def forward(self, joints: np.ndarray) -> np.ndarray:
        """World pose (4x4) of the hand for arm ``joints`` (7,)."""
        q = np.asarray(joints, dtype=np.float64)
        if q.shape != (7,) or not np.all(np.isfinite(q)):
            raise InputError(f"Sawyer joints must be 7 finite numbers, got {q.tolist()}")
        self.data.qpos[self.qpos_adr] = q
        mujoco.mj_kinematics(self.model, self.data)
        pose = np.eye(4)
        pose[:3, :3] = self.data.xmat[self.hand].reshape(3, 3)
        pose[:3, 3] = self.data.xpos[self.hand]
        return pose

    def inserted_home(self) -> np.ndarray:
        """Arm joints with the hand at :data:`INSERTED_HOME_HAND`, oriented as at :data:`HOME_JOINTS` (solved from
        there; deterministic)."""
        target = self.forward(HOME_JOINTS)
        target[:3, 3] = INSERTED_HOME_HAND
        return self.inverse(target, HOME_JOINTS, restarts=0)

    def reach_box(self, samples: int = WORKSPACE_SAMPLES, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """The base-frame box (low, high) of hand positions the arm reaches in front of its base (forward, +y >= 0)
        and at least :data:`WORKSPACE_FLOOR_M` above the surface it stands on: the bounds of the hand over
        ``samples`` seeded random configurations within the joint limits."""
        rng = np.random.default_rng(seed)
        points = np.array([self.forward(q)[:3, 3] for q in rng.uniform(self.lower, self.upper, (samples, 7))])
        points = points[(points[:, 1] >= 0.0) & (points[:, 2] >= WORKSPACE_FLOOR_M)]
        low, high = points.min(axis=0), points.max(axis=0)
        low[1], low[2] = 0.0, WORKSPACE_FLOOR_M
        return low, high

    def _error(self, target: np.ndarray) -> tuple[np.ndarray, float, float]:
        current = np.eye(4)
        current[:3, :3] = self.data.xmat[self.hand].reshape(3, 3)
        current[:3, 3] = self.data.xpos[self.hand]
        dp = target[:3, 3] - current[:3, 3]
        dr = Rotation.from_matrix(target[:3, :3] @ current[:3, :3].T).as_rotvec()
        return np.concatenate([dp, dr]), float(np.linalg.norm(dp)), float(np.rad2deg(np.linalg.norm(dr)))

    @staticmethod
    def _step(jac: np.ndarray, err: np.ndarray, damping: float) -> np.ndarray:
        return jac.T @ np.linalg.solve(jac @ jac.T + damping**2 * np.eye(6), err)

    def inverse(self, target: np.ndarray, initial: np.ndarray | None = None, *, tol_m: float = 0.002,
                tol_deg: float = 1.0, max_iterations: int = 100, restarts: int = 4, damping: float = 0.02,
                seed: int = 0, accept_m: float = 0.0, accept_deg: float = 0.0) -> np.ndarray:
        """Arm joints whose hand pose is within tolerance of ``target``; damped least squares on the 6D pose error
        with joint limits, from ``initial`` (when given), then from :data:`HOME_JOINTS`, then from ``restarts``
        random configurations (seeded). When no start converges, the closest solution is returned if it is within
        ``accept_m``/``accept_deg``; otherwise UnreachableError. Deterministic: no state carries over between calls."""
        target = np.asarray(target, dtype=np.float64)
        if target.shape != (4, 4) or not np.all(np.isfinite(target)):
            raise InputError(f"IK target must be a finite 4x4 pose, got shape {target.shape}")
        self.home()
        rng = np.random.default_rng(seed)
        starts = [np.clip(initial, self.lower, self.upper)] if initial is not None else []
        starts.append(np.clip(self.data.qpos[self.qpos_adr].copy(), self.lower, self.upper))
        starts += [rng.uniform(self.lower, self.upper) for _ in range(restarts)]
        best = (np.inf, np.inf, None)
        for q0 in starts:
            q = q0.copy()
            start_best, stale, lam = np.inf, 0, damping
            for _ in range(max_iterations):
                self.data.qpos[self.qpos_adr] = q
                mujoco.mj_kinematics(self.model, self.data)
                err, dp, dr = self._error(target)
                if dp < tol_m and dr < tol_deg:
                    return q
                if dp + dr / 100 < best[0] + best[1] / 100:
                    best = (dp, dr, q.copy())
                # a start that stops improving is a local minimum (or the edge of reach): the next start is cheaper
                cost = dp + dr / 100
                improved = cost < 0.99 * start_best
                stale = 0 if improved else stale + 1
                # Levenberg-Marquardt style: less damping while the error falls (fast near the goal), more when not
                lam = max(0.1 * damping, 0.5 * lam) if improved else min(10 * damping, 2 * lam)
                start_best = min(start_best, cost)
                if stale >= 15:
                    break
                mujoco.mj_comPos(self.model, self.data)
                mujoco.mj_jacBody(self.model, self.data, self._jacp, self._jacr, self.hand)
                jac = np.vstack([self._jacp[:, self.dof_adr], self._jacr[:, self.dof_adr]])
                dq = self._step(jac, err, lam)
                # a joint at its limit that the step pushes further is frozen and the step is solved on the others:
                # clipping it instead stalls the whole arm against the limit
                blocked = ((q <= self.lower + 1e-6) & (dq < 0)) | ((q >= self.upper - 1e-6) & (dq > 0))
                if blocked.any() and not blocked.all():
                    dq = np.zeros_like(dq)
                    dq[~blocked] = self._step(jac[:, ~blocked], err, lam)
                step = np.linalg.norm(dq)
                if step > 0.3:
                    dq *= 0.3 / step
                q = np.clip(q + dq, self.lower, self.upper)
        if best[2] is not None and best[0] <= accept_m and best[1] <= accept_deg:
            return best[2]  # the closest configuration, within what the caller accepts as "reaches"
        raise UnreachableError(
            f"Sawyer IK found no joint solution for the hand at {np.round(target[:3, 3], 3).tolist()} "
            f"(best: {1000 * best[0]:.1f} mm / {best[1]:.1f} deg off after {len(starts)} starts)")
