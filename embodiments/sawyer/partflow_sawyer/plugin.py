"""Registers the Sawyer embodiment."""

from __future__ import annotations

from partflow.hookspecs import hookimpl
from partflow_sawyer.params import SawyerParams


@hookimpl
def partflow_register_backends(registry) -> None:
    registry.add("embodiment", "sawyer", "partflow_sawyer.embodiment:SawyerEmbodiment", params=SawyerParams,
                 description="Rethink Sawyer + two-finger gripper (MuJoCo): adopts Meta-World's Sawyer, inserts "
                             "Meta-World's model into other MuJoCo scenes (tabletop); DLS IK on its 7 joints, full "
                             "SE(3) execution through the hand's mocap weld")
