"""Config: backend choice by name, per-backend parameters, --set overrides, and errors that list the valid choices."""

from __future__ import annotations

import json
import re
import tomllib
from pathlib import Path

import pytest

from partflow.config import dump_toml, load_config, parse_override, resolve_config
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
    with pytest.raises(ConfigError, match=r"unknown parameter\(s\) bogus for planner;.*num_queries"):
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


# -- issue 13: ranges, kept tables, file errors, comma lists ---------------------------------------------------------


@pytest.mark.parametrize(("override", "key"), [
    ("planner.seed=-4", "planner.seed"),
    ("planner.scene_cloud_stride=0", "planner.scene_cloud_stride"),
    ("planner.grasp_candidates=0", "planner.grasp_candidates"),
    ("planner.reach_budget_s=nan", "planner.reach_budget_s"),
    ("run.seed=-1", "run.seed"),
    ("tracker.levels=12", "tracker 'lucas-kanade'.levels"),
    ("tracker.fb_threshold_px=inf", "tracker 'lucas-kanade'.fb_threshold_px"),
    ("video_generator.num_frames=0", "video_generator 'oracle-rollout'.num_frames"),
])
def test_a_bad_value_is_refused_naming_its_key(registry, override, key):
    with pytest.raises(ConfigError, match=re.escape(key)):
        load_config(EXAMPLE, registry, [override])


def test_a_kept_table_of_an_unselected_backend_is_validated(registry):
    raw = {"tracker": {"name": "oracle", "lucas-kanade": {"levls": 3}}}
    with pytest.raises(ConfigError, match=r"unknown parameter\(s\) levls for tracker 'lucas-kanade'.*levels"):
        resolve_config(raw, registry)
    with pytest.raises(ConfigError, match=r"levls.*\[tracker.lucas-kanade\]"):
        load_config(EXAMPLE, registry, ["tracker.name=oracle", "tracker.lucas-kanade.levls=3"])
    with pytest.raises(ConfigError, match=r"tracker 'lucas-kanade'\.levels must be in \[0, 8\], got 12"):
        load_config(EXAMPLE, registry, ["tracker.name=oracle", "tracker.lucas-kanade.levels=12"])
    with pytest.raises(ConfigError, match="tracker 'lucas-kanade'.window must be an integer"):
        load_config(EXAMPLE, registry, ["tracker.name=oracle", "tracker.lucas-kanade.window=abc"])


def test_kept_tables_are_written_back_and_round_trip(registry, tmp_path):
    cfg = load_config(EXAMPLE, registry, ["tracker.name=oracle", "tracker.lucas-kanade.window=31"])
    assert cfg.kept["tracker"]["lucas-kanade"].window == 31
    path = cfg.write(tmp_path)
    written = tomllib.loads(path.read_text())
    assert written["tracker"]["name"] == "oracle"
    assert written["tracker"]["lucas-kanade"]["window"] == 31
    assert json.loads((tmp_path / "config.json").read_text())["tracker"]["lucas-kanade"]["window"] == 31
    again = load_config(path, registry)
    assert again.to_dict() == cfg.to_dict()


def test_dump_toml_writes_sub_tables_with_quoted_keys_where_needed():
    text = dump_toml({"tracker": {"name": "oracle", "lucas-kanade": {"window": 31}, "odd name": {"a": [1, 2]}}})
    assert tomllib.loads(text) == {"tracker": {"name": "oracle", "lucas-kanade": {"window": 31},
                                               "odd name": {"a": [1, 2]}}}


def test_eval_resume_ignores_kept_tables():
    from partflow.evaluation import _without_run

    with_kept = {"tracker": {"name": "oracle", "occlusion_tolerance_m": 0.01, "lucas-kanade": {"window": 21}}}
    without = {"tracker": {"name": "oracle", "occlusion_tolerance_m": 0.01}}
    assert _without_run(with_kept) == _without_run(without)
    assert _without_run(without) != _without_run({"tracker": {"name": "oracle", "occlusion_tolerance_m": 0.02}})


def test_comma_lists_for_list_parameters(registry):
    import partflow_metaworld  # noqa: F401
    cfg = resolve_config({"suite": {"name": "metaworld"}}, registry, ["suite.cameras=corner,corner4"])
    assert cfg.backends["suite"].params.cameras == ("corner", "corner4")
    cfg = resolve_config({"suite": {"name": "metaworld"}}, registry, ['suite.cameras=["corner2"]'])
    assert cfg.backends["suite"].params.cameras == ("corner2",)
    cfg = resolve_config({"grasp_detector": {"name": "antipodal"}}, registry, ["grasp_detector.depths=0.01, 0.02"])
    assert cfg.backends["grasp_detector"].params.depths == (0.01, 0.02)
    with pytest.raises(ConfigError, match=r"grasp_detector 'antipodal'\.depths\[1\] must be a number"):
        resolve_config({"grasp_detector": {"name": "antipodal"}}, registry, ["grasp_detector.depths=0.01,x"])


def test_config_path_errors_are_named(registry, tmp_path, monkeypatch):
    with pytest.raises(ConfigError, match="is a directory, not a config file"):
        load_config(tmp_path, registry)
    latin = tmp_path / "latin1.toml"
    latin.write_bytes('[run]\ntask = "t\u00e2che"\n'.encode("latin-1"))
    with pytest.raises(ConfigError, match="is not UTF-8 text"):
        load_config(latin, registry)
    locked = tmp_path / "locked.toml"
    locked.write_text("[run]\n")

    def denied(self):
        raise PermissionError(13, "Permission denied", str(self))

    monkeypatch.setattr(Path, "read_bytes", denied)
    monkeypatch.setattr(Path, "read_text", denied)
    with pytest.raises(ConfigError, match="cannot be read \\(permission denied\\)"):
        load_config(locked, registry)
