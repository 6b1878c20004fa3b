"""Parameters of the Sawyer embodiment (a light module: no MuJoCo import)."""

from __future__ import annotations

from dataclasses import dataclass

from partflow.params import check_fields, count, fraction, nonnegative, positive

MAX_ITERATIONS = 10_000
"""Most IK iterations per solve."""
MAX_STEPS = 10_000
"""Most env steps of one phase (a Meta-World episode has 500)."""


@dataclass
class SawyerParams:
    """IK tolerances and the execution profile (approach, grasp, follow)."""

    ik_tolerance_m: float = positive(0.001)
    ik_tolerance_deg: float = positive(0.5, hi=180)
    ik_max_iterations: int = count(200, hi=MAX_ITERATIONS)
    reach_tolerance_m: float = positive(0.02)
    reach_tolerance_deg: float = positive(5.0, hi=180)
    """A pose the arm gets this close to counts as reached: the mocap drive pulls the hand as near as the arm allows
    (Meta-World's own experts press the far buttons with the arm at full stretch, the hand ~1 cm short)."""
    ik_restarts: int = nonnegative(4, hi=1000)
    ik_damping: float = positive(0.1)
    pregrasp_distance_m: float = nonnegative(0.08)
    """Stand-off along the approach axis before moving in to grasp or touch."""
    clearance_m: float = nonnegative(0.06)
    """Height above the pre-grasp (and the current hand) at which the hand crosses over the scene."""
    approach_step_m: float = positive(0.006)
    """Commanded motion per env step on the final approach (slow, so the fingers do not knock the part away)."""
    move_step_m: float = positive(0.012)
    move_step_deg: float = positive(4.0, hi=180)
    follow_step_m: float = positive(0.008)
    """Commanded motion per env step while following the part (slower than free moves: the hand lags a soft weld
    under the part's weight, and a lagging hand cuts the corners of the predicted path)."""
    close_steps: int = count(12, hi=MAX_STEPS)
    """Env steps spent closing the fingers on a grasp."""
    settle_steps: int = nonnegative(12, hi=MAX_STEPS)
    push_lead_m: float = nonnegative(0.03)
    """For a contact plan, how far past the last waypoint the command leads along the push (the fingertips lag
    the command against a spring-loaded part such as a button)."""
    lead_frames: int = nonnegative(2, hi=MAX_STEPS)
    """For a held part, how many times the last predicted motion step is repeated past the end of the plan."""
    weld_gain: float = fraction(0.2)
    """Per step, this fraction of the hand's position error is added to the mocap's lead over the commanded pose
    (an integral controller on the soft mocap weld; 0 commands the pose itself)."""
    weld_lead_max_m: float = nonnegative(0.1)
    stall_distance_m: float = positive(0.04)
    stall_speed_m: float = positive(0.002)
    stall_steps: int = count(25, hi=MAX_STEPS)
    """Following stops as 'stalled' when the hand lags the command by stall_distance_m while moving less than
    stall_speed_m per step, for stall_steps steps in a row."""

    def __post_init__(self) -> None:
        check_fields(self)
