"""Finding plugins: pluggy over the ``partflow`` entry-point group, tolerant of broken plugins.

Built-in backends live in their own distributions under ``plugins/`` and ``embodiments/`` and register through the same
entry points as any outside package. A plugin that fails to import or to register is recorded in
:attr:`PluginSet.failures` (name and error) and the others load normally. Setting ``PARTFLOW_DISABLE_PLUGIN_AUTOLOAD=1``
turns entry-point loading off (as ``PYTEST_DISABLE_PLUGIN_AUTOLOAD`` does for pytest), for clean tests.
"""

from __future__ import annotations

import importlib.metadata
import os
from dataclasses import dataclass, field
from types import ModuleType
from typing import Any

import pluggy

from partflow import hookspecs
from partflow.registry import BackendRegistry

AUTOLOAD_ENV = "PARTFLOW_DISABLE_PLUGIN_AUTOLOAD"
ENTRY_POINT_GROUP = "partflow"


@dataclass
class PluginFailure:
    """A plugin that could not be used, and why."""

    plugin: str
    distribution: str
    error: str

    def __str__(self) -> str:
        return f"plugin '{self.plugin}' ({self.distribution or 'no distribution'}) failed: {self.error}"


@dataclass
class PluginSet:
    """The plugin manager, the registry its plugins filled, and the plugins that failed."""

    manager: pluggy.PluginManager
    registry: BackendRegistry
    failures: list[PluginFailure] = field(default_factory=list)


def autoload_disabled() -> bool:
    return os.environ.get(AUTOLOAD_ENV, "").strip().lower() not in ("", "0", "false", "no")


def load_plugins(extra: list[ModuleType | Any] | None = None, *, autoload: bool | None = None) -> PluginSet:
    """Load entry-point plugins (unless disabled) plus ``extra`` plugin objects, and fill a registry from them."""
    manager = pluggy.PluginManager(hookspecs.PROJECT)
    manager.add_hookspecs(hookspecs)
    failures: list[PluginFailure] = []
    distributions: dict[str, str] = {}

    if autoload is None:
        autoload = not autoload_disabled()
    if autoload:
        for ep in sorted(importlib.metadata.entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name):
            dist = ep.dist.name if ep.dist is not None else ""
            if manager.has_plugin(ep.name):
                continue  # the same distribution seen twice on sys.path
            try:
                module = ep.load()
                manager.register(module, name=ep.name)
            except Exception as exc:  # noqa: BLE001 - a broken plugin must not break the others
                failures.append(PluginFailure(ep.name, dist, f"{type(exc).__name__}: {exc}"))
                continue
            distributions[ep.name] = dist
    for plugin in extra or []:
        name = getattr(plugin, "__name__", None) or type(plugin).__name__
        try:
            manager.register(plugin, name=name)
        except Exception as exc:  # noqa: BLE001
            failures.append(PluginFailure(name, "", f"{type(exc).__name__}: {exc}"))

    registry = BackendRegistry()
    for impl in manager.hook.partflow_register_backends.get_hookimpls():
        registry._origin = (impl.plugin_name, distributions.get(impl.plugin_name, ""))
        try:
            impl.function(registry=registry)
        except Exception as exc:  # noqa: BLE001
            failures.append(PluginFailure(impl.plugin_name, registry._origin[1], f"{type(exc).__name__}: {exc}"))
    registry._origin = ("", "")
    return PluginSet(manager, registry, failures)
