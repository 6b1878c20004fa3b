"""Backend parameters: each backend declares a dataclass; configs are checked and coerced against it.

Unknown keys, wrong types and out-of-range values are :class:`~partflow.errors.ConfigError` with the valid choices.
A backend validates its own values in the dataclass's ``__post_init__`` (raise ``ValueError`` there, its message
starting with the key). Ranges are declared on the fields themselves (:func:`ranged` and its shorthands
:func:`positive`, :func:`nonnegative`, :func:`fraction`, :func:`count`, :func:`seed_field`) and enforced by one call
of :func:`check_fields` in ``__post_init__``; a float is refused when it is NaN or infinite.
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
import types
import typing
from typing import Any

from partflow.errors import ConfigError

RANGE = "partflow.range"
"""Field-metadata key under which :func:`ranged` declares a field's :class:`Range`."""

SEED_MAX = 2**32 - 1
"""Largest seed: NumPy's legacy RandomState and the simulators take 32-bit seeds."""


@dataclasses.dataclass(frozen=True)
class Range:
    """The values a numeric parameter (or each item of a numeric list) may take: ``lo <= v <= hi``, either bound
    open (excluded) or absent."""

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False

    def contains(self, value: int | float) -> bool:
        """Whether ``value`` lies in the range (a NaN never does)."""
        if isinstance(value, float) and not math.isfinite(value):
            return False
        if self.lo is not None and (value <= self.lo if self.lo_open else value < self.lo):
            return False
        return not (self.hi is not None and (value >= self.hi if self.hi_open else value > self.hi))

    def describe(self) -> str:
        """``>= 3``, ``> 0``, ``in [0, 1]``, ``in (0, 0.5)``..."""
        if self.lo is not None and self.hi is not None:
            return f"in {'(' if self.lo_open else '['}{self.lo}, {self.hi}{')' if self.hi_open else ']'}"
        if self.lo is not None:
            return f"{'>' if self.lo_open else '>='} {self.lo}"
        if self.hi is not None:
            return f"{'<' if self.hi_open else '<='} {self.hi}"
        return "a finite number"


def ranged(default: Any, *, lo: float | None = None, hi: float | None = None, lo_open: bool = False,
           hi_open: bool = False) -> Any:
    """A dataclass field with ``default`` whose value (each item, for a list) must lie in the given range."""
    return dataclasses.field(default=default, metadata={RANGE: Range(lo, hi, lo_open, hi_open)})


def positive(default: Any, hi: float | None = None) -> Any:
    """A size, distance, threshold or scale: ``> 0`` (and ``<= hi``)."""
    return ranged(default, lo=0, lo_open=True, hi=hi)


def nonnegative(default: Any, hi: float | None = None) -> Any:
    """A margin, weight or offset where 0 turns something off: ``>= 0`` (and ``<= hi``)."""
    return ranged(default, lo=0, hi=hi)


def fraction(default: Any) -> Any:
    """A fraction: in ``[0, 1]``."""
    return ranged(default, lo=0, hi=1)


def count(default: Any, minimum: int = 1, hi: int | None = None) -> Any:
    """A count (points, iterations, frames, steps): ``>= minimum`` (and ``<= hi``)."""
    return ranged(default, lo=minimum, hi=hi)


def seed_field(default: int = 0) -> Any:
    """A random seed: in ``[0, SEED_MAX]``."""
    return ranged(default, lo=0, hi=SEED_MAX)


def field_range(f: dataclasses.Field) -> Range | None:
    """The :class:`Range` declared on a field (``None`` when it declares none)."""
    return f.metadata.get(RANGE)


def check_range(name: str, value: Any, lo: float | None = None, hi: float | None = None, *, lo_open: bool = False,
                hi_open: bool = False) -> None:
    """Raise ``ValueError`` naming ``name`` unless ``value`` (a number, or each number of a list) lies in the range
    and is finite; ``None`` (an unset optional parameter) passes."""
    _check_value(name, value, Range(lo, hi, lo_open, hi_open))


def _check_value(name: str, value: Any, rng: Range | None) -> None:
    if value is None or isinstance(value, (bool, str)):
        return
    if isinstance(value, (list, tuple)):
        for i, item in enumerate(value):
            _check_value(f"{name}[{i}]", item, rng)
        return
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    if rng is not None and isinstance(value, (int, float)) and not rng.contains(value):
        raise ValueError(f"{name} must be {rng.describe()}, got {value!r}")


def check_fields(params: Any) -> None:
    """Check every field of the dataclass instance ``params``: floats finite, declared ranges held (call it first in
    ``__post_init__``). Raises ``ValueError`` whose message starts with the field's name."""
    for f in dataclasses.fields(params):
        _check_value(f.name, getattr(params, f.name), field_range(f))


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


def _split_list(text: str, item: Any) -> list[Any]:
    """``"corner,corner4"`` -> ``["corner", "corner4"]``: a ``--set`` value for a list parameter may be a comma list.
    Items of non-string lists are read as TOML literals (``0.01,0.02`` -> ``[0.01, 0.02]``)."""
    items = [s.strip() for s in text.split(",") if s.strip()]
    return items if item is str else [parse_value(s) for s in items]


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
        if isinstance(value, (dict, list)) or value not in allowed:
            raise ConfigError(f"{backend}.{key} must be one of {list(allowed)}, got {value!r}")
        return value
    if origin in (tuple, list):
        args = [a for a in typing.get_args(hint) if a is not Ellipsis]
        item = args[0] if args else Any
        if isinstance(value, str):
            value = _split_list(value, item)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{backend}.{key} must be a list, got {value!r}")
        items = [_coerce(backend, f"{key}[{i}]", v, item) for i, v in enumerate(value)]
        return tuple(items) if origin is tuple else items
    if hint is Any:
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{backend}.{key} must be a number, got {value!r}")
        try:
            number = float(value)
        except OverflowError:
            raise ConfigError(f"{backend}.{key} is too large to be a number, got {value!r}") from None
        if not math.isfinite(number):
            raise ConfigError(f"{backend}.{key} must be a finite number, got {value!r}")
        return number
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


def _naming_key(message: str, fields: dict[str, dataclasses.Field]) -> str | None:
    """The field a ``__post_init__`` message starts with (``"levels must be ..."`` -> ``"levels"``), if any."""
    match = re.match(r"[A-Za-z_][A-Za-z0-9_]*", message)
    return match.group(0) if match and match.group(0) in fields else None


def build_params(backend: str, params_cls: type | None, values: dict[str, Any]) -> Any:
    """Instantiate ``params_cls`` from config ``values``; every key must be declared and every value well typed.

    ``backend`` labels the messages: ``"tracker 'lucas-kanade'"`` gives ``tracker 'lucas-kanade'.levels must be in
    [0, 8], got 12``; ``"planner"`` gives ``planner.seed must be in [0, 4294967295], got -4``."""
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
    except (ValueError, TypeError, OverflowError) as exc:
        message = str(exc)
        if _naming_key(message, fields):
            raise ConfigError(f"{backend}.{message}") from exc
        raise ConfigError(f"invalid parameters for {backend}: {message}") from exc


def params_to_dict(params: Any) -> dict[str, Any]:
    """The resolved parameters as plain TOML/JSON-ready values."""
    if params is None:
        return {}
    out = {}
    for f in dataclasses.fields(params):
        v = getattr(params, f.name)
        out[f.name] = list(v) if isinstance(v, tuple) else v
    return out
