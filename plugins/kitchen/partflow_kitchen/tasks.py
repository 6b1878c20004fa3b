"""The paper's five Franka Kitchen tasks: the part to hold, the joint that moves it, and the goal that judges success.

Goals and the threshold follow gymnasium-robotics 1.4.2 (``kitchen_env.OBS_ELEMENT_GOALS`` and ``BONUS_THRESH`` =
0.3): a task succeeds once its joint is within :data:`SUCCESS_THRESHOLD` of the goal. Only the task's own joint is
judged (gymnasium also reads the coupled light and burner joints, which follow through equality constraints). The
hinge cabinet's goal in gymnasium opens the *right* door (``right_hinge_cabinet``, qpos 21) to 1.45 rad while the left
one stays shut, so opening-door is the right door, as the benchmark defines it. (The left door's handle is also out of
the Panda's reach from the kitchen's base: 106 mm off head-on, see embodiments/panda/README.md.)
"""

from __future__ import annotations

from dataclasses import dataclass

SUCCESS_THRESHOLD = 0.3
"""gymnasium-robotics' ``BONUS_THRESH``: |joint - goal| below this (rad, or m for the slide) is success."""


@dataclass(frozen=True)
class TaskSpec:
    """One kitchen task: the handle (visual geoms of ``body`` with ``material``) and its joint's goal."""

    name: str
    """The suite's task key (``sliding-door``)."""
    sentence: str
    """The instruction handed to the segmenter and the video generator."""
    body: str
    """The moving body that carries the handle (tracked as a whole)."""
    material: str
    """The handle's material among the visual geoms of ``body``."""
    joint: str
    """The joint the task moves."""
    goal: float
    """The joint value that counts as done (rad, m for the slide)."""
    site: str
    """The model's site on the handle (a check that the handle geoms found are the right ones)."""


TASKS: dict[str, TaskSpec] = {spec.name: spec for spec in (
    TaskSpec("sliding-door", "slide the cabinet door open", "slidelink", "M_slide_metal", "slide_cabinet", 0.37,
             "slide_site"),
    TaskSpec("turning-light-on", "turn on the light switch", "lightswitchroot", "oven_metal", "light_switch", -0.69,
             "light_site"),
    TaskSpec("opening-door", "open the right door of the hinge cabinet", "hingerightdoor", "M_hinge_metal",
             "right_hinge_cabinet", 1.45, "hinge_site2"),
    TaskSpec("turning-knob", "turn the bottom burner knob", "knob 2", "oven_metal", "knob_Joint_2", -0.88,
             "knob2_site"),
    TaskSpec("opening-microwave", "open the microwave door", "microdoorroot", "micro_metal", "microwave", -0.75,
             "microhandle_site"),
)}
"""Task key -> spec, in the paper's order. The knob is gymnasium's "bottom burner" (knob 2)."""
