"""Registers the antipodal grasp detector. Cheap to import: open3d and fcl are imported by the backend module only."""

from __future__ import annotations

from partflow.hookspecs import hookimpl
from partflow_grasping.params import AntipodalParams


@hookimpl
def partflow_register_backends(registry) -> None:
    """Add the ``antipodal`` grasp detector."""
    registry.add("grasp_detector", "antipodal", "partflow_grasping.antipodal:AntipodalGraspDetector",
                 params=AntipodalParams,
                 description="GPD-style antipodal grasps on the part cloud (open3d normals, fcl collision check "
                             "against the voxelised scene); contact poses for short pushes into the part's surface")
