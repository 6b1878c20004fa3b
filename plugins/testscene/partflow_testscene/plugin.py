"""partflow plugin entry point of ``partflow-testscene`` (cheap to import: MuJoCo is loaded only with the suite)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from partflow.hookspecs import hookimpl
from partflow_testscene.params import TestSceneParams

if TYPE_CHECKING:
    from partflow.registry import BackendRegistry


@hookimpl
def partflow_register_backends(registry: BackendRegistry) -> None:
    """Register the ``testscene`` suite."""
    registry.add("suite", "testscene", "partflow_testscene.suite:TestSceneSuite", params=TestSceneParams,
                 description="MuJoCo test scene: a textured part that swings (hinge), slides (slide) or lifts and "
                             "turns (lift) along a known motion; RGB-D + segmentation, oracle futures with part poses")
