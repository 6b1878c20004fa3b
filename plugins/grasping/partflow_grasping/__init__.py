"""partflow grasp detection plugin: antipodal grasps (GPD style) and push contacts on part point clouds.

Importing this package is cheap; open3d and python-fcl are loaded by :mod:`partflow_grasping.antipodal` only.
"""

from __future__ import annotations

__version__ = "0.1.0"
