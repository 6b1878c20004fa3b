"""partflow suite plugin for Meta-World (v3): the paper's 11 tasks, robot-less RGBD, ground-truth parts and oracle futures.

Importing this package is cheap: MuJoCo and Meta-World are imported only by :mod:`partflow_metaworld.suite`.
"""

from partflow_metaworld.params import MetaWorldParams
from partflow_metaworld.tasks import TASKS, TaskSpec

__all__ = ["MetaWorldParams", "TASKS", "TaskSpec"]
