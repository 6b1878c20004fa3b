"""Parameters of the OpenCV trackers (a light module: no cv2 import)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class LucasKanadeParams:
    """Pyramidal Lucas-Kanade, chained frame to frame, with a forward-backward consistency check."""

    window: int = 21
    """Side of the square search window at each pyramid level, pixels (odd)."""
    levels: int = 3
    """Pyramid levels above the full image."""
    fb_threshold_px: float = 1.0
    """A point whose forward-then-backward track misses its start by more than this is marked lost."""
    max_iterations: int = 30
    epsilon: float = 0.01
    min_eigen_threshold: float = 1e-4
    """OpenCV's minimum eigenvalue of the spatial gradient matrix: below it a point has no texture to follow."""

    def __post_init__(self) -> None:
        if self.window < 3 or self.window % 2 == 0:
            raise ValueError(f"window must be an odd number >= 3, got {self.window}")
        if not 0 <= self.levels <= 8:
            raise ValueError(f"levels must be between 0 and 8, got {self.levels}")
        if self.fb_threshold_px <= 0:
            raise ValueError(f"fb_threshold_px must be positive, got {self.fb_threshold_px}")
        if self.max_iterations < 1 or self.epsilon <= 0:
            raise ValueError("max_iterations must be >= 1 and epsilon > 0")
