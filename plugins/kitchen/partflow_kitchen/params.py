"""Parameters of the kitchen suite (a light module: no simulator import)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from partflow.errors import ConfigError

CAMERAS: tuple[str, ...] = ("front-left", "left")
"""The suite's two free cameras (defined in :mod:`partflow_kitchen.model`); each sees the five tasks' handles."""

MIN_IMAGE_SIZE = 16
MAX_IMAGE_SIZE = 2048
MAX_STEPS = 2000
MAX_DEPTH_M = 100.0
MAX_PERTURB_RAD = 0.5


@dataclass
class KitchenParams:
    """Rendering, episode and reset settings of the kitchen suite."""

    width: int = 320
    """Image width in pixels."""
    height: int = 240
    """Image height in pixels."""
    max_steps: int = 500
    """Episode cap in control steps of 0.08 s (gymnasium's FrankaKitchen-v1 stops at 280; partflow's execution moves
    about a centimetre a step and replans, so the cap is the one of the Meta-World suite)."""
    cameras: tuple[str, ...] = CAMERAS
    """The scene's default cameras (what ``partflow eval`` runs); the first is the default of ``plan``/``run``."""
    max_depth: float = 10.0
    """Depth beyond this many metres (and background) is reported as 0 (no measurement)."""
    joint_perturbation: float = 0.1
    """Seeded resets add a uniform offset in +-this many radians to each of the seven arm joints of the model's
    keyframe (seed 0 included), so that every episode starts from its own robot pose; the kitchen's parts start
    at the keyframe (closed, off)."""

    def __post_init__(self) -> None:
        for key, v in (("width", self.width), ("height", self.height)):
            if isinstance(v, bool) or not isinstance(v, int) or not MIN_IMAGE_SIZE <= v <= MAX_IMAGE_SIZE:
                raise ValueError(f"{key} must be an integer number of pixels in {MIN_IMAGE_SIZE}..{MAX_IMAGE_SIZE}, "
                                 f"got {v!r}")
        if isinstance(self.max_steps, bool) or not isinstance(self.max_steps, int) or \
                not 1 <= self.max_steps <= MAX_STEPS:
            raise ValueError(f"max_steps must be an integer in 1..{MAX_STEPS}, got {self.max_steps!r}")
        if isinstance(self.cameras, str):  # a bare name would be read letter by letter
            raise ValueError(f"cameras must be a list of camera names, e.g. [{self.cameras!r}], got {self.cameras!r}")
        self.cameras = tuple(self.cameras)
        if not self.cameras:
            raise ValueError(f"cameras must name at least one camera of {list(CAMERAS)}")
        unknown = [c for c in self.cameras if c not in CAMERAS]
        if unknown:
            raise ConfigError(f"cameras: unknown camera(s) {unknown}; the kitchen cameras are {list(CAMERAS)}")
        if len(set(self.cameras)) != len(self.cameras):
            raise ValueError(f"cameras must not repeat a name, got {list(self.cameras)}")
        _check_range("max_depth", self.max_depth, 0.0, MAX_DEPTH_M, "metres", low_open=True)
        _check_range("joint_perturbation", self.joint_perturbation, 0.0, MAX_PERTURB_RAD, "radians")


def _check_range(key: str, value: object, low: float, high: float, unit: str, *, low_open: bool = False) -> None:
    """A finite number in [low, high] (or (low, high] with ``low_open``), else a ValueError naming ``key``."""
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and \
        (low < value if low_open else low <= value) and value <= high
    if not ok:
        bounds = f"{'(' if low_open else '['}{low:g}, {high:g}]"
        raise ValueError(f"{key} must be a number in {bounds} {unit}, got {value!r}")
