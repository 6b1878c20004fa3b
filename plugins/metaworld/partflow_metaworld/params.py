"""Parameters of the Meta-World suite (a light module: no simulator import)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from partflow.errors import ConfigError

CAMERAS: tuple[str, ...] = ("corner", "corner2", "corner3", "corner4")
"""Meta-World's fixed scene cameras that the suite renders, every one upright (all four are stored upside down in the
model); a scene observes from any of them, whichever ``cameras`` names as its defaults."""

DEFAULT_CAMERAS: tuple[str, ...] = ("corner", "corner2", "corner3")
"""The paper's protocol cameras."""

MAX_PATH_LENGTH = 500
"""Meta-World's episode horizon: ``env.step`` refuses to run past it."""

MIN_IMAGE_SIZE = 16
MAX_IMAGE_SIZE = 4096
MAX_DEPTH_M = 100.0
"""Upper bound of ``max_depth``: the whole Meta-World scene is within a few metres of every camera."""
MAX_MOTION_THRESHOLD_M = 0.5
MAX_MOTION_THRESHOLD_DEG = 90.0

MOCAP_BOXES = ("task", "above-table")


@dataclass
class MetaWorldParams:
    """Rendering, episode and oracle settings of the Meta-World suite."""

    width: int = 320
    """Image width in pixels."""
    height: int = 240
    """Image height in pixels."""
    max_steps: int = 500
    """Episode cap in env steps (Meta-World's own horizon is 500, which is also the upper bound)."""
    cameras: tuple[str, ...] = DEFAULT_CAMERAS
    """The scene's default cameras (what ``partflow eval`` runs unless ``--cameras`` says otherwise), the first one is
    the default of ``partflow plan``/``run``; any of corner, corner2, corner3, corner4. Every one of the four can be
    observed, whichever are listed here."""
    max_depth: float = 10.0
    """Depth beyond this many metres (and background without a geom) is reported as 0 (no measurement)."""
    mocap_box: str = "above-table"
    """The box :meth:`step_mocap` clips hand targets to (and :attr:`mocap_bounds` reports): ``"task"`` is the
    task's own mocap box, the one ``env.step`` clips its 1 cm deltas to (y >= 0.40 on most tasks, which leaves door
    handles swung toward the robot and the near side of parts out of reach); ``"above-table"`` keeps only its floor
    (z), so that the arm's kinematics, checked by the embodiment's IK, bound the hand, as they would for a driver
    that commands the joints. partflow drives the hand in full SE(3) by writing the mocap target, which ``env.step``
    does not allow either."""
    motion_threshold_m: float = 0.003
    """Oracle future: the tracked part counts as moving once it is this far from its start position..."""
    motion_threshold_deg: float = 1.0
    """...or has turned this many degrees."""

    def __post_init__(self) -> None:
        for key, v in (("width", self.width), ("height", self.height)):
            if isinstance(v, bool) or not isinstance(v, int) or not MIN_IMAGE_SIZE <= v <= MAX_IMAGE_SIZE:
                raise ValueError(f"{key} must be an integer number of pixels in {MIN_IMAGE_SIZE}..{MAX_IMAGE_SIZE}, "
                                 f"got {v!r}")
        if isinstance(self.max_steps, bool) or not isinstance(self.max_steps, int) or \
                not 1 <= self.max_steps <= MAX_PATH_LENGTH:
            raise ValueError(f"max_steps must be an integer in 1..{MAX_PATH_LENGTH} (Meta-World's horizon), "
                             f"got {self.max_steps!r}")
        if isinstance(self.cameras, str):  # a bare name would be read letter by letter
            raise ValueError(f"cameras must be a list of camera names, e.g. [{self.cameras!r}], got {self.cameras!r}")
        self.cameras = tuple(self.cameras)
        if not self.cameras:
            raise ValueError(f"cameras must name at least one camera of {list(CAMERAS)}")
        unknown = [c for c in self.cameras if c not in CAMERAS]
        if unknown:
            raise ConfigError(f"cameras: unknown camera(s) {unknown}; the Meta-World cameras this suite renders are "
                              f"{list(CAMERAS)}")
        if len(set(self.cameras)) != len(self.cameras):
            raise ValueError(f"cameras must not repeat a name, got {list(self.cameras)}")
        _check_range("max_depth", self.max_depth, 0.0, MAX_DEPTH_M, "metres", low_open=True)
        if self.mocap_box not in MOCAP_BOXES:
            raise ValueError(f"mocap_box must be one of {list(MOCAP_BOXES)}, got {self.mocap_box!r}")
        _check_range("motion_threshold_m", self.motion_threshold_m, 0.0, MAX_MOTION_THRESHOLD_M, "metres")
        _check_range("motion_threshold_deg", self.motion_threshold_deg, 0.0, MAX_MOTION_THRESHOLD_DEG, "degrees")


def _check_range(key: str, value: object, low: float, high: float, unit: str, *, low_open: bool = False) -> None:
    """A finite number in [low, high] (or (low, high] with ``low_open``), else a ValueError naming ``key``."""
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and \
        (low < value if low_open else low <= value) and value <= high
    if not ok:
        bounds = f"{'(' if low_open else '['}{low:g}, {high:g}]"
        raise ValueError(f"{key} must be a number in {bounds} {unit}, got {value!r}")
