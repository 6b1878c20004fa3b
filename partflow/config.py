"""Run configuration: a TOML file that picks a backend per role, plus ``--set section.key=value`` overrides.

Layout::

    [tracker]
    name = "lucas-kanade"       # the backend of this role
    window = 21                 # parameters of the selected backend

    [tracker.oracle]            # optional: parameters kept for another backend of the role,
    occlusion_tolerance_m = 0.01 # used when `--set tracker.name=oracle` selects it

    [planner]                   # PlannerOptions
    num_queries = 300

    [run]                       # what `partflow plan` runs: task, camera, seed
    task = "hinge"

Every key is checked: an unknown section, backend name or parameter is a ConfigError that lists the valid ones.
"""

from __future__ import annotations

import copy
import json
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from partflow.errors import ConfigError
from partflow.interfaces import ROLES, Backend
from partflow.params import build_params, check_fields, param_fields, params_to_dict, parse_value, seed_field
from partflow.planner import PlannerOptions
from partflow.registry import BackendRegistry


@dataclass
class RunOptions:
    """The ``[run]`` section: which episode ``partflow plan`` plans on."""

    task: str = ""
    """Task of the suite ('' for its first)."""
    camera: str = ""
    """Camera of the suite ('' for its first)."""
    seed: int = seed_field()

    def __post_init__(self) -> None:
        check_fields(self)


OPTION_SECTIONS: dict[str, type] = {"planner": PlannerOptions, "run": RunOptions}
SECTIONS = (*ROLES, *OPTION_SECTIONS)


@dataclass
class BackendChoice:
    """The backend configured for a role: its name as written (bare or ``distribution:name``), its parameters, and
    who provided it."""

    role: str
    name: str
    params: Any  # the backend's validated parameter dataclass (or None)
    oracle: bool = False
    distribution: str = ""  # the providing distribution and its version (BackendSpec.provenance), for the record


@dataclass
class ResolvedConfig:
    """A fully validated config: the chosen backend and parameters of every configured role, and the options."""

    backends: dict[str, BackendChoice]
    planner: PlannerOptions
    run: RunOptions
    source: str = ""
    overrides: list[str] = field(default_factory=list)
    kept: dict[str, dict[str, Any]] = field(default_factory=dict)
    """Role -> backend name -> validated parameters of the ``[role.name]`` tables kept for unselected backends (so
    ``--set role.name=...`` can switch to them); written back by :meth:`write`."""

    def to_dict(self) -> dict[str, Any]:
        """Plain TOML/JSON-ready values; kept tables of unselected backends are sub-tables of their role."""
        out: dict[str, Any] = {}
        for role, choice in self.backends.items():
            kept = {other: params_to_dict(params) for other, params in self.kept.get(role, {}).items()}
            out[role] = {"name": choice.name, **params_to_dict(choice.params), **kept}
        out["planner"] = params_to_dict(self.planner)
        out["run"] = params_to_dict(self.run)
        return out

    def oracles(self) -> list[str]:
        """``role:name`` of every oracle backend in use, for labelling outputs."""
        return [f"{c.role}:{c.name}" for c in self.backends.values() if c.oracle]

    def provenance(self) -> dict[str, str]:
        """Role -> ``name from distribution version``: which installed package provided each backend."""
        return {role: f"{c.name} from {c.distribution or 'an unknown distribution'}" for role, c in self.backends.items()}

    def write(self, out_dir: Path) -> Path:
        """Write ``config.toml`` (rerunnable) and ``config.json`` beside a run's outputs.

        Both name each backend's distribution and version: comment lines in ``config.toml`` (so a rerun from it resolves
        to the same config) and a ``provenance`` entry in ``config.json``.
        """
        out_dir.mkdir(parents=True, exist_ok=True)
        header = [f"# resolved partflow config (from {self.source or 'defaults'})"]
        header += [f"# override: --set {o}" for o in self.overrides]
        if self.oracles():
            header.append(f"# ORACLE backends in use: {', '.join(self.oracles())}")
        header += [f"# {role}: {text}" for role, text in self.provenance().items()]
        path = out_dir / "config.toml"
        atomic_write_text(path, "\n".join(header) + "\n" + dump_toml(self.to_dict()))
        document = {**self.to_dict(), "provenance": self.provenance()}
        atomic_write_text(out_dir / "config.json", json.dumps(document, indent=2) + "\n")
        return path

    def build(self, registry: BackendRegistry, role: str) -> Backend:
        choice = self.backends[role]
        return registry.get(role, choice.name).build(params_to_dict(choice.params))


def atomic_write_text(path: Path, text: str) -> None:
    """Write a file through a temporary sibling and a rename, so a crash never leaves half a file."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    tmp.replace(path)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if value is None:
        raise ConfigError("TOML cannot store None; leave the key out")
    raise ConfigError(f"cannot write {type(value).__name__} to TOML")


def _toml_key(key: str) -> str:
    """A bare key where TOML allows one (``lucas-kanade``), else a quoted one."""
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else json.dumps(key)


def dump_toml(data: dict[str, dict[str, Any]]) -> str:
    """A TOML writer for tables of scalar/list values and their sub-tables (``[tracker]`` then
    ``[tracker.lucas-kanade]``: all a resolved config holds); ``None`` values are left out."""
    lines: list[str] = []

    def table(path: list[str], values: dict[str, Any]) -> None:
        lines.append(f"[{'.'.join(_toml_key(p) for p in path)}]")
        lines.extend(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in values.items()
                     if v is not None and not isinstance(v, dict))
        lines.append("")
        for k, v in values.items():
            if isinstance(v, dict):
                table([*path, k], v)

    for section, values in data.items():
        table([section], values)
    return "\n".join(lines)


def parse_override(text: str) -> tuple[str, str, Any]:
    """``role.key=value`` -> (role, key, value); ``tracker.oracle.occlusion_tolerance_m=0.02`` sets a kept table."""
    if "=" not in text:
        raise ConfigError(f"override {text!r} must look like section.key=value")
    lhs, value = text.split("=", 1)
    parts = lhs.strip().split(".")
    if len(parts) < 2 or not all(parts):
        raise ConfigError(f"override {text!r} must look like section.key=value (e.g. tracker.name=lucas-kanade)")
    section, key = parts[0], ".".join(parts[1:])
    return section, key, parse_value(value.strip())


def load_config_file(path: str | Path) -> dict[str, Any]:
    """The raw TOML dict of a config file; a missing, unreadable, non-UTF-8 or invalid file is a ConfigError."""
    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"config path {path} is a directory, not a config file; pass a .toml file "
                          "(e.g. examples/testscene.toml)")
    if not path.exists():
        raise ConfigError(f"config file {path} does not exist")
    try:
        text = path.read_bytes().decode("utf-8")
    except PermissionError:
        raise ConfigError(f"config file {path} cannot be read (permission denied); make it readable") from None
    except OSError as exc:
        raise ConfigError(f"config file {path} cannot be read: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"config file {path} is not UTF-8 text (byte {exc.start}: {exc.reason}); TOML files are "
                          "UTF-8: re-save it as UTF-8") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {path} is not valid TOML: {exc}") from exc


def apply_overrides(raw: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """A copy of the raw TOML dict with each ``section.key=value`` override set (nested keys set kept tables)."""
    data = copy.deepcopy(raw)
    for text in overrides:
        section, key, value = parse_override(text)
        if section not in SECTIONS:
            raise ConfigError(f"override {text!r}: unknown section '{section}'; sections are {', '.join(SECTIONS)}")
        table = data.setdefault(section, {})
        *path, leaf = key.split(".")
        for p in path:
            table = table.setdefault(p, {})
            if not isinstance(table, dict):
                raise ConfigError(f"override {text!r}: '{p}' is not a table")
        table[leaf] = value
    return data


def _resolve_role(role: str, section: Any, registry: BackendRegistry) -> tuple[BackendChoice, dict[str, Any]]:
    """The selected backend of one role's table, and the validated parameters of the tables kept for the others."""
    if not isinstance(section, dict):
        raise ConfigError(f"[{role}] must be a table with a 'name' key")
    if "name" not in section:
        raise ConfigError(f"[{role}] has no 'name'; known {role} backends: {', '.join(registry.names(role)) or '(none)'}")
    name = section["name"]
    spec = registry.get(role, name)
    direct = {k: v for k, v in section.items() if k != "name" and not isinstance(v, dict)}
    kept = {k: v for k, v in section.items() if isinstance(v, dict)}
    for other in kept:
        if not registry.accepts(role, other):
            raise ConfigError(f"[{role}.{other}]: '{other}' is not a known {role} backend; known: "
                              f"{', '.join(registry.names(role))}")
    try:
        params = build_params(f"{role} '{name}'", spec.params, {**kept.get(name, {}), **direct})
    except ConfigError as exc:
        if set(direct) - set(param_fields(spec.params)):
            raise ConfigError(f"{exc} (keys set directly under [{role}] belong to the selected backend; keep each "
                              f"backend's parameters under [{role}.<name>] so that --set {role}.name=... can switch "
                              "backends)") from exc
        raise
    kept_params = {}
    for other, other_values in kept.items():
        if other != name:  # validated like the selected backend, so a typo is caught before it is needed
            try:
                kept_params[other] = build_params(f"{role} '{other}'", registry.get(role, other).params, other_values)
            except ConfigError as exc:
                raise ConfigError(f"{exc} (in the table [{role}.{other}] kept for --set {role}.name={other})") from exc
    return BackendChoice(role, name, params, spec.oracle, spec.provenance), kept_params


def resolve_config(raw: dict[str, Any], registry: BackendRegistry, overrides: list[str] | None = None,
                   source: str = "") -> ResolvedConfig:
    """Apply overrides to the raw TOML dict, then validate every section against the registry."""
    overrides = list(overrides or [])
    data = apply_overrides(raw, overrides)
    unknown = sorted(set(data) - set(SECTIONS))
    if unknown:
        raise ConfigError(f"unknown config section(s) {', '.join(unknown)}; valid sections: {', '.join(SECTIONS)}")
    backends: dict[str, BackendChoice] = {}
    kept_tables: dict[str, dict[str, Any]] = {}
    for role in ROLES:
        if role in data:
            backends[role], kept = _resolve_role(role, data[role], registry)
            if kept:
                kept_tables[role] = kept
    options = {}
    for section, cls in OPTION_SECTIONS.items():
        values = data.get(section, {})
        if not isinstance(values, dict):
            raise ConfigError(f"[{section}] must be a table")
        options[section] = build_params(section, cls, values)
    return ResolvedConfig(backends, options["planner"], options["run"], source, overrides, kept_tables)


def load_config(path: str | Path | None, registry: BackendRegistry, overrides: list[str] | None = None) -> ResolvedConfig:
    """Read, override and validate a config file (``None``: defaults plus overrides only)."""
    raw = load_config_file(path) if path is not None else {}
    return resolve_config(raw, registry, overrides, source=str(path) if path else "")

