"""Registers the floating gripper with partflow."""

from __future__ import annotations

from partflow.hookspecs import hookimpl
from partflow_example_embodiment.params import FloatingGripperParams


@hookimpl
def partflow_register_backends(registry) -> None:
    registry.add("embodiment", "floating-gripper", "partflow_example_embodiment.floating:FloatingGripper",
                 params=FloatingGripperParams, description="example plugin: a free-floating parallel-jaw gripper")
