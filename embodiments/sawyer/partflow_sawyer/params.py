"""Parameters of the Sawyer embodiment (a light module: no MuJoCo import)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class SawyerParams:
    """IK tolerances and the execution profile (approach, grasp, follow)."""

    ik_tolerance_m: float = 0.001
    ik_tolerance_deg: float = 0.5
    ik_max_iterations: int = 200
    reach_tolerance_m: float = 0.02
    reach_tolerance_deg: float = 5.0
    """A pose the arm gets this close to counts as reached: the mocap drive pulls the hand as near as the arm allows
    (Meta-World's own experts press the far buttons with the arm at full stretch, the hand ~1 cm short)."""
    ik_restarts: int = 4
    ik_damping: float = 0.1
    pregrasp_distance_m: float = 0.08
    """Stand-off along the approach axis before moving in to grasp or touch."""
    clearance_m: float = 0.06
    """Height above the pre-grasp (and the current hand) at which the hand crosses over the scene."""
    approach_step_m: float = 0.006
    """Commanded motion per env step on the final approach (slow, so the fingers do not knock the part away)."""
    move_step_m: float = 0.012
    move_step_deg: float = 4.0
    follow_step_m: float = 0.008
    """Commanded motion per env step while following the part (slower than free moves: the hand lags a soft weld
    under the part's weight, and a lagging hand cuts the corners of the predicted path)."""
    close_steps: int = 12
    """Env steps spent closing the fingers on a grasp."""
    settle_steps: int = 12
    push_lead_m: float = 0.03
    """For a contact plan, how far past the last waypoint the command leads along the push (the fingertips lag
    the command against a spring-loaded part such as a button)."""
    lead_frames: int = 2
    """For a held part, how many times the last predicted motion step is repeated past the end of the plan."""
    weld_gain: float = 0.2
    """Per step, this fraction of the hand's position error is added to the mocap's lead over the commanded pose
    (an integral controller on the soft mocap weld; 0 commands the pose itself)."""
    weld_lead_max_m: float = 0.1
    stall_distance_m: float = 0.04
    stall_speed_m: float = 0.002
    stall_steps: int = 25
    """Following stops as 'stalled' when the hand lags the command by stall_distance_m while moving less than
    stall_speed_m per step, for stall_steps steps in a row."""

    def __post_init__(self) -> None:
        for key in ("ik_tolerance_m", "ik_tolerance_deg", "ik_damping", "approach_step_m", "move_step_m",
                    "move_step_deg", "follow_step_m", "stall_distance_m", "stall_speed_m"):
            if getattr(self, key) <= 0:
                raise ValueError(f"{key} must be positive, got {getattr(self, key)}")
        for key in ("ik_max_iterations", "close_steps", "stall_steps"):
            if getattr(self, key) < 1:
                raise ValueError(f"{key} must be >= 1, got {getattr(self, key)}")
        if self.weld_gain < 0 or self.weld_lead_max_m < 0:
            raise ValueError("weld_gain and weld_lead_max_m must be >= 0")
        if min(self.ik_restarts, self.settle_steps, self.lead_frames) < 0 or min(self.pregrasp_distance_m,
                                                                                  self.clearance_m) < 0:
            raise ValueError("ik_restarts, settle_steps, lead_frames, pregrasp_distance_m and clearance_m must be >= 0")
