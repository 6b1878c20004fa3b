"""Config fuzzing: random values of random types for the declared keys of every backend's parameter dataclass (and of
``[planner]``/``[run]``), plus unknown keys. Each case builds, or is a ConfigError that names the offending key;
nothing else (TypeError, OverflowError, a traceback) ever escapes, and what builds holds every declared range."""

from __future__ import annotations

import dataclasses
import importlib.util
import math
import re
import sys
import typing
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from partflow.config import RunOptions
from partflow.errors import ConfigError
from partflow.params import build_params, field_range, param_fields
from partflow.planner import PlannerOptions
from partflow.plugins import load_plugins

ROOT = Path(__file__).resolve().parents[1]

OWNED_ELSEWHERE = {"MetaWorldParams", "TestSceneParams"}
"""Suites whose checks another change adds: they must not crash, but need not declare field ranges yet."""


def _example_embodiment_params() -> type:
    """The outside example package's parameters, loaded from its file (the package itself is not installed here)."""
    path = ROOT / "examples" / "partflow-example-embodiment" / "partflow_example_embodiment" / "params.py"
    spec = importlib.util.spec_from_file_location("_fuzz_example_params", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses looks its module up while it builds the class
    spec.loader.exec_module(module)
    return module.FloatingGripperParams


def _targets() -> list[tuple[str, type]]:
    specs = load_plugins().registry.specs()
    targets = [(f"{s.role} '{s.name}'", s.params) for s in specs if s.params is not None]
    targets += [("planner", PlannerOptions), ("run", RunOptions),
                ("embodiment 'floating-gripper'", _example_embodiment_params())]
    return targets


TARGETS = _targets()


def _defaults_build(label: str, cls: type) -> bool:
    try:
        build_params(label, cls, {})
    except ConfigError:
        return False
    return True


NEEDS_VALUES = {label for label, cls in TARGETS if not _defaults_build(label, cls)}
"""Backends with a required parameter (a checkpoint or data folder): their error may name that one instead."""

# ints around the edges (negative, zero, one, huge), floats with nan/inf, bools, strings, lists, nested tables
_SCALARS = st.one_of(
    st.integers(min_value=-5, max_value=5),
    st.sampled_from([-(2**63), 2**31, 2**32, 2**63 - 1, 10**30, 10**400]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -0.0, 1e-12, 0.5, 1.0, 1.5, -1.0, 1e308, math.nan, math.inf, -math.inf]),
    st.booleans(),
    st.text(max_size=6),
    st.sampled_from(["", "a,b", "0.1,0.2,0.3", "first", "cpu", "corner,corner4", "1,2,x"]),
)
_VALUES = st.recursive(_SCALARS, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                          st.dictionaries(st.text(max_size=3), inner, max_size=2)),
                       max_leaves=6)


def _near_default(f: dataclasses.Field) -> st.SearchStrategy:
    """Values of the field's own type around its default, so that range checks (not only type checks) are reached."""
    default = f.default
    if isinstance(default, bool) or default is dataclasses.MISSING:
        return _VALUES
    if isinstance(default, int):
        return st.sampled_from([default - 1, default + 1, -default, 0, -1, default * 1000])
    if isinstance(default, float):
        return st.sampled_from([default * 2, default / 2, -default, 0.0, 1.0, 2.0, 100.0, math.nan])
    if isinstance(default, tuple) and default and all(isinstance(v, float) for v in default):
        return st.lists(st.sampled_from([0.0, -1.0, 1.0, 0.02, math.nan, math.inf]), max_size=4)
    return _VALUES


@st.composite
def cases(draw):
    label, cls = draw(st.sampled_from(TARGETS))
    fields = param_fields(cls)
    keys = draw(st.lists(st.sampled_from(sorted(fields)), max_size=3, unique=True))
    values = {k: draw(st.one_of(_VALUES, _near_default(fields[k]))) for k in keys}
    if draw(st.integers(0, 9)) == 0:
        values[draw(st.from_regex(r"[a-z]{1,8}_?[a-z]{0,4}", fullmatch=True))] = draw(_VALUES)
    return label, cls, values


def _names(message: str, key: str) -> bool:
    return re.search(rf"(?<![A-Za-z0-9_]){re.escape(key)}(?![A-Za-z0-9_])", message) is not None


def _holds_ranges(label: str, params: object) -> None:
    """What built holds: finite floats, seeds >= 0 and, where declared, every field's range."""
    for f in dataclasses.fields(params):
        value = getattr(params, f.name)
        items = value if isinstance(value, (list, tuple)) else [value]
        for item in items:
            if isinstance(item, float):
                assert math.isfinite(item), f"{label}.{f.name} built with {item!r}"
            rng = field_range(f)
            if rng is not None and isinstance(item, (int, float)) and not isinstance(item, bool):
                assert rng.contains(item), f"{label}.{f.name} built with {item!r}, outside {rng.describe()}"
        if "seed" in f.name and isinstance(value, int):
            assert value >= 0, f"{label}.{f.name} built with a negative seed {value}"


def test_every_numeric_parameter_declares_its_range():
    """Every int/float field (and numeric list) of every parameter dataclass has a declared range (partflow.params
    .ranged and its shorthands), so a value that would crash a backend later is refused at config load."""
    missing = []
    for label, cls in TARGETS:
        if cls.__name__ in OWNED_ELSEWHERE:
            continue
        hints = typing.get_type_hints(cls)
        for name, f in param_fields(cls).items():
            hint = hints[name]
            numeric = hint in (int, float) or int in typing.get_args(hint) or float in typing.get_args(hint)
            if numeric and field_range(f) is None:
                missing.append(f"{label}.{name}")
    assert not missing, f"parameters without a declared range: {', '.join(missing)}"


@settings(max_examples=2500, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)
@given(cases())
def test_random_values_build_or_name_the_key(case):
    label, cls, values = case
    try:
        params = build_params(label, cls, values)
    except ConfigError as exc:
        message = str(exc)
        assert "Traceback" not in message
        assert label in message, message
        keys = set(values) | (set(param_fields(cls)) if label in NEEDS_VALUES else set())
        assert any(_names(message, k) for k in keys), f"{message!r} names none of {sorted(keys)}"
        return
    _holds_ranges(label, params)


@pytest.mark.parametrize(("label", "cls", "values", "key"), [
    ("planner", PlannerOptions, {"scene_cloud_stride": 0}, "planner.scene_cloud_stride"),
    ("planner", PlannerOptions, {"grasp_candidates": 0}, "planner.grasp_candidates"),
    ("planner", PlannerOptions, {"seed": -4}, "planner.seed"),
    ("planner", PlannerOptions, {"reach_budget_s": math.nan}, "planner.reach_budget_s"),
    ("run", RunOptions, {"seed": -1}, "run.seed"),
])
def test_the_reported_values_are_refused_with_their_key(label, cls, values, key):
    with pytest.raises(ConfigError, match=re.escape(key)):
        build_params(label, cls, values)
