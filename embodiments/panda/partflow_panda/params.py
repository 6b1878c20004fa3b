"""Parameters of the Panda embodiment (a light module: no simulator import)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from partflow.params import check_fields, count, nonnegative, positive, seed_field

MAX_ITERATIONS = 10_000
MAX_STEPS = 10_000


@dataclass
class PandaParams:
    """IK tolerances, the drivers' gains and grip, and the execution profile for a position-controlled arm.

    The profile's step sizes are per control step, chosen for the tabletop's 0.02 s: free moves at 0.6 m/s (the
    Panda's limit is 1.7 m/s), the approach at 0.25 m/s, wrist turns at 2.2 rad/s (its joints allow 2.2-2.6 rad/s,
    which the drivers enforce on their joint targets)."""

    arm_model: Literal["urdf", "kitchen-franka"] = "urdf"
    """Whose kinematics :meth:`PandaEmbodiment.solve_ik` and ``forward_kinematics`` are: pybullet_data's URDF (the
    Panda it inserts into PyBullet and MuJoCo scenes) or Franka Kitchen's resident Franka (gymnasium-robotics'
    kitchen model, whose joints 6 and 7 have other zeros and ranges), which it adopts. A slot of the other robot is a
    named error, so the IK a plan is solved with is always the arm that executes it."""
    ik_tolerance_m: float = positive(0.002)
    ik_tolerance_deg: float = positive(1.0, hi=180)
    """A solution whose flange is further than this from the target is refused (UnreachableError)."""
    ik_iterations: int = count(200, hi=MAX_ITERATIONS)
    """maxNumIterations of PyBullet's calculateInverseKinematics."""
    ik_residual: float = positive(1e-6)
    """residualThreshold of PyBullet's calculateInverseKinematics."""
    ik_damping: float = positive(0.01)
    """jointDamping of every joint in PyBullet's damped least squares (its default converges slower and less often)."""
    ik_refinements: int = count(3, hi=100)
    """Solver calls per start, each from the previous call's (joint-limit clipped) answer."""
    ik_random_starts: int = nonnegative(4, hi=1000)
    """Seeded random starts tried after the fixed rest poses when none of them reaches the pose."""
    ik_seed: int = seed_field(0)
    approach_distance_m: float = positive(0.09)
    """Stand-off along the approach axis before moving in (the fingers are 5.4 cm long)."""
    grip_force_n: float = positive(40.0, hi=200.0)
    """Force of each finger's position loop when it closes (the URDF's finger effort limit is 20 N)."""
    pybullet_position_gain: float = positive(0.3, hi=1.0)
    """positionGain of PyBullet's arm position loops (the fraction of the error corrected per physics step)."""
    min_hold_width_m: float = nonnegative(0.003)
    """is_holding needs the closed jaw to stay at least this open (closed on nothing reads ~0)."""
    collision_margin_m: float = nonnegative(0.002)
    """collision_free reports a collision when the robot comes this close to anything else."""
    approach_step_m: float = positive(0.005)
    move_step_m: float = positive(0.012)
    move_step_deg: float = positive(2.5, hi=180)
    follow_step_m: float = positive(0.006)
    close_steps: int = count(15, hi=MAX_STEPS)
    settle_steps: int = nonnegative(10, hi=MAX_STEPS)
    arrive_steps: int = nonnegative(40, hi=MAX_STEPS)
    """At the end of a plan, hold the last command up to this many steps until the hand is there (the arm's position
    loops lag a moving command by up to a centimetre)."""
    transit_joint_step_rad: float = positive(0.04)

    def __post_init__(self) -> None:
        check_fields(self)
