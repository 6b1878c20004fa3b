"""Registers the OMPL motion planner. Cheap to import: ompl is imported by the backend when it plans."""

from __future__ import annotations

from partflow.hookspecs import hookimpl
from partflow_ompl.params import RRTConnectParams


@hookimpl
def partflow_register_backends(registry) -> None:
    registry.add("motion_planner", "ompl-rrtconnect", "partflow_ompl.rrtconnect:RRTConnectPlanner",
                 params=RRTConnectParams,
                 description="OMPL RRTConnect in joint space against the host's collision query, then shortcut and "
                             "smoothed by OMPL's path simplifier (seeded: reproducible)")
