"""partflow suite plugin for Franka Kitchen: the paper's five tasks on gymnasium-robotics' kitchen model, robot-less
RGBD from two suite cameras, ground-truth handle parts, a joint-driven oracle future, and the resident Franka.

Importing this package is cheap: MuJoCo is imported only by :mod:`partflow_kitchen.suite` and the modules it uses.
"""

from partflow_kitchen.params import KitchenParams
from partflow_kitchen.tasks import TASKS, TaskSpec

__all__ = ["KitchenParams", "TASKS", "TaskSpec"]
