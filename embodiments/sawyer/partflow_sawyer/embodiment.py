"""The Sawyer embodiment: grasp offsets, finger collision model, IK and execution in Meta-World's MuJoCo scene.

Meta-World's ``env.step`` moves the hand by at most 1 cm a step and forces it to point down, so it cannot follow a
rotating part. The hand is welded to a mocap body; this driver writes the mocap pose directly (through the scene's
``step_mocap``, which is otherwise exactly one ``env.step``) and so controls the hand in full SE(3).

Hand frame facts (measured on the model): the fingers close along the hand's y axis and point along its x axis; the
point between the fingertips sits 4.5 cm along x from the hand origin; the pads open to 9.4 cm between centres.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from partflow.errors import ConfigError, UnreachableError
from partflow.geometry.trajectory import densify
from partflow.interfaces import Embodiment, ExecutionResult, GripperModel, Scene
from partflow.types import Plan
from partflow_sawyer.params import SawyerParams

# canonical gripper frame (approach +z, closing x, origin between fingertips) expressed in the Sawyer hand frame
FLANGE_FROM_GRIPPER = np.array([[0.0, 0.0, 1.0, 0.045],
                                [1.0, 0.0, 0.0, 0.0],
                                [0.0, 1.0, 0.0, 0.0],
                                [0.0, 0.0, 0.0, 1.0]])
PAD_HALF = (0.003, 0.015, 0.045)  # pad box half extents in the canonical frame (x thickness, y width, z length)
MAX_WIDTH = 0.094 - 2 * PAD_HALF[0]


def _quat_wxyz(rotation: np.ndarray) -> np.ndarray:
    x, y, z, w = Rotation.from_matrix(rotation).as_quat()
    return np.array([w, x, y, z])


def _pose_from_mocap(pos: np.ndarray, quat_wxyz: np.ndarray) -> np.ndarray:
    pose = np.eye(4)
    w, x, y, z = quat_wxyz
    pose[:3, :3] = Rotation.from_quat([x, y, z, w]).as_matrix()
    pose[:3, 3] = pos
    return pose


class SawyerEmbodiment(Embodiment):
    """The Rethink Sawyer of Meta-World with its two-finger gripper."""

    def __init__(self, params: SawyerParams | None = None) -> None:
        super().__init__(params or SawyerParams())
        self._kinematics = None
        self._kinematics_model = None

    # ------------------------------------------------------------------------------------------------------------------
    # embodiment description

    def gripper_model(self) -> GripperModel:
        x = MAX_WIDTH / 2 + PAD_HALF[0]
        pad_z = -PAD_HALF[2]
        return GripperModel(
            max_width=MAX_WIDTH,
            finger_depth=2 * PAD_HALF[2],
            finger_boxes=(((-x, 0.0, pad_z), PAD_HALF), ((x, 0.0, pad_z), PAD_HALF)),
            # the rail joining the fingers, and the wrist behind it
            palm_boxes=(((0.0, 0.0, -0.095), (0.055, 0.005, 0.005)), ((0.0, 0.0, -0.16), (0.035, 0.035, 0.06))),
        )

    def flange_from_gripper(self) -> np.ndarray:
        return FLANGE_FROM_GRIPPER.copy()

    def approach_distance(self) -> float:
        return self.params.pregrasp_distance_m

    @property
    def kinematics(self):
        from partflow_sawyer.kinematics import SawyerKinematics, standalone_model

        model = getattr(self.scene, "model", None) if self.scene is not None else None
        if self._kinematics is None or (model is not None and model is not self._kinematics_model):
            model = model if model is not None else standalone_model()
            self._kinematics = SawyerKinematics(model)
            self._kinematics_model = model
        if self.scene is not None and getattr(self.scene, "data", None) is not None:
            self._kinematics.set_base_state(self.scene.data.qpos)
        return self._kinematics

    def solve_ik(self, flange_pose: np.ndarray, initial: np.ndarray | None = None) -> np.ndarray:
        """Joint angles for the hand pose; outside the scene's mocap bounds it is unreachable too (the driver could
        not command it)."""
        pose = np.asarray(flange_pose, dtype=np.float64)
        bounds = getattr(self.scene, "mocap_bounds", None) if self.scene is not None else None
        if bounds is not None and pose.shape == (4, 4):
            low, high = bounds
            p = pose[:3, 3]
            if np.any(p < low - 1e-6) or np.any(p > high + 1e-6):
                raise UnreachableError(f"Sawyer hand target {np.round(p, 3).tolist()} is outside the scene's mocap "
                                       f"box {np.round(low, 3).tolist()} .. {np.round(high, 3).tolist()}")
        p: SawyerParams = self.params
        # a warm start (the previous waypoint's solution) converges when the pose is reachable: no random restarts
        restarts = p.ik_restarts if initial is None else 0
        return self.kinematics.inverse(pose, initial, tol_m=p.ik_tolerance_m, tol_deg=p.ik_tolerance_deg,
                                       max_iterations=p.ik_max_iterations, restarts=restarts, damping=p.ik_damping,
                                       accept_m=p.reach_tolerance_m, accept_deg=p.reach_tolerance_deg)

    def forward_kinematics(self, joints: np.ndarray) -> np.ndarray:
        return self.kinematics.forward(joints)

    # ------------------------------------------------------------------------------------------------------------------
    # execution

    def execute(self, scene: Scene, plan: Plan, max_steps: int) -> ExecutionResult:
        if not hasattr(scene, "step_mocap"):
            return super().execute(scene, plan, max_steps)
        if plan.grasp is None:
            raise ConfigError("the Sawyer needs a grasp (configure a [grasp_detector])")
        reachable = plan.diagnostics.get("reachable_waypoints")
        if reachable is not None and reachable < len(plan.trajectory):
            return ExecutionResult(0, False, "unreachable",
                                   {"reachable_waypoints": reachable, "waypoints": len(plan.trajectory)})
        return _Run(self, scene, plan, max_steps).go()


class _Run:
    """One plan's execution: retreat, cross over, approach, grasp or touch, follow the part's motion."""

    def __init__(self, embodiment: SawyerEmbodiment, scene: Any, plan: Plan, max_steps: int) -> None:
        self.e = embodiment
        self.p: SawyerParams = embodiment.params
        self.scene = scene
        self.plan = plan
        self.budget = max_steps
        self.steps = 0
        self.success = False
        self.gripper = -1.0
        self.lag_steps = 0
        self.last_hand: np.ndarray | None = None
        self.target: np.ndarray | None = None
        self.lead = np.zeros(3)

    # one env step --------------------------------------------------------------------------------------------------
    def _step(self, pose: np.ndarray) -> bool:
        """Command the hand pose for one env step; False when the episode should stop (success or budget).

        The hand hangs on the mocap target by a soft weld, so under gravity, a held part's weight or a stretched arm
        it settles centimetres short of the target. The mocap is therefore led by an integral of the hand's position
        error (capped at ``weld_lead_max_m``), as Meta-World's own experts do by commanding deltas from the hand."""
        if self.steps >= self.budget or self.scene.done:
            return False
        if self.p.weld_gain > 0:
            error = pose[:3, 3] - self.scene.hand_pose()[:3, 3]
            lead = self.lead + self.p.weld_gain * error
            norm = float(np.linalg.norm(lead))
            self.lead = lead if norm <= self.p.weld_lead_max_m else lead * (self.p.weld_lead_max_m / norm)
        self.target = pose
        self.success = self.scene.step_mocap(pose[:3, 3] + self.lead, _quat_wxyz(pose[:3, :3]),
                                             self.gripper) or self.success
        self.steps += 1
        return not self.success

    def _current_command(self) -> np.ndarray:
        """The hand pose last commanded (without the weld lead), or the mocap's pose before the first step."""
        if self.target is not None:
            return self.target.copy()
        pos, quat = self.scene.mocap_pose()
        return _pose_from_mocap(np.asarray(pos), np.asarray(quat))

    def _move(self, target: np.ndarray, step_m: float, check_stall: bool = False) -> str | None:
        """Screw-interpolate the command from where it is to ``target``; returns an end reason or None to go on."""
        poses = densify(np.stack([self._current_command(), target]), step_m, self.p.move_step_deg)[1:]
        for pose in poses:
            if not self._step(pose):
                return "success" if self.success else "step budget"
            if check_stall and self._stalled(pose):
                return "stalled"
        return None

    def _stalled(self, command: np.ndarray) -> bool:
        """The hand lags the command by ``stall_distance_m`` and has stopped closing in on it for ``stall_steps``
        steps. A hand that lags while it still moves (the mocap weld is soft; a held part weighs on it) is not."""
        hand = self.scene.hand_pose()[:3, 3]
        lag = float(np.linalg.norm(hand - command[:3, 3]))
        moved = np.inf if self.last_hand is None else float(np.linalg.norm(hand - self.last_hand))
        self.last_hand = hand
        stuck = lag > self.p.stall_distance_m and moved < self.p.stall_speed_m
        self.lag_steps = self.lag_steps + 1 if stuck else 0
        return self.lag_steps >= self.p.stall_steps

    def _hold(self, steps: int, pose: np.ndarray | None = None) -> str | None:
        pose = self._current_command() if pose is None else pose
        for _ in range(steps):
            if not self._step(pose):
                return "success" if self.success else "step budget"
        return None

    # the whole sequence ---------------------------------------------------------------------------------------------
    def go(self) -> ExecutionResult:
        reason = self._sequence() or "plan finished"
        if reason not in ("success", "step budget"):
            # leave the scene at rest for the next observation: a part still held by the (unseen) hand would fall
            # or spring back in the next predicted future
            self._release()
        return ExecutionResult(self.steps, self.success, "success" if self.success else reason,
                               {"grasp_kind": self.plan.grasp.kind})

    def _release(self) -> None:
        self.gripper = -1.0
        if self._hold(6) is not None:
            return
        current = self._current_command()
        back = current.copy()
        back[:3, 3] -= 0.5 * self.p.pregrasp_distance_m * (current[:3, :3] @ FLANGE_FROM_GRIPPER[:3, 2])
        back[2, 3] = min(back[2, 3] + 0.03, float(self.scene.mocap_bounds[1][2]))
        if self._move(back, self.p.move_step_m) is None:
            self._hold(self.p.settle_steps)

    def _sequence(self) -> str | None:
        offset_inv = np.linalg.inv(FLANGE_FROM_GRIPPER)
        hand_traj = np.stack([pose @ offset_inv for pose in self.plan.trajectory])
        grasp = self.plan.grasp
        approach = self.plan.trajectory[0][:3, 2]
        pre = hand_traj[0].copy()
        pre[:3, 3] -= self.plan.diagnostics.get("approach_distance_m", self.p.pregrasp_distance_m) * approach
        try:
            self.e.solve_ik(pre)
        except UnreachableError as exc:
            return f"unreachable: pre-grasp: {exc}"

        contact = grasp.kind == "contact"
        self.gripper = 1.0 if contact else -1.0
        # rise, cross over above the pre-grasp, descend to it, then approach slowly
        low, high = self.scene.mocap_bounds
        cross_z = min(max(self._current_command()[2, 3], pre[2, 3]) + self.p.clearance_m, float(high[2]))
        up = self._current_command()
        up[2, 3] = cross_z
        over = pre.copy()
        over[2, 3] = max(cross_z, pre[2, 3])
        for waypoint in (up, over, pre):
            if reason := self._move(waypoint, self.p.move_step_m):
                return reason
        self.lag_steps = 0
        if reason := self._move(hand_traj[0], self.p.approach_step_m, check_stall=True):
            return reason
        if np.linalg.norm(self.scene.hand_pose()[:3, 3] - hand_traj[0][:3, 3]) > self.p.stall_distance_m:
            return "stalled"  # the hand never got to the grasp: something the camera did not see is in the way
        if not contact:
            self.gripper = 1.0
            if reason := self._hold(self.p.close_steps, hand_traj[0]):
                return reason
        # follow the part's motion along screw segments
        self.lag_steps = 0
        for pose in hand_traj[1:]:
            if reason := self._move(pose, self.p.follow_step_m, check_stall=True):
                return reason
        if len(hand_traj) > 1 and (reason := self._lead(hand_traj, contact)):
            return reason
        return self._hold(self.p.settle_steps)

    def _lead(self, hand_traj: np.ndarray, contact: bool) -> str | None:
        """Carry on a little past the predicted end: the hand lags its command, and the part lags the hand, so the
        part would otherwise stop short of where the video shows it. A push leads along the stroke; a held part
        repeats the last predicted motion step ``lead_frames`` times (where the arm can reach)."""
        if contact:
            push = hand_traj[-1][:3, 3] - hand_traj[0][:3, 3]
            if np.linalg.norm(push) < 1e-6:
                return None
            lead = hand_traj[-1].copy()
            lead[:3, 3] += self.p.push_lead_m * push / np.linalg.norm(push)
            return self._move(lead, self.p.approach_step_m)
        step = hand_traj[-1] @ np.linalg.inv(hand_traj[-2])
        pose = hand_traj[-1]
        for _ in range(self.p.lead_frames):
            pose = step @ pose
            try:
                self.e.solve_ik(pose)
            except UnreachableError:
                return None
            if reason := self._move(pose, self.p.follow_step_m, check_stall=True):
                return reason
        return None

