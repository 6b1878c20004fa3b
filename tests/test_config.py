"""Config: backend choice by name, per-backend parameters, --set overrides, and errors that list the valid choices."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

from partflow.config import load_config, parse_override, resolve_config
from partflow.errors import ConfigError, UnknownBackendError

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "testscene.toml"


def test_example_config_resolves(registry):
    cfg = load_config(EXAMPLE, registry)
    assert cfg.backends["tracker"].name == "lucas-kanade"
    assert cfg.backends["tracker"].params.window == 21
    assert cfg.run.task == "hinge"
    assert "segmenter:sim-mask" in cfg.oracles()


def test_set_overrides_switch_backend_and_parameters(registry):
    cfg = load_config(EXAMPLE, registry, ["tracker.name=oracle", "planner.num_queries=50", "run.seed=3",
                                          "tracker.oracle.occlusion_tolerance_m=0.02"])
    assert cfg.backends["tracker"].name == "oracle"
    assert cfg.backends["tracker"].params.occlusion_tolerance_m == 0.02
    assert cfg.planner.num_queries == 50 and cfg.run.seed == 3
    cfg = load_config(EXAMPLE, registry, ["tracker.window=31"])
    assert cfg.backends["tracker"].params.window == 31


def test_unknown_backend_lists_known_ones(registry):
    with pytest.raises(UnknownBackendError, match=r"unknown tracker 'lucas-kanad'.*lucas-kanade.*Did you mean"):
        resolve_config({"tracker": {"name": "lucas-kanad"}}, registry)


def test_unknown_parameter_names_the_valid_ones(registry):
    with pytest.raises(ConfigError, match=r"unknown parameter\(s\) windw .*valid parameters: .*window"):
        load_config(EXAMPLE, registry, ["tracker.windw=5"])
    with pytest.raises(ConfigError, match=r"unknown parameter\(s\) bogus for \[planner\].*num_queries"):
        load_config(EXAMPLE, registry, ["planner.bogus=1"])


def test_unknown_section_and_bad_override_syntax(registry):
    with pytest.raises(ConfigError, match="unknown section 'trackr'"):
        load_config(EXAMPLE, registry, ["trackr.name=oracle"])
    with pytest.raises(ConfigError, match="section.key=value"):
        parse_override("tracker")
    with pytest.raises(ConfigError, match="unknown config section"):
        resolve_config({"nonsense": {}}, registry)


def test_parameter_types_and_ranges_are_validated_by_the_backend(registry):
    with pytest.raises(ConfigError, match="must be an integer"):
        load_config(EXAMPLE, registry, ["tracker.window=abc"])
    with pytest.raises(ConfigError, match="odd number"):
        load_config(EXAMPLE, registry, ["tracker.window=20"])
    with pytest.raises(ConfigError, match="must be one of"):
        load_config(EXAMPLE, registry, ["planner.fit_reference=middle"])
    with pytest.raises(ConfigError, match="no 'name'"):
        resolve_config({"tracker": {"window": 3}}, registry)


def test_kept_table_for_unknown_backend_is_an_error(registry):
    with pytest.raises(ConfigError, match="not a known tracker backend"):
        resolve_config({"tracker": {"name": "oracle", "nope": {"a": 1}}}, registry)


def test_resolved_config_is_written_and_rereads_to_the_same(registry, tmp_path):
    cfg = load_config(EXAMPLE, registry, ["tracker.window=31"])
    path = cfg.write(tmp_path)
    text = path.read_text()
    assert "--set tracker.window=31" in text and "ORACLE" in text
    again = load_config(path, registry)
    assert again.to_dict() == cfg.to_dict()
    assert tomllib.loads(text)["tracker"]["window"] == 31
    assert (tmp_path / "config.json").is_file()


def test_missing_config_file_and_bad_toml(registry, tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "none.toml", registry)
    bad = tmp_path / "bad.toml"
    bad.write_text("[tracker\nname=")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(bad, registry)
