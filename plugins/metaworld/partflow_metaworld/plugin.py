"""Entry point of the ``partflow-metaworld`` distribution (group ``partflow``). Cheap to import: no simulator here."""

from __future__ import annotations

from typing import TYPE_CHECKING

from partflow.hookspecs import hookimpl
from partflow_metaworld.params import MetaWorldParams

if TYPE_CHECKING:
    from partflow.registry import BackendRegistry


@hookimpl
def partflow_register_backends(registry: BackendRegistry) -> None:
    """Register the ``metaworld`` suite."""
    registry.add(
        "suite", "metaworld", "partflow_metaworld.suite:MetaWorldSuite", params=MetaWorldParams,
        description="Meta-World v3 (MuJoCo 3.3.0): the paper's 11 tasks with a seeded reset, upright robot-less RGBD "
                    "from corner/corner2/corner3 (and corner4 when named), ground-truth part masks, Meta-World's "
                    "success flag, mocap SE(3) stepping for embodiments, and an oracle future from the scripted expert.")
