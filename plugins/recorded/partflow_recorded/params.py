"""Parameters of the file-reading backends (a light module: nothing is read here)."""

from __future__ import annotations

from dataclasses import dataclass

from partflow.params import check_fields, nonnegative


@dataclass
class RecordedParams:
    """Where the recorded video is and which of its frames make the future."""

    path: str = ""
    """The video file (required): a ``partflow record`` clip (.h5) or an npz/HDF5 file with the video fields."""
    num_frames: int = nonnegative(0, hi=1000)
    """Future frames N of the plan: frames first_frame..last subsampled evenly to N+1 (0: every frame)."""
    first_frame: int = nonnegative(0, hi=100_000)
    """The video frame that shows the observed scene (frame 0 of the plan): idle frames before it are dropped."""
    use_masks: bool = True
    """Hand the video's per-frame part masks (when it has them) to the tracker and the planner's lost-track fallback."""
    max_frame0_rgb_diff: float = nonnegative(12.0, hi=255)
    """Mean absolute colour difference (0-255) between the video's frame 0 and the observation above which a warning
    says the video may not start where the observation is."""
    max_frame0_depth_diff_m: float = nonnegative(0.02)
    """The same for the median absolute depth difference on pixels valid in both, metres."""

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass
class FileMaskParams:
    """The observation file whose part mask is returned."""

    path: str = ""
    """The observation file (npz or HDF5) holding ``part_mask``; partflow plan --observation sets it."""

    def __post_init__(self) -> None:
        check_fields(self)
