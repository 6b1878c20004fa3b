"""The Meta-World env as a MuJoCo host: the typed handles a driver of the resident Sawyer may use.

Meta-World's ``env.step`` moves the hand by at most 1 cm a step, clipped to the task's mocap box, and forces it to
point down. The host keeps everything else of ``env.step`` (the gripper action, ``frame_skip`` physics steps, the
step count toward the episode cap, the ``info`` dict with the success flag) but sets the hand's mocap target to the
absolute pose last commanded (:meth:`MetaWorldHost.set_mocap_target`), so a driver controls the hand in full SE(3).

The robot is resident (the scene adopts it): there is no build phase, so :attr:`MetaWorldHost.spec` raises.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from partflow.errors import InputError, PlanningError, SceneClosedError
from partflow.robots import MuJoCoHost, UnsupportedPairError, Workspace

UNBOUNDED_M = 10.0
"""Stands in for an unbounded side of the mocap box in :attr:`MetaWorldHost.workspace` (a box must be finite; the
whole Meta-World scene lies within 2 m of the robot, so 10 m bounds nothing)."""

GRIPPER_OPEN, GRIPPER_CLOSED = -1.0, 1.0
"""Meta-World's gripper action (``action[-1]``): -1 opens the fingers fully, +1 closes them with full force."""


class MetaWorldHost(MuJoCoHost):
    """One Meta-World env (the scene owns it): its model and data, and one :meth:`step` = one ``env.step``."""

    def __init__(self, env: Any, low: np.ndarray, high: np.ndarray) -> None:
        """``low``/``high``: the box hand targets are clipped to (sides may be infinite: unbounded)."""
        self._env = env
        self._low, self._high = np.asarray(low, np.float64), np.asarray(high, np.float64)
        self._pos = np.zeros(3)
        self._quat = np.array([1.0, 0.0, 0.0, 0.0])
        self._gripper = GRIPPER_OPEN
        self.last_info: dict[str, Any] = {}
        """Meta-World's ``info`` dict of the last :meth:`step` (empty after a reset)."""
        self._stepped_state: tuple[np.ndarray, ...] | None = None
        self.reset()

    # ------------------------------------------------------------------------------------------------------------------
    # handles

    @property
    def spec(self) -> Any:
        """No build phase: Meta-World's scenes already hold their Sawyer (embodiments adopt it, never insert)."""
        raise UnsupportedPairError("a Meta-World scene has no build phase: its Sawyer is resident, so an embodiment "
                                   "adopts it (Meeting.ADOPT) and cannot insert a robot of its own")

    @property
    def model(self) -> mujoco.MjModel:
        """The compiled MuJoCo model of the env."""
        return self._live().model

    @property
    def data(self) -> mujoco.MjData:
        """The env's live MuJoCo data."""
        return self._live().data

    @property
    def control_dt(self) -> float:
        """Simulated seconds per env step (``timestep * frame_skip``)."""
        return float(self._live().dt)

    @property
    def steps_taken(self) -> int:
        """Env steps taken in this episode (Meta-World's ``curr_path_length``)."""
        return int(self._live().curr_path_length)

    @property
    def max_steps(self) -> int:
        """The episode cap (``max_path_length``)."""
        return int(self._live().max_path_length)

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The (low, high) box mocap targets are clipped to; unbounded sides are +-inf."""
        return self._low.copy(), self._high.copy()

    @property
    def workspace(self) -> Workspace:
        """:attr:`bounds` as a finite :class:`~partflow.robots.Workspace` (unbounded sides at +-:data:`UNBOUNDED_M`)."""
        low = np.clip(self._low, -UNBOUNDED_M, UNBOUNDED_M)
        high = np.clip(self._high, -UNBOUNDED_M, UNBOUNDED_M)
        return Workspace(tuple(float(v) for v in low), tuple(float(v) for v in high))

    def mocap_target(self) -> tuple[np.ndarray, np.ndarray]:
        """The hand's mocap target the next :meth:`step` sets: position (3,) and quaternion ``(w, x, y, z)``."""
        return self._pos.copy(), self._quat.copy()

    # ------------------------------------------------------------------------------------------------------------------
    # commands

    def set_mocap_target(self, pos: np.ndarray, quat: np.ndarray | None = None) -> None:
        """The hand's absolute mocap target for the coming steps: ``pos`` (world metres, clipped to :attr:`bounds`)
        and ``quat`` ``(w, x, y, z)`` (normalised here; None keeps the current target orientation)."""
        pos = np.asarray(pos, dtype=np.float64).reshape(-1)
        if pos.shape != (3,) or not np.all(np.isfinite(pos)):
            raise InputError(f"mocap position must be 3 finite numbers (metres, world frame), got {pos.tolist()}")
        if quat is not None:
            quat = np.asarray(quat, dtype=np.float64).reshape(-1)
            norm = float(np.linalg.norm(quat)) if quat.shape == (4,) else 0.0
            if quat.shape != (4,) or not np.isfinite(norm) or norm < 1e-9:
                raise InputError(f"mocap quaternion must be 4 finite numbers (w, x, y, z), not all 0, "
                                 f"got {quat.tolist()}")
            self._quat = quat / norm
        self._pos = np.clip(pos, self._low, self._high)

    def set_gripper(self, action: float) -> None:
        """Meta-World's gripper action for the coming steps: +1 closes, -1 opens (clipped to [-1, 1])."""
        action = float(action)
        if not np.isfinite(action):
            raise InputError(f"gripper command must be a finite number in [-1, 1], got {action}")
        self._gripper = float(np.clip(action, GRIPPER_OPEN, GRIPPER_CLOSED))

    def step(self) -> None:
        """Exactly one ``env.step`` with the gripper action set, except that the mocap target is the commanded
        absolute pose; counts toward the episode cap (a step past it is a PlanningError)."""
        env = self._live()
        if env.curr_path_length >= env.max_path_length:
            raise PlanningError(f"the episode is over: {env.curr_path_length} of {env.max_path_length} env steps "
                                "taken; reset() the scene before stepping again")
        data, pos, quat = env.data, self._pos.copy(), self._quat.copy()

        def set_mocap(_action: np.ndarray) -> None:  # replaces env.set_xyz_action for this one step
            data.mocap_pos[0] = pos
            data.mocap_quat[0] = quat

        env.set_xyz_action = set_mocap
        try:
            _, _, _, _, info = env.step(np.array([0.0, 0.0, 0.0, self._gripper], dtype=np.float32))
        finally:
            del env.set_xyz_action
        self.last_info = dict(info)
        self._stepped_state = self._state()

    def step_success(self) -> bool | None:
        """The success flag of the last :meth:`step`'s ``info`` while the state is still the one it left; None after
        a reset, before the first step or once anything changed the state since."""
        if self._stepped_state is None or not self.last_info:
            return None
        now = self._state()
        if not all(np.array_equal(a, b) for a, b in zip(now, self._stepped_state, strict=True)):
            return None
        return bool(self.last_info["success"])

    # ------------------------------------------------------------------------------------------------------------------
    # life cycle (the scene's)

    def reset(self) -> None:
        """After the env's reset: the target is where the mocap is, the gripper open, no step info."""
        data = self._live().data
        self._pos, self._quat = data.mocap_pos[0].copy(), data.mocap_quat[0].copy()
        self._gripper = GRIPPER_OPEN
        self.last_info = {}
        self._stepped_state = None

    def close(self) -> None:
        """Drop the env (the scene closes it); the host cannot be used afterwards."""
        self._env = None
        self.last_info = {}
        self._stepped_state = None

    def _live(self) -> Any:
        if self._env is None:
            raise SceneClosedError("the Meta-World scene of this host was closed; make a new scene to keep driving")
        return self._env

    def _state(self) -> tuple[np.ndarray, ...]:
        data = self._live().data
        return (np.array(data.time), data.qpos.copy(), data.qvel.copy(), data.mocap_pos.copy(),
                data.mocap_quat.copy(), np.array(self._env.curr_path_length))
