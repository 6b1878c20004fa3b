"""The backend registry that plugins fill, and the specs it holds."""

from __future__ import annotations

import difflib
import importlib
import importlib.metadata
from dataclasses import dataclass, field
from typing import Any

from partflow.errors import PluginError, UnknownBackendError
from partflow.interfaces import ROLES, Backend
from partflow.params import build_params, param_fields


@dataclass
class BackendSpec:
    """A named backend of a role: where its class lives, its parameter dataclass, who provided it."""

    role: str
    name: str
    target: str | type
    params: type | None = None
    description: str = ""
    oracle: bool = False
    plugin: str = ""
    distribution: str = ""
    _cls: type | None = field(default=None, repr=False)

    def load_class(self) -> type:
        """Import the backend class (this is where a plugin's heavy imports happen)."""
        if self._cls is not None:
            return self._cls
        if isinstance(self.target, type):
            cls = self.target
        else:
            module_name, _, attr = self.target.partition(":")
            try:
                cls = getattr(importlib.import_module(module_name), attr)
            except Exception as exc:  # noqa: BLE001 - any import failure of a plugin is reported the same way
                raise PluginError(
                    f"{self.role} '{self.name}' (from {self.distribution or self.plugin}) failed to import "
                    f"{self.target}: {type(exc).__name__}: {exc}") from exc
        if not (isinstance(cls, type) and issubclass(cls, Backend) and cls.role == self.role):
            raise PluginError(f"{self.role} '{self.name}': {self.target} is not a {self.role} backend class")
        self._cls = cls
        return cls

    def build(self, params: dict[str, Any] | None = None) -> Backend:
        """Validate ``params`` against the backend's dataclass and construct the backend."""
        values = build_params(f"{self.role} '{self.name}'", self.params, dict(params or {}))
        cls = self.load_class()
        try:
            backend = cls(values)
        except Exception as exc:  # noqa: BLE001 - surface plugin failures with their origin
            raise PluginError(f"{self.role} '{self.name}' (from {self.distribution or self.plugin}) raised while "
                              f"being built: {type(exc).__name__}: {exc}") from exc
        backend.backend_name = self.name
        backend.backend_distribution = self.provenance
        return backend

    @property
    def version(self) -> str:
        """The installed version of the providing distribution ('' for a backend registered without one)."""
        if not self.distribution:
            return ""
        try:
            return importlib.metadata.version(self.distribution)
        except importlib.metadata.PackageNotFoundError:
            return ""

    @property
    def provenance(self) -> str:
        """``distribution version`` (or the plugin's name when no distribution provided it)."""
        return " ".join(x for x in (self.distribution or self.plugin, self.version) if x)

    def describe(self) -> dict[str, Any]:
        return {
            "role": self.role,
            "name": self.name,
            "distribution": self.distribution,
            "version": self.version,
            "plugin": self.plugin,
            "oracle": self.oracle,
            "description": self.description,
            "parameters": sorted(param_fields(self.params)),
        }


class BackendRegistry:
    """Role -> name -> :class:`BackendSpec`. Plugins add to it from their ``partflow_register_backends`` hook."""

    def __init__(self) -> None:
        self._specs: dict[str, dict[str, BackendSpec]] = {role: {} for role in ROLES}
        self._origin: tuple[str, str] = ("", "")  # (plugin, distribution) of the hook being called

    def add(self, role: str, name: str, target: str | type, *, params: type | None = None, description: str = "",
            oracle: bool = False) -> None:
        """Register backend ``name`` of ``role``; ``target`` is the class or a lazy ``"module:Class"`` string."""
        if role not in self._specs:
            raise PluginError(f"unknown role {role!r}; roles are {', '.join(ROLES)}")
        if name in self._specs[role]:
            other = self._specs[role][name]
            raise PluginError(f"{role} '{name}' is already registered by {other.distribution or other.plugin}")
        plugin, distribution = self._origin
        self._specs[role][name] = BackendSpec(role, name, target, params, description, oracle, plugin, distribution)

    def get(self, role: str, name: str) -> BackendSpec:
        """The spec of ``role``/``name``; an unknown name is an error that lists the known ones."""
        if role not in self._specs:
            raise UnknownBackendError(f"unknown role {role!r}; roles are {', '.join(ROLES)}")
        try:
            return self._specs[role][name]
        except KeyError:
            known = sorted(self._specs[role])
            hint = difflib.get_close_matches(name, known, n=1)
            extra = f" Did you mean '{hint[0]}'?" if hint else ""
            raise UnknownBackendError(
                f"unknown {role} '{name}'. Known {role} backends: {', '.join(known) or '(none installed)'}.{extra}"
            ) from None

    def names(self, role: str) -> list[str]:
        return sorted(self._specs[role])

    def specs(self) -> list[BackendSpec]:
        return [spec for role in ROLES for _, spec in sorted(self._specs[role].items())]

    def by_role(self) -> dict[str, list[dict[str, Any]]]:
        """Every role (also the empty ones) with its backends described, for ``partflow backends --json``."""
        return {role: [self._specs[role][n].describe() for n in sorted(self._specs[role])] for role in ROLES}
