"""Registers the Panda embodiment (a light module: no simulator import)."""

from __future__ import annotations

from partflow.hookspecs import hookimpl
from partflow_panda.params import PandaParams


@hookimpl
def partflow_register_backends(registry) -> None:
    registry.add("embodiment", "panda", "partflow_panda.embodiment:PandaEmbodiment", params=PandaParams,
                 description="Franka Panda (pybullet_data's panda.urdf) inserted into PyBullet or MuJoCo scenes, or "
                             "adopting Franka Kitchen's resident Franka: PyBullet IK on a private client (damped least "
                             "squares on the kitchen model when adopted), hand facts measured on the collision meshes")
