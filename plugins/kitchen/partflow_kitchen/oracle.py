"""The kitchen's oracle future: the task's joint driven from where it is to its goal, rendered robot-less.

No robot and no physics: each frame is the current state with the task joint (and the joints coupled to it) set
along a straight line in joint space, so the handle slides, swings or turns exactly along its own joint. This is
the suite's scripted, robot-less demonstration too (``partflow record --suite kitchen``).
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np

from partflow.errors import InputError
from partflow.interfaces import check_oracle_request

ORACLE_OPTIONS = ("spacing",)
"""Keyword options :func:`joint_drive` accepts (``spacing``: ``motion`` or ``uniform``; the same here, since the
drive starts moving at its first step)."""

SOURCE = "scripted joint drive"
"""The source the future's frames are labelled with (recorded clips read ``scripted joint drive (oracle)``)."""


def check_options(num_frames: object, options: dict[str, Any]) -> int:
    """``num_frames`` as an int, after checking it and the options (InputError names the bad one)."""
    n = check_oracle_request(num_frames, options, ORACLE_OPTIONS)
    if options.get("spacing", "motion") not in ("motion", "uniform"):
        raise InputError(f"spacing must be 'motion' or 'uniform', got {options['spacing']!r}")
    return n


def joint_values(start: float, goal: float, num_frames: int) -> np.ndarray:
    """The task joint per frame: frame 0 at ``start``, frames 1..N evenly spaced up to ``goal`` (included)."""
    return np.concatenate([[start], np.linspace(start, goal, num_frames + 1)[1:]])


def body_pose(data: mujoco.MjData, body: int) -> np.ndarray:
    """World pose (4x4) of ``body`` in ``data``."""
    pose = np.eye(4)
    pose[:3, :3] = data.xmat[body].reshape(3, 3)
    pose[:3, 3] = data.xpos[body]
    return pose
