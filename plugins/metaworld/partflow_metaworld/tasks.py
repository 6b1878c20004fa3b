"""The paper's 11 Meta-World tasks: env names, task sentences and part definitions (a light module).

Every task names two things:

* the **tracked body**: the rigid MuJoCo body whose motion the task is about (the whole door leaf, the whole faucet lever
  link, the ball...). Its world pose per frame is the oracle's ``part_poses``; its visual geoms are
  :meth:`MetaWorldScene.tracked_geom_ids`. Tracking the whole rigid body is far more robust than tracking a small sub-part.
* the **grasped (or touched) sub-part**: the visual geoms of the tracked body that the end effector must hold or push
  (the door handle, the button cap, the lever end...). These are :meth:`MetaWorldScene.part_ids`, the ground-truth mask a
  segmenter should return.

``grasp`` selects the sub-part among the tracked body's visual geoms (group <= 2; collision geoms are never rendered):
a tuple of geom names, ``"all"`` (every visual geom of the body) or ``"farthest"`` (the visual geom whose centre is
farthest from the body origin, e.g. the end of a lever).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class TaskSpec:
    """One task of the suite."""

    name: str
    """The suite's task name (``door-open``)."""
    env_name: str
    """Meta-World's v3 environment name (``door-open-v3``)."""
    sentence: str
    """The task sentence handed to the segmenter and the video generator."""
    tracked_body: str
    """The rigid body whose motion is followed."""
    grasp: tuple[str, ...] | str
    """The grasped/touched sub-part: geom names of ``tracked_body``, ``"all"`` or ``"farthest"``."""


def _spec(name: str, sentence: str, tracked_body: str, grasp: tuple[str, ...] | str) -> TaskSpec:
    return TaskSpec(name, f"{name}-v3", sentence, tracked_body, grasp)


TASKS: dict[str, TaskSpec] = {s.name: s for s in (
    _spec("door-open", "open the door", "door_link", ("handle",)),
    _spec("door-close", "close the door", "door_link", ("handle",)),
    _spec("basketball", "put the basketball into the hoop", "basketball", "all"),
    _spec("shelf-place", "put the block on the shelf", "obj", "all"),
    _spec("button-press", "press the button", "button", ("btnGeom",)),
    _spec("button-press-topdown", "press the button from the top", "button", ("btnGeom",)),
    _spec("faucet-close", "close the faucet", "faucet_link2", "farthest"),
    _spec("faucet-open", "open the faucet", "faucet_link2", "farthest"),
    _spec("handle-press", "press the handle down", "handle_link", "farthest"),
    _spec("hammer", "hammer the nail into the block", "hammer", ("HammerHandle",)),
    _spec("assembly", "put the nut onto the peg", "asmbly_peg", ("WrenchHandle",)),
)}
"""The paper's 11 tasks, in the paper's order."""
