"""Backend parameters: each backend declares a dataclass; configs are checked and coerced against it.

Unknown keys, wrong types and out-of-range values are :class:`~partflow.errors.ConfigError` with the valid choices.
A backend validates its own values in the dataclass's ``__post_init__`` (raise ``ValueError`` there).
"""

from __future__ import annotations

import dataclasses
import tomllib
import types
import typing
from typing import Any

from partflow.errors import ConfigError


def parse_value(text: str) -> Any:
    """Read a ``--set`` value as a TOML literal (``3``, ``0.5``, ``true``, ``[1, 2]``, ``"a"``); bare words stay strings."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def param_fields(params_cls: type | None) -> dict[str, dataclasses.Field]:
    """The declared parameters of a backend (empty for a backend without parameters)."""
    if params_cls is None:
        return {}
    return {f.name: f for f in dataclasses.fields(params_cls) if f.init}


def _coerce(backend: str, key: str, value: Any, hint: Any) -> Any:
    """Coerce TOML values to the declared type where that is lossless (int -> float, list -> tuple)."""
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        options = typing.get_args(hint)
        if value is None and type(None) in options:
            return None
        errors = []
        for option in options:
            if option is type(None):
                continue
            try:
                return _coerce(backend, key, value, option)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if errors else f"{backend}.{key}: invalid value {value!r}")
    if origin is typing.Literal:
        allowed = typing.get_args(hint)
        if value not in allowed:
            raise ConfigError(f"{backend}.{key} must be one of {list(allowed)}, got {value!r}")
        return value
    if origin in (tuple, list):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{backend}.{key} must be a list, got {value!r}")
        args = [a for a in typing.get_args(hint) if a is not Ellipsis]
        item = args[0] if args else Any
        items = [_coerce(backend, f"{key}[{i}]", v, item) for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if hint is Any:
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{backend}.{key} must be a number, got {value!r}")
        return float(value)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{backend}.{key} must be an integer, got {value!r}")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{backend}.{key} must be true or false, got {value!r}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{backend}.{key} must be a string, got {value!r}")
        return value
    return value


def build_params(backend: str, params_cls: type | None, values: dict[str, Any]) -> Any:
    """Instantiate ``params_cls`` from config ``values``; every key must be declared and every value well typed."""
    fields = param_fields(params_cls)
    unknown = sorted(set(values) - set(fields))
    if unknown:
        valid = ", ".join(sorted(fields)) or "(none: this backend takes no parameters)"
        raise ConfigError(f"unknown parameter(s) {', '.join(unknown)} for {backend}; valid parameters: {valid}")
    if params_cls is None:
        return None
    hints = typing.get_type_hints(params_cls)
    coerced = {k: _coerce(backend, k, v, hints.get(k, Any)) for k, v in values.items()}
    try:
        return params_cls(**coerced)
    except (ValueError, TypeError) as exc:
        raise ConfigError(f"invalid parameters for {backend}: {exc}") from exc


def params_to_dict(params: Any) -> dict[str, Any]:
    """The resolved parameters as plain TOML/JSON-ready values."""
    if params is None:
        return {}
    out = {}
    for f in dataclasses.fields(params):
        v = getattr(params, f.name)
        out[f.name] = list(v) if isinstance(v, tuple) else v
    return out
