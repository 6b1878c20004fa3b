"""Parameters of the ``testscene`` suite (a light module: no simulator import)."""

from __future__ import annotations

import math
from dataclasses import dataclass

MAX_IMAGE_SIDE = 4096
"""Largest image side accepted (the offscreen framebuffer is sized to the image)."""


@dataclass
class TestSceneParams:
    """Settings of the ``testscene`` suite.

    ``num_frames`` is the default number of future frames (frames 1..N after the current frame 0) of
    :meth:`TestScene.oracle_future` and :meth:`TestScene.ground_truth_motion`. ``noise_depth_m`` is the standard
    deviation of Gaussian noise added to every valid depth pixel (0 renders exact depth). ``jitter_pos_m`` and
    ``jitter_yaw_deg`` bound the seeded random offset of the part's start pose (uniform in +-bound; the vertical offset
    is half of ``jitter_pos_m``). ``seed`` is the seed a freshly made scene is reset with.
    """

    __test__ = False  # not a pytest test class, despite its name

    num_frames: int = 8
    width: int = 320
    height: int = 240
    fovy_deg: float = 45.0
    noise_depth_m: float = 0.0
    jitter_pos_m: float = 0.02
    jitter_yaw_deg: float = 5.0
    seed: int = 0

    def __post_init__(self) -> None:
        if not isinstance(self.num_frames, int) or isinstance(self.num_frames, bool) or self.num_frames < 1:
            raise ValueError(f"num_frames must be an integer >= 1 (future frames), got {self.num_frames!r}")
        for key in ("width", "height"):
            v = getattr(self, key)
            if not isinstance(v, int) or isinstance(v, bool) or not 16 <= v <= MAX_IMAGE_SIDE:
                raise ValueError(f"{key} must be an integer number of pixels in [16, {MAX_IMAGE_SIDE}], got {v!r}")
        if not (math.isfinite(self.fovy_deg) and 1.0 <= self.fovy_deg <= 150.0):
            raise ValueError(f"fovy_deg must be a vertical field of view in [1, 150] degrees, got {self.fovy_deg!r}")
        if not (math.isfinite(self.noise_depth_m) and 0.0 <= self.noise_depth_m <= 0.1):
            raise ValueError(f"noise_depth_m must be a std. deviation in [0, 0.1] m, got {self.noise_depth_m!r}")
        if not (math.isfinite(self.jitter_pos_m) and 0.0 <= self.jitter_pos_m <= 0.05):
            raise ValueError(f"jitter_pos_m must be in [0, 0.05] metres (larger offsets push the part out of view), "
                             f"got {self.jitter_pos_m!r}")
        if not (math.isfinite(self.jitter_yaw_deg) and 0.0 <= self.jitter_yaw_deg <= 15.0):
            raise ValueError(f"jitter_yaw_deg must be in [0, 15] degrees, got {self.jitter_yaw_deg!r}")
        if not isinstance(self.seed, int) or isinstance(self.seed, bool) or self.seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {self.seed!r}")
