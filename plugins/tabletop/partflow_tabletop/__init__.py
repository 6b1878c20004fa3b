"""partflow suite plugin: tabletop tasks (open-drawer, pick-place, pour, open-door) in PyBullet and MuJoCo.

Importing this package is cheap: the simulators are imported only when a scene is built.
"""

from partflow_tabletop.params import TabletopParams

__all__ = ["TabletopParams"]
