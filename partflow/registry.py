"""The backend registry that plugins fill, and the specs it holds.

Names: a backend is registered under a bare name (``lucas-kanade``) by one distribution (or, for a plugin object
handed to :func:`partflow.plugins.load_plugins`, by one plugin). Its qualified name ``distribution:name``
(``partflow-opencv:lucas-kanade``) always picks it. When several distributions register the same bare name of a role,
all of them are kept and none wins: the bare name is a :class:`~partflow.errors.BackendConflictError` that names them,
so the order in which entry points load never decides which backend a config gets.

Registration never aborts a plugin's hook: :meth:`BackendRegistry.add` drops a bad entry (unknown role, malformed
name or target, a name its distribution already registered) and records it in :attr:`BackendRegistry.problems`.
"""

from __future__ import annotations

import dataclasses
import difflib
import importlib
import importlib.metadata
import re
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

from partflow.errors import BackendConflictError, PluginError, UnknownBackendError, backend_label
from partflow.interfaces import ROLES, Backend
from partflow.params import build_params, param_fields

QUALIFIER = ":"  # separates a distribution from a backend name: ``partflow-opencv:lucas-kanade``
_TARGET = re.compile(r"[A-Za-z_][\w.]*:[A-Za-z_][\w.]*")


def normalize_distribution(name: str) -> str:
    """PEP 503 normalization, so ``partflow_opencv:...`` and ``Partflow-OpenCV:...`` name the same distribution."""
    return re.sub(r"[-_.]+", "-", name).lower()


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
    distribution_version: str = ""  # as the entry point's distribution reported it ('' = look it up)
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
                raise PluginError(f"{self.label} failed to import {self.target}: {type(exc).__name__}: {exc}") from exc
        if not (isinstance(cls, type) and issubclass(cls, Backend) and cls.role == self.role):
            raise PluginError(f"{self.label}: {self.target} is not a {self.role} backend class")
        self._cls = cls
        return cls

    def build(self, params: dict[str, Any] | None = None) -> Backend:
        """Validate ``params`` against the backend's dataclass and construct the backend."""
        values = build_params(f"{self.role} '{self.name}'", self.params, dict(params or {}))
        cls = self.load_class()
        try:
            backend = cls(values)
        except Exception as exc:  # noqa: BLE001 - surface plugin failures with their origin
            raise PluginError(f"{self.label} raised while being built: {type(exc).__name__}: {exc}") from exc
        backend.backend_name = self.name
        backend.backend_distribution = self.provenance
        return backend

    @property
    def origin(self) -> str:
        """What qualifies the name: the distribution, or the plugin's name when no distribution provided it."""
        return self.distribution or self.plugin

    @property
    def qualified_name(self) -> str:
        """``distribution:name``: always resolves to this backend, also when another distribution uses the name."""
        return f"{self.origin}{QUALIFIER}{self.name}"

    @property
    def version(self) -> str:
        """The version of the providing distribution ('' for a backend registered without one)."""
        if self.distribution_version or not self.distribution:
            return self.distribution_version
        try:
            return importlib.metadata.version(self.distribution)
        except importlib.metadata.PackageNotFoundError:
            return ""

    @property
    def provenance(self) -> str:
        """``distribution version`` (or the plugin's name when no distribution provided it)."""
        return " ".join(x for x in (self.origin, self.version) if x)

    @property
    def label(self) -> str:
        """``tracker 'lucas-kanade' (partflow-opencv 0.1.0)``: how errors name this backend."""
        return backend_label(self.role, self.name, self.provenance)

    def describe(self) -> dict[str, Any]:
        return {
            "role": self.role,
            "name": self.name,
            "qualified_name": self.qualified_name,
            "distribution": self.distribution,
            "version": self.version,
            "plugin": self.plugin,
            "oracle": self.oracle,
            "description": self.description,
            "parameters": sorted(param_fields(self.params)),
            "runs_on": self.runs_on(),
        }

    def runs_on(self) -> list[str]:
        """For embodiments, where they run; for suites, how robots meet their scenes (``mujoco (inserted)``,
        ``mujoco (adopts metaworld-sawyer)``); empty for other roles or a class that does not import."""
        if self.role not in ("embodiment", "suite"):
            return []
        try:
            cls = self.load_class()
        except PluginError:
            return []
        return [str(s) for s in (cls.supports if self.role == "embodiment" else cls.offers)]


@dataclass
class RegistrationProblem:
    """A backend a plugin tried to register and that was dropped, and why."""

    plugin: str
    distribution: str
    message: str


@dataclass(frozen=True)
class _Origin:
    plugin: str = ""
    distribution: str = ""
    version: str = ""


class BackendRegistry:
    """Role -> name -> the :class:`BackendSpec` of each distribution that registered it.

    Plugins add to it from their ``partflow_register_backends`` hook; see the module docstring for how names resolve.
    """

    def __init__(self) -> None:
        self._specs: dict[str, dict[str, list[BackendSpec]]] = {role: {} for role in ROLES}
        self._origin = _Origin()
        self.problems: list[RegistrationProblem] = []

    @contextmanager
    def registering(self, plugin: str, distribution: str = "", version: str = "") -> Iterator[None]:
        """Attribute the backends added inside the block to ``plugin`` of ``distribution`` (at ``version``)."""
        previous, self._origin = self._origin, _Origin(plugin, distribution, version)
        try:
            yield
        finally:
            self._origin = previous

    def add(self, role: str, name: str, target: str | type, *, params: type | None = None, description: str = "",
            oracle: bool = False) -> bool:
        """Register backend ``name`` of ``role``; ``target`` is the class or a lazy ``"module:Class"`` string.

        Never raises, so one bad entry does not cost a plugin its other backends: a bad entry is dropped and recorded in
        :attr:`problems` (returns False). A name another distribution registered too is kept for both (a conflict,
        see :meth:`conflicts`).
        """
        origin = self._origin
        problem = self._check(role, name, target, params)
        if problem is None:
            mine = [s for s in self._specs[role].get(name, []) if s.origin == (origin.distribution or origin.plugin)]
            if mine:
                problem = (f"{role} '{name}' is registered twice by {mine[0].origin} (plugins {mine[0].plugin} and "
                           f"{origin.plugin}); the second registration is ignored")
        if problem is not None:
            self.problems.append(RegistrationProblem(origin.plugin, origin.distribution, problem))
            return False
        spec = BackendSpec(role, name, target, params, description, oracle, origin.plugin, origin.distribution,
                           origin.version)
        self._specs[role].setdefault(name, []).append(spec)
        return True

    @staticmethod
    def _check(role: Any, name: Any, target: Any, params: Any) -> str | None:
        """Why an entry cannot be registered, or None."""
        if role not in ROLES:
            return f"unknown role {role!r} (backend {name!r}); roles are {', '.join(ROLES)}"
        if not isinstance(name, str) or not name or QUALIFIER in name or name != "".join(name.split()):
            return (f"{role} name {name!r} is not a valid backend name: a non-empty string without spaces or "
                    f"'{QUALIFIER}' (reserved for distribution{QUALIFIER}name)")
        if not (isinstance(target, type) or (isinstance(target, str) and _TARGET.fullmatch(target))):
            return f"{role} '{name}': target {target!r} must be a backend class or a \"module:Class\" string"
        if params is not None and not (isinstance(params, type) and dataclasses.is_dataclass(params)):
            return f"{role} '{name}': params {params!r} must be a dataclass (or None for a backend without parameters)"
        return None

    def _matches(self, role: str, name: str) -> list[BackendSpec]:
        """The specs ``name`` (bare or qualified) selects: none, one, or several (a bare conflicting name)."""
        qualifier, sep, bare = name.partition(QUALIFIER)
        if not sep:
            return list(self._specs[role].get(name, []))
        wanted = normalize_distribution(qualifier)
        return [s for s in self._specs[role].get(bare, []) if normalize_distribution(s.origin) == wanted]

    def get(self, role: str, name: str) -> BackendSpec:
        """The spec of ``role``/``name`` (bare, or qualified as ``distribution:name``).

        An unknown name is an :class:`UnknownBackendError` that lists the known ones; a bare name that several
        distributions registered is a :class:`BackendConflictError` that names them.
        """
        if role not in self._specs:
            raise UnknownBackendError(f"unknown role {role!r}; roles are {', '.join(ROLES)}")
        if not isinstance(name, str):
            raise UnknownBackendError(f"{role} name must be a string, got {name!r}; known {role} backends: "
                                      f"{', '.join(self.names(role)) or '(none installed)'}")
        found = self._matches(role, name)
        if len(found) == 1:
            return found[0]
        if found:
            raise self.conflict_error(role, name)
        known = self.names(role)
        _, sep, bare = name.partition(QUALIFIER)
        providers = [s.qualified_name for s in self._specs[role].get(bare, [])] if sep else []
        hint = providers[:1] or difflib.get_close_matches(name, known, n=1)
        extra = f" Did you mean '{hint[0]}'?" if hint else ""
        raise UnknownBackendError(
            f"unknown {role} '{name}'. Known {role} backends: {', '.join(known) or '(none installed)'}.{extra}")

    def accepts(self, role: str, name: str) -> bool:
        """Whether :meth:`get` resolves ``name`` (bare and unambiguous, or qualified) to exactly one backend."""
        return role in self._specs and isinstance(name, str) and len(self._matches(role, name)) == 1

    def conflict_error(self, role: str, name: str) -> BackendConflictError:
        """The error a bare ``name`` registered by several distributions raises (also the CLI's warning text)."""
        specs = sorted(self._specs[role].get(name, []), key=lambda s: s.origin)
        return BackendConflictError(role, name, [s.provenance for s in specs], [s.qualified_name for s in specs])

    def names(self, role: str) -> list[str]:
        """The names a config can use for ``role``: bare, or ``distribution:name`` for each side of a conflict."""
        return sorted(spec.name if len(specs) == 1 else spec.qualified_name
                      for specs in self._specs[role].values() for spec in specs)

    def specs(self) -> list[BackendSpec]:
        return [spec for role in ROLES for _, specs in sorted(self._specs[role].items())
                for spec in sorted(specs, key=lambda s: s.origin)]

    def conflicts(self) -> list[dict[str, Any]]:
        """Every bare name that several distributions registered: role, name and the distributions, sorted."""
        return [{"role": role, "name": name, "distributions": sorted(s.origin for s in specs)}
                for role in ROLES for name, specs in sorted(self._specs[role].items()) if len(specs) > 1]

    def by_role(self) -> dict[str, list[dict[str, Any]]]:
        """Every role (also the empty ones) with its backends described, for ``partflow backends --json``.

        Each description says under which name a config selects it (``use``) and whether that name is in ``conflict``.
        """
        listing: dict[str, list[dict[str, Any]]] = {role: [] for role in ROLES}
        for spec in self.specs():
            conflict = len(self._specs[spec.role][spec.name]) > 1
            use = spec.qualified_name if conflict else spec.name
            listing[spec.role].append({**spec.describe(), "use": use, "conflict": conflict})
        return listing
