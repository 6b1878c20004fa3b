"""Parameters of the leap-hand embodiment (a light module: no simulator import)."""

from __future__ import annotations

from dataclasses import dataclass

from partflow.params import check_fields, count, nonnegative, positive, seed_field

MAX_ITERATIONS = 10_000
MAX_STEPS = 10_000


@dataclass
class LeapHandParams:
    """IK tolerances, drive gains, the pinch's grip and ramp, and the execution profile (per control step of the
    tabletop's 0.02 s, as the Panda's)."""

    ik_tolerance_m: float = positive(0.002)
    ik_tolerance_deg: float = positive(1.0, hi=180)
    """A solution whose flange is further than this from the target is refused (UnreachableError)."""
    ik_iterations: int = count(300, hi=MAX_ITERATIONS)
    """max_iterations of pinocchio's CLIK per solver call."""
    ik_refinements: int = count(3, hi=100)
    """Solver calls per start, each from the previous call's joint-limit clipped answer."""
    ik_random_starts: int = nonnegative(12, hi=1000)
    """Seeded random starts after the Panda's six rest poses (CLIK ignores joint limits and its clipped answers stall
    more often than PyBullet's solver: with 4, 2 of 60 random reachable poses went unsolved; with 12, none)."""
    ik_seed: int = seed_field(0)
    approach_distance_m: float = positive(0.10)
    """Stand-off along the approach before moving in: the open pinch reaches 1.2 cm past its pads and the hand is
    12 cm deep below the flange, so it stands farther off than the Panda's 9 cm."""
    arm_stiffness: float = positive(4000.0, hi=1e6)
    arm_damping: float = positive(400.0, hi=1e5)
    """SAPIEN drive gains of the arm joints (N m/rad, N m s/rad); gravity and Coriolis are compensated each step."""
    hand_stiffness: float = positive(10.0, hi=1e3)
    hand_damping: float = positive(0.3, hi=1e2)
    hand_force_limit: float = positive(0.95, hi=10.0)
    """Drive gains and torque limit (N m) of the 16 hand joints (the torque limit is the LEAP servos' class; softer
    drives let the thumb deflect sideways on a part and turn it in the pinch)."""
    squeeze_m: float = nonnegative(0.01, hi=0.05)
    """Closing (width 0) drives the pads this far past touching: the grip force is the drives' stiffness times the
    joint travel they are kept from."""
    pad_friction: float = positive(1.0, hi=5.0)
    """Friction coefficient of the hand's collision shapes (the MJCF's 0.2 on boxes and 0.5 on tips lets a pinched
    part slide out under PhysX's averaged friction)."""
    preshape: bool = True
    """Give each grasp a preshape (:meth:`LeapHandEmbodiment.preshape`): the pinch opened to the grasp's width plus
    ``preshape_clearance_m``, not to the widest (10 cm), so the thumb swings less far into what is around the part on
    the way in and the close is shorter. False: the hand opens fully before every grasp."""
    preshape_clearance_m: float = nonnegative(0.02, hi=0.2)
    hand_ramp_rad: float = positive(0.1, hi=3.0)
    """Toward a preshape, each hand joint target moves at most this far per control step."""
    gripper_ramp_m: float = positive(0.01, hi=1.0)
    """The commanded opening moves at most this far per control step (a step change throws light parts)."""
    min_hold_width_m: float = nonnegative(0.004)
    """is_holding needs the pads to stay at least this far apart (closed on nothing they pass through each other)."""
    collision_margin_m: float = nonnegative(0.002)
    """collision_free reports a collision when the robot comes this close to anything else."""
    transit_joint_step_rad: float = positive(0.04)
    approach_step_m: float = positive(0.005)
    move_step_m: float = positive(0.012)
    move_step_deg: float = positive(2.5, hi=180)
    follow_step_m: float = positive(0.006)
    close_steps: int = count(25, hi=MAX_STEPS)
    """Steps to close: the ramp needs width / gripper_ramp_m of them, then the pads settle on the part."""
    settle_steps: int = nonnegative(10, hi=MAX_STEPS)
    arrive_steps: int = nonnegative(40, hi=MAX_STEPS)

    def __post_init__(self) -> None:
        check_fields(self)
