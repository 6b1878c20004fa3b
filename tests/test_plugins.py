"""Plugins: entry-point discovery, broken plugins reported without breaking others, autoload switch, the CLI listing."""

from __future__ import annotations

import json
import subprocess
import sys
import types
from dataclasses import dataclass

import pytest

from partflow.errors import PluginError
from partflow.hookspecs import hookimpl
from partflow.interfaces import ROLES, Tracker
from partflow.plugins import AUTOLOAD_ENV, load_plugins


def test_builtin_backends_come_from_their_distributions(plugins):
    spec = plugins.registry.get("tracker", "lucas-kanade")
    assert spec.distribution == "partflow-opencv"
    assert plugins.registry.get("segmenter", "sim-mask").oracle
    assert not plugins.failures, [str(f) for f in plugins.failures]


def test_autoload_can_be_turned_off(monkeypatch):
    monkeypatch.setenv(AUTOLOAD_ENV, "1")
    plugins = load_plugins()
    assert all(not plugins.registry.names(role) for role in ROLES)


class _Echo(Tracker):
    def track(self, video, queries, mask):
        raise AssertionError("not used")


@dataclass
class _EchoParams:
    gain: float = 1.0


def _plugin(name, register):
    module = types.ModuleType(name)
    module.partflow_register_backends = hookimpl(register)
    return module


def test_a_plugin_that_raises_is_reported_and_the_others_still_load():
    def good(registry):
        registry.add("tracker", "echo", _Echo, params=_EchoParams)

    def bad(registry):
        raise RuntimeError("boom")

    plugins = load_plugins([_plugin("good_plugin", good), _plugin("bad_plugin", bad)], autoload=False)
    assert plugins.registry.names("tracker") == ["echo"]
    assert len(plugins.failures) == 1
    assert plugins.failures[0].plugin == "bad_plugin" and "boom" in plugins.failures[0].error
    assert plugins.registry.get("tracker", "echo").build({"gain": 2}).params.gain == 2.0


def test_duplicate_names_and_wrong_classes_are_plugin_errors():
    def first(registry):
        registry.add("tracker", "twin", _Echo)

    def second(registry):
        registry.add("tracker", "twin", _Echo)

    def wrong(registry):
        registry.add("segmenter", "not-a-segmenter", _Echo)

    def lazy_missing(registry):
        registry.add("tracker", "ghost", "no_such_module_xyz:Ghost")

    plugins = load_plugins([_plugin("a", first), _plugin("b", second), _plugin("c", wrong), _plugin("d", lazy_missing)],
                           autoload=False)
    assert any("already registered" in f.error for f in plugins.failures)
    with pytest.raises(PluginError, match="is not a segmenter backend"):
        plugins.registry.get("segmenter", "not-a-segmenter").build()
    with pytest.raises(PluginError, match="ghost.*failed to import no_such_module_xyz"):
        plugins.registry.get("tracker", "ghost").build()


def test_a_backend_that_raises_while_built_is_reported_with_its_origin():
    class Exploding(_Echo):
        def __init__(self, params=None):
            raise OSError("weights missing")

    plugins = load_plugins([_plugin("x", lambda registry: registry.add("tracker", "boom", Exploding))], autoload=False)
    with pytest.raises(PluginError, match="tracker 'boom'.*raised while being built: OSError: weights missing"):
        plugins.registry.get("tracker", "boom").build()


def test_cli_lists_all_roles_as_json():
    out = subprocess.run([sys.executable, "-m", "partflow.cli", "backends", "--json"], capture_output=True, text=True,
                         check=True)
    data = json.loads(out.stdout)
    assert set(data["roles"]) == {"segmenter", "video_generator", "tracker", "grasp_detector", "embodiment", "suite"}
    names = {b["name"]: b["distribution"] for b in data["roles"]["tracker"]}
    assert names["lucas-kanade"] == "partflow-opencv"
