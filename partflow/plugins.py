"""Finding plugins: pluggy over the ``partflow`` entry-point group, tolerant of broken plugins.

Built-in backends live in their own distributions under ``plugins/`` and ``embodiments/`` and register through the same
entry points as any outside package. Setting ``PARTFLOW_DISABLE_PLUGIN_AUTOLOAD=1`` turns entry-point loading off (as
``PYTEST_DISABLE_PLUGIN_AUTOLOAD`` does for pytest), for clean tests.

What goes wrong is reported in :attr:`PluginSet.failures` and costs as little as possible:

- a plugin that fails to import is skipped; the others load normally;
- two distributions declaring the same entry-point name are both loaded, as ``distribution:name`` pluggy plugins, and
  the clash is reported naming both (no distribution is silently skipped);
- a bad :meth:`~partflow.registry.BackendRegistry.add` drops only that backend, and the hook goes on;
- a hook that raises keeps the backends it registered before raising and loses the ones it had not reached yet;
- a backend name that several distributions register is kept for each under ``distribution:name`` and the bare name
  picks none of them (see :mod:`partflow.registry`); :meth:`PluginSet.conflict_warnings` words these for the CLI.
"""

from __future__ import annotations

import importlib.metadata
import os
from dataclasses import dataclass, field
from types import ModuleType
from typing import Any

import pluggy

from partflow import hookspecs
from partflow.registry import QUALIFIER, BackendRegistry, normalize_distribution

AUTOLOAD_ENV = "PARTFLOW_DISABLE_PLUGIN_AUTOLOAD"
ENTRY_POINT_GROUP = "partflow"


@dataclass
class PluginFailure:
    """A plugin that could not be used (fully), and why."""

    plugin: str
    distribution: str
    error: str

    def __str__(self) -> str:
        return f"plugin '{self.plugin}' ({self.distribution or 'no distribution'}): {self.error}"


@dataclass
class PluginSet:
    """The plugin manager, the registry its plugins filled, and the plugins that failed."""

    manager: pluggy.PluginManager
    registry: BackendRegistry
    failures: list[PluginFailure] = field(default_factory=list)

    def conflict_warnings(self) -> list[str]:
        """One line per backend name that several distributions registered, saying how to pick one."""
        return [str(self.registry.conflict_error(c["role"], c["name"])) for c in self.registry.conflicts()]


@dataclass(frozen=True)
class _Entry:
    """An entry point to load, the pluggy name it gets and the distribution that declared it."""

    plugin_name: str
    entry_point: Any  # importlib.metadata.EntryPoint
    distribution: str
    version: str


def autoload_disabled() -> bool:
    return os.environ.get(AUTOLOAD_ENV, "").strip().lower() not in ("", "0", "false", "no")


def _entries(failures: list[PluginFailure]) -> list[_Entry]:
    """The group's entry points with their pluggy names: the entry-point name, or ``distribution:name`` for each of
    several distributions that declare the same entry-point name (a clash, reported in ``failures``)."""
    by_name: dict[str, dict[str, _Entry]] = {}
    for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        dist = ep.dist
        name, version = (dist.name, dist.version) if dist is not None else ("", "")
        key = normalize_distribution(name) if name else ep.value
        # the same distribution seen twice on sys.path: the first one wins, as it does for imports
        by_name.setdefault(ep.name, {}).setdefault(key, _Entry(ep.name, ep, name, version))
    entries = []
    for ep_name, found in sorted(by_name.items()):
        group = sorted(found.values(), key=lambda e: (e.distribution, e.entry_point.value))
        if len(group) == 1:
            entries.extend(group)
            continue
        qualified = [f"{e.distribution or e.entry_point.value}{QUALIFIER}{ep_name}" for e in group]
        dists = [e.distribution or "no distribution" for e in group]
        failures.append(PluginFailure(ep_name, ", ".join(dists), (
            f"entry point '{ep_name}' of group '{ENTRY_POINT_GROUP}' is declared by {len(group)} distributions "
            f"({', '.join(dists)}); each is loaded, as {', '.join(qualified)}: rename the entry point in one of "
            "their pyproject.toml files")))
        entries.extend(_Entry(q, e.entry_point, e.distribution, e.version) for q, e in zip(qualified, group))
    return entries


def load_plugins(extra: list[ModuleType | Any] | None = None, *, autoload: bool | None = None) -> PluginSet:
    """Load entry-point plugins (unless disabled) plus ``extra`` plugin objects, and fill a registry from them."""
    manager = pluggy.PluginManager(hookspecs.PROJECT)
    manager.add_hookspecs(hookspecs)
    failures: list[PluginFailure] = []
    origins: dict[str, tuple[str, str]] = {}  # pluggy name -> (distribution, version)

    if autoload is None:
        autoload = not autoload_disabled()
    for entry in _entries(failures) if autoload else []:
        try:
            manager.register(entry.entry_point.load(), name=entry.plugin_name)
        except Exception as exc:  # noqa: BLE001 - a broken plugin must not break the others
            failures.append(PluginFailure(entry.plugin_name, entry.distribution,
                                          f"failed to load: {type(exc).__name__}: {exc}"))
            continue
        origins[entry.plugin_name] = (entry.distribution, entry.version)
    for plugin in extra or []:
        name = getattr(plugin, "__name__", None) or type(plugin).__name__
        try:
            manager.register(plugin, name=name)
        except Exception as exc:  # noqa: BLE001
            failures.append(PluginFailure(name, "", f"failed to load: {type(exc).__name__}: {exc}"))

    registry = BackendRegistry()
    for impl in manager.hook.partflow_register_backends.get_hookimpls():
        distribution, version = origins.get(impl.plugin_name, ("", ""))
        seen = len(registry.problems)
        before = {s.qualified_name for s in registry.specs()}
        with registry.registering(impl.plugin_name, distribution, version):
            try:
                impl.function(*[{"registry": registry}[arg] for arg in impl.argnames])
            except Exception as exc:  # noqa: BLE001
                kept = sorted(f"{s.role} '{s.name}'" for s in registry.specs() if s.qualified_name not in before)
                failures.append(PluginFailure(impl.plugin_name, distribution, (
                    f"raised while registering its backends: {type(exc).__name__}: {exc}; kept what it registered "
                    f"before that: {', '.join(kept) or 'nothing'}")))
        failures.extend(PluginFailure(p.plugin, p.distribution, f"backend dropped: {p.message}")
                        for p in registry.problems[seen:])
    return PluginSet(manager, registry, failures)
