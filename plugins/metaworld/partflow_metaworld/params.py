"""Parameters of the Meta-World suite (a light module: no simulator import)."""

from __future__ import annotations

from dataclasses import dataclass

CAMERAS: tuple[str, ...] = ("corner", "corner2", "corner3", "corner4")
"""Meta-World's fixed scene cameras that the suite can render (all four are stored upside down in the model)."""

MAX_PATH_LENGTH = 500
"""Meta-World's episode horizon: ``env.step`` refuses to run past it."""

MAX_IMAGE_SIZE = 4096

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
    cameras: tuple[str, ...] = ("corner", "corner2", "corner3")
    """Cameras a scene offers, first one is the default; any of corner, corner2, corner3, corner4."""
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
        for key in ("width", "height"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= MAX_IMAGE_SIZE:
                raise ValueError(f"{key} must be an integer number of pixels in 1..{MAX_IMAGE_SIZE}, got {v!r}")
        if isinstance(self.max_steps, bool) or not isinstance(self.max_steps, int) or \
                not 1 <= self.max_steps <= MAX_PATH_LENGTH:
            raise ValueError(f"max_steps must be an integer in 1..{MAX_PATH_LENGTH} (Meta-World's horizon), "
                             f"got {self.max_steps!r}")
        self.cameras = tuple(self.cameras)
        if not self.cameras:
            raise ValueError(f"cameras must name at least one camera of {list(CAMERAS)}")
        unknown = [c for c in self.cameras if c not in CAMERAS]
        if unknown:
            raise ValueError(f"unknown camera(s) {unknown}; Meta-World cameras this suite renders: {list(CAMERAS)}")
        if len(set(self.cameras)) != len(self.cameras):
            raise ValueError(f"cameras must not repeat a name, got {list(self.cameras)}")
        if not (self.max_depth > 0 and self.max_depth < float("inf")):
            raise ValueError(f"max_depth must be a positive finite number of metres, got {self.max_depth!r}")
        if self.mocap_box not in MOCAP_BOXES:
            raise ValueError(f"mocap_box must be one of {list(MOCAP_BOXES)}, got {self.mocap_box!r}")
        if not self.motion_threshold_m >= 0:
            raise ValueError(f"motion_threshold_m must be >= 0 metres, got {self.motion_threshold_m!r}")
        if not self.motion_threshold_deg >= 0:
            raise ValueError(f"motion_threshold_deg must be >= 0 degrees, got {self.motion_threshold_deg!r}")
