"""Entry point of the ``partflow-kitchen`` distribution (group ``partflow``). Cheap to import: no simulator here."""

from __future__ import annotations

from typing import TYPE_CHECKING

from partflow.hookspecs import hookimpl
from partflow_kitchen.params import KitchenParams

if TYPE_CHECKING:
    from partflow.registry import BackendRegistry


@hookimpl
def partflow_register_backends(registry: BackendRegistry) -> None:
    """Register the ``kitchen`` suite."""
    registry.add(
        "suite", "kitchen", "partflow_kitchen.suite:KitchenSuite", params=KitchenParams,
        description="Franka Kitchen (gymnasium-robotics 1.4.2's model, MuJoCo 3.3.0): the paper's five tasks "
                    "(sliding-door, turning-light-on, opening-door, turning-knob, opening-microwave), robot-less "
                    "RGBD from two suite cameras, handle parts found by body and material, success from the task "
                    "joint, an oracle future that drives the part's joint, and the resident Franka to adopt.")
