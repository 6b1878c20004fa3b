"""Parameters of the ``testscene`` suite (a light module: no simulator import)."""

from __future__ import annotations

import math
from dataclasses import dataclass

MIN_IMAGE_SIDE = 16
MAX_IMAGE_SIDE = 4096
"""Image sides accepted (the offscreen framebuffer is sized to the image)."""
MAX_FRAMES = 1000
"""Most future frames an oracle future renders (each is a full RGB-D render)."""
MAX_SEED = 2**32 - 1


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
        _check_int("num_frames", self.num_frames, 1, MAX_FRAMES, "future frames")
        for key in ("width", "height"):
            _check_int(key, getattr(self, key), MIN_IMAGE_SIDE, MAX_IMAGE_SIDE, "pixels")
        _check_number("fovy_deg", self.fovy_deg, 1.0, 150.0, "degrees (vertical field of view)")
        _check_number("noise_depth_m", self.noise_depth_m, 0.0, 0.1, "metres (std. deviation)")
        _check_number("jitter_pos_m", self.jitter_pos_m, 0.0, 0.05,
                      "metres (larger offsets push the part out of view)")
        _check_number("jitter_yaw_deg", self.jitter_yaw_deg, 0.0, 15.0, "degrees")
        _check_int("seed", self.seed, 0, MAX_SEED, "(a non-negative seed)")


def _check_int(key: str, value: object, low: int, high: int, unit: str) -> None:
    """An integer (not a bool) in [low, high], else a ValueError naming ``key``."""
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ValueError(f"{key} must be an integer in [{low}, {high}] {unit}, got {value!r}")


def _check_number(key: str, value: object, low: float, high: float, unit: str) -> None:
    """A finite number (not a bool) in [low, high], else a ValueError naming ``key``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or \
            not low <= value <= high:
        raise ValueError(f"{key} must be a number in [{low:g}, {high:g}] {unit}, got {value!r}")
