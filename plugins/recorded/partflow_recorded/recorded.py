"""The ``recorded`` video generator: the future is an RGBD video read from disk, not generated.

For planning from a team's own recording (a person opening the drawer in front of the robot's calibrated camera) or
from a clip of ``partflow record``. The video must be seen from the observation's camera: same image size and
intrinsics (an error otherwise); a camera pose or a frame 0 that differs from the observation is a warning
(:class:`RecordedVideoWarning`, also kept in the video's ``info``). The video is not marked oracle and carries no part
poses, whatever made it; its ``source`` names the file and what the file says made its frames.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np

from partflow.errors import ConfigError, InputFileError
from partflow.geometry.rigid import rotation_angle_deg
from partflow.interfaces import VideoGenerator
from partflow.types import Observation, PartMask, RGBDVideo
from partflow.video_files import VideoFile, read_video_file
from partflow_recorded.params import RecordedParams

INTRINSICS_TOLERANCE_PX = 0.5
"""Focal lengths and principal points of the video and the observation may differ by this many pixels."""
POSE_TOLERANCE_M = 0.01
POSE_TOLERANCE_DEG = 1.0


class RecordedVideoWarning(UserWarning):
    """The recorded video may not show the observed scene (its camera pose or frame 0 differs from the observation)."""


class RecordedVideoGenerator(VideoGenerator):
    """The future from a recorded RGBD video file (params: :class:`RecordedParams`)."""

    def __init__(self, params: RecordedParams | None = None) -> None:
        super().__init__(params or RecordedParams())

    def generate(self, observation: Observation, task: str, mask: PartMask) -> RGBDVideo:
        p: RecordedParams = self.params
        if not p.path:
            raise ConfigError("video_generator 'recorded' needs the video file: set path, e.g. --set "
                              "video_generator.path=demo.h5 (a partflow record clip, or an npz with the video fields "
                              "of docs/observation-files.md)")
        video = read_video_file(p.path)
        check_camera(video, observation)
        index = frame_indices(video, p.num_frames, p.first_frame)
        notes = frame0_notes(video, index[0], observation, p)
        for note in notes:
            warnings.warn(RecordedVideoWarning(f"video_generator 'recorded': {note}"), stacklevel=2)
        masks = video.masks[index] if p.use_masks and video.masks is not None else None
        made_by = f" (made by: {video.source})" if video.source else ""
        info = {"recorded_path": str(Path(p.path)), "recorded_source": video.source or "unknown",
                "recorded_frames": video.num_frames, "frames_used": [int(i) for i in index],
                "masks_used": masks is not None, "warnings": notes, **({"clip": video.clip} if video.clip else {})}
        return RGBDVideo(rgb=video.rgb[index], depth=video.depth[index], intrinsics=video.intrinsics,
                         world_from_camera=video.world_from_camera, masks=masks,
                         source=f"recorded video {video.path.name}{made_by}", oracle=False, info=info)


def frame_indices(video: VideoFile, num_frames: int, first_frame: int) -> np.ndarray:
    """Frames first_frame..last of ``video``, every one (``num_frames`` 0) or evenly subsampled to num_frames + 1."""
    last = video.num_frames - 1
    if first_frame >= last:
        raise ConfigError(f"video_generator 'recorded': first_frame={first_frame} leaves no future frame in "
                          f"{video.path} (frames 0..{last})")
    available = last - first_frame
    if num_frames == 0:
        return np.arange(first_frame, last + 1)
    if num_frames > available:
        raise ConfigError(f"video_generator 'recorded': num_frames={num_frames} but {video.path} has only {available} "
                          f"frames after frame {first_frame}; use num_frames <= {available} (or 0 for all)")
    return np.round(np.linspace(first_frame, last, num_frames + 1)).astype(int)


def check_camera(video: VideoFile, observation: Observation) -> None:
    """The video must be seen through the observation's camera: same image size and intrinsics."""
    k, o = video.intrinsics, observation.intrinsics
    where = str(video.path)
    if (k.width, k.height) != (o.width, o.height):
        raise InputFileError(where, "rgb", f"frames are {k.width}x{k.height} but the observation is {o.width}x"
                                           f"{o.height}: record the video with the observation's camera and size")
    off = max(abs(k.fx - o.fx), abs(k.fy - o.fy), abs(k.cx - o.cx), abs(k.cy - o.cy))
    if off > INTRINSICS_TOLERANCE_PX:
        raise InputFileError(where, "fx/fy/cx/cy", f"are ({k.fx:.2f}, {k.fy:.2f}, {k.cx:.2f}, {k.cy:.2f}) but the "
                                                   f"observation's are ({o.fx:.2f}, {o.fy:.2f}, {o.cx:.2f}, "
                                                   f"{o.cy:.2f}): the video must come from the same camera")


def frame0_notes(video: VideoFile, first: int, observation: Observation, p: RecordedParams) -> list[str]:
    """Warnings when the video's camera pose or its frame ``first`` differs from the observation (empty: none)."""
    notes = []
    relative = np.linalg.inv(observation.world_from_camera) @ video.world_from_camera
    moved_m, turned = float(np.linalg.norm(relative[:3, 3])), rotation_angle_deg(relative)
    if moved_m > POSE_TOLERANCE_M or turned > POSE_TOLERANCE_DEG:
        notes.append(f"the video's camera pose is {100 * moved_m:.1f} cm / {turned:.1f} deg from the observation's")
    rgb_diff = float(np.mean(np.abs(video.rgb[first].astype(np.int16) - observation.rgb.astype(np.int16))))
    if rgb_diff > p.max_frame0_rgb_diff:
        notes.append(f"frame {first} differs from the observation by {rgb_diff:.1f} grey levels on average (> "
                     f"{p.max_frame0_rgb_diff:g}): does the video start where the observation is? (first_frame)")
    depth0, depth = video.depth[first], observation.depth
    both = (depth0 > 0) & np.isfinite(depth) & (depth > 0)
    if both.any():
        depth_diff = float(np.median(np.abs(depth0[both] - depth[both])))
        if depth_diff > p.max_frame0_depth_diff_m:
            notes.append(f"frame {first}'s depth differs from the observation's by {100 * depth_diff:.1f} cm "
                         f"(median, > {100 * p.max_frame0_depth_diff_m:g} cm)")
    return notes
