"""Parameters of the kitchen suite (a light module: no simulator import)."""

from __future__ import annotations

from dataclasses import dataclass

from partflow.errors import ConfigError
from partflow.params import check_fields, count, ranged

CAMERAS: tuple[str, ...] = ("front-left", "left")
"""The suite's two default free cameras (defined in :mod:`partflow_kitchen.model`); each sees the five tasks' handles."""
KNOWN_CAMERAS: tuple[str, ...] = (*CAMERAS, "front")
"""Every camera the model defines (``cameras`` may name any of them)."""

MIN_IMAGE_SIZE = 16
MAX_IMAGE_SIZE = 2048
MAX_STEPS = 2000
MAX_DEPTH_M = 100.0
MAX_PERTURB_RAD = 0.5


@dataclass
class KitchenParams:
    """Rendering, episode and reset settings of the kitchen suite."""

    width: int = count(320, minimum=MIN_IMAGE_SIZE, hi=MAX_IMAGE_SIZE)
    """Image width in pixels."""
    height: int = count(240, minimum=MIN_IMAGE_SIZE, hi=MAX_IMAGE_SIZE)
    """Image height in pixels."""
    max_steps: int = count(500, hi=MAX_STEPS)
    """Episode cap in control steps of 0.08 s (gymnasium's FrankaKitchen-v1 stops at 280; partflow's execution moves
    about a centimetre a step and replans, so the cap is the one of the Meta-World suite)."""
    cameras: tuple[str, ...] = CAMERAS
    """The scene's default cameras (what ``partflow eval`` runs); the first is the default of ``plan``/``run``."""
    max_depth: float = ranged(10.0, lo=0.0, hi=MAX_DEPTH_M, lo_open=True)
    """Depth beyond this many metres (and background) is reported as 0 (no measurement)."""
    joint_perturbation: float = ranged(0.1, lo=0.0, hi=MAX_PERTURB_RAD)
    """Seeded resets add a uniform offset in +-this many radians to each of the seven arm joints of the model's
    keyframe (seed 0 included), so that every episode starts from its own robot pose; the kitchen's parts start
    at the keyframe (closed, off)."""

    def __post_init__(self) -> None:
        check_fields(self)  # the ranges declared above; each message names its key
        for key in ("width", "height", "max_steps"):  # check_fields lets a float such as 320.0 through
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, int):
                raise ValueError(f"{key} must be an integer, got {value!r}")
        if isinstance(self.cameras, str):  # a bare name would be read letter by letter
            raise ValueError(f"cameras must be a list of camera names, e.g. [{self.cameras!r}], got {self.cameras!r}")
        self.cameras = tuple(self.cameras)
        unknown = [c for c in self.cameras if c not in KNOWN_CAMERAS]
        if not self.cameras or unknown or len(set(self.cameras)) != len(self.cameras):
            raise ConfigError(f"cameras must name distinct kitchen cameras of {list(KNOWN_CAMERAS)}, got {list(self.cameras)}")
