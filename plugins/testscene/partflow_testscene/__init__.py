"""partflow-testscene: a small MuJoCo suite whose part moves along a known motion, for testing partflow end to end.

Importing the package is cheap; :mod:`partflow_testscene.scene` and :mod:`partflow_testscene.suite` load MuJoCo.
"""

from partflow_testscene.params import TestSceneParams

__all__ = ["TestSceneParams"]
__version__ = "0.1.0"
