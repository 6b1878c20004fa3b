"""The whole plugin contract of partflow (pluggy, entry-point group ``partflow``).

A plugin package declares, in its ``pyproject.toml``::

    [project.entry-points.partflow]
    my_plugin = "my_package.plugin"

and the module ``my_package.plugin`` implements the hook below::

    from partflow.hookspecs import hookimpl

    @hookimpl
    def partflow_register_backends(registry):
        registry.add("tracker", "my-tracker", "my_package.tracker:MyTracker", params=MyTrackerParams,
                     description="what it does")

The module must be cheap to import: the backend class is named by a ``"module:attr"`` string and imported only when
the backend is built, so torch or a simulator is loaded only by the runs that use it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import pluggy

if TYPE_CHECKING:
    from partflow.registry import BackendRegistry

PROJECT = "partflow"
hookspec = pluggy.HookspecMarker(PROJECT)
hookimpl = pluggy.HookimplMarker(PROJECT)


@hookspec
def partflow_register_backends(registry: BackendRegistry) -> None:
    """Add this plugin's backends (of any role) to ``registry`` with :meth:`BackendRegistry.add`."""
