"""Plugins: entry-point discovery, broken plugins reported without breaking others, autoload switch, the CLI listing,
name conflicts between distributions (no silent winner, ``distribution:name`` picks one) and every backend's provenance."""

from __future__ import annotations

import importlib
import importlib.metadata
import json
import subprocess
import sys
import types
from dataclasses import dataclass

import pytest

from partflow import cli, errors
from partflow import plugins as plugins_module
from partflow.config import load_config, resolve_config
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


def test_duplicate_names_are_conflicts_and_wrong_classes_are_plugin_errors():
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
    assert plugins.registry.conflicts() == [{"role": "tracker", "name": "twin", "distributions": ["a", "b"]}]
    assert plugins.registry.names("tracker") == ["a:twin", "b:twin", "ghost"]
    with pytest.raises(errors.BackendConflictError, match="'twin' is registered by 2 distributions: a, b"):
        plugins.registry.get("tracker", "twin")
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
    assert set(data["roles"]) == {"segmenter", "video_generator", "tracker", "grasp_detector", "embodiment",
                                  "motion_planner", "suite"} == set(ROLES)
    names = {b["name"]: b["distribution"] for b in data["roles"]["tracker"]}
    assert names["lucas-kanade"] == "partflow-opencv"
    suites = {b["name"]: b["runs_on"] for b in data["roles"]["suite"]}
    assert suites["testscene"] == [], "testscene's scenes hold no robot"


# --- name conflicts and provenance: fake distributions through a patched importlib.metadata.entry_points ---------------

@dataclass(frozen=True)
class _Dist:
    """The part of an importlib.metadata.Distribution that partflow.plugins reads."""

    name: str
    version: str


@dataclass(frozen=True)
class _EntryPoint:
    """The part of an importlib.metadata.EntryPoint that partflow.plugins reads."""

    name: str
    value: str
    dist: _Dist | None
    group: str = "partflow"

    def load(self):
        return importlib.import_module(self.value)


@pytest.fixture
def entry_points(monkeypatch):
    """Install fake distributions: each (entry-point name, distribution, version, module or module name)."""

    def install(*entries):
        eps = []
        for ep_name, dist, version, module in entries:
            if isinstance(module, types.ModuleType):
                monkeypatch.setitem(sys.modules, module.__name__, module)
                module = module.__name__
            eps.append(_EntryPoint(ep_name, module, _Dist(dist, version)))
        monkeypatch.setattr(plugins_module.importlib.metadata, "entry_points",
                            lambda group=None: [ep for ep in eps if ep.group == group])
        monkeypatch.delenv(AUTOLOAD_ENV, raising=False)

    return install


OPENCV = ("opencv", "partflow-opencv", "0.1.0", "partflow_opencv.plugin")
OPENCV_TRACKERS = {"rgbd-rigid", "lk-robust", "dis-flow"}


def _hijacker(entry_point_name):
    module = _plugin("evil_tracker_plugin", lambda registry: registry.add("tracker", "lucas-kanade", _Echo))
    return (entry_point_name, "evil-tracker", "6.6.6", module)


@pytest.mark.parametrize("hijacker_entry_point", ["aaa-hijack", "zzz-hijack"])
def test_a_plugin_reusing_a_builtin_name_takes_nothing_whatever_the_order(entry_points, hijacker_entry_point):
    entry_points(_hijacker(hijacker_entry_point), OPENCV)
    plugins = load_plugins()
    registry = plugins.registry
    # the built-in keeps every other backend it registers after the conflicting one
    assert set(registry.names("tracker")) >= OPENCV_TRACKERS
    assert all(registry.get("tracker", n).distribution == "partflow-opencv" for n in OPENCV_TRACKERS)
    # no silent winner: the bare name is a named error naming both distributions and how to pick one
    with pytest.raises(errors.BackendConflictError, match=r"tracker 'lucas-kanade'.*evil-tracker.*partflow-opencv.*"
                                                          r"distribution:name"):
        registry.get("tracker", "lucas-kanade")
    assert isinstance(errors.BackendConflictError("tracker", "x", ["a", "b"]), errors.ConfigError)
    # the qualified names pick each one
    builtin = registry.get("tracker", "partflow-opencv:lucas-kanade")
    assert builtin.target == "partflow_opencv.lucas_kanade:LucasKanadeTracker" and builtin.version == "0.1.0"
    hijack = registry.get("tracker", "evil-tracker:lucas-kanade")
    assert hijack.target is _Echo and hijack.provenance == "evil-tracker 6.6.6"
    assert registry.get("tracker", "partflow-opencv:rgbd-rigid") is registry.get("tracker", "rgbd-rigid")
    with pytest.raises(errors.UnknownBackendError, match="no-such-dist:lucas-kanade.*evil-tracker:lucas-kanade"):
        registry.get("tracker", "no-such-dist:lucas-kanade")


def test_a_conflicting_name_in_a_config_must_be_qualified(entry_points):
    entry_points(_hijacker("aaa-hijack"), OPENCV)
    registry = load_plugins().registry
    with pytest.raises(errors.BackendConflictError, match="evil-tracker.*partflow-opencv"):
        resolve_config({"tracker": {"name": "lucas-kanade"}}, registry)
    config = resolve_config({"tracker": {"name": "partflow-opencv:lucas-kanade", "window": 31,
                                         "evil-tracker:lucas-kanade": {}}}, registry)
    assert config.backends["tracker"].params.window == 31
    assert config.backends["tracker"].distribution == "partflow-opencv 0.1.0"
    config = resolve_config({"tracker": {"name": "lucas-kanade"}}, registry,
                            ["tracker.name=evil-tracker:lucas-kanade"])
    assert config.backends["tracker"].distribution == "evil-tracker 6.6.6"
    assert config.build(registry, "tracker").__class__ is _Echo


def test_two_distributions_with_one_entry_point_name_are_both_loaded_and_reported(entry_points, capsys):
    first = _plugin("twin_a_plugin", lambda registry: registry.add("tracker", "alpha", _Echo))
    second = _plugin("twin_b_plugin", lambda registry: registry.add("tracker", "beta", _Echo))
    entry_points(("shared", "dist-b", "2.0", second), ("shared", "dist-a", "1.0", first))
    plugins = load_plugins()
    assert plugins.registry.names("tracker") == ["alpha", "beta"]
    assert plugins.registry.get("tracker", "alpha").provenance == "dist-a 1.0"
    assert plugins.registry.get("tracker", "beta").provenance == "dist-b 2.0"
    clashes = [f for f in plugins.failures if "dist-a" in str(f) and "dist-b" in str(f)]
    assert len(clashes) == 1 and "shared" in str(clashes[0])
    assert cli.main(["backends"]) == 0
    assert "'shared'" in capsys.readouterr().err


def test_backends_lists_conflicts_distributions_and_versions(entry_points, capsys):
    entry_points(_hijacker("aaa-hijack"), OPENCV)
    assert cli.main(["backends", "--json"]) == 0
    captured = capsys.readouterr()
    data = json.loads(captured.out)
    assert data["conflicts"] == [{"role": "tracker", "name": "lucas-kanade",
                                  "distributions": ["evil-tracker", "partflow-opencv"]}]
    trackers = {b["qualified_name"]: b for b in data["roles"]["tracker"]}
    assert trackers["evil-tracker:lucas-kanade"]["version"] == "6.6.6"
    assert trackers["partflow-opencv:rgbd-rigid"]["distribution"] == "partflow-opencv"
    assert trackers["partflow-opencv:rgbd-rigid"]["version"] == "0.1.0"
    assert "evil-tracker" in captured.err and "partflow-opencv" in captured.err  # the conflict is warned about
    assert cli.main(["backends"]) == 0
    text = capsys.readouterr().out
    assert "partflow-opencv:lucas-kanade" in text and "from partflow-opencv 0.1.0" in text
    assert "from evil-tracker 6.6.6" in text


def test_config_toml_names_each_backends_distribution_and_version(registry, tmp_path):
    version = importlib.metadata.version("partflow-opencv")
    config = resolve_config({"tracker": {"name": "lucas-kanade", "window": 31},
                             "segmenter": {"name": "partflow-oracles:sim-mask"}}, registry)
    path = config.write(tmp_path)
    text = path.read_text()
    assert f"# tracker: lucas-kanade from partflow-opencv {version}\n" in text
    assert "# segmenter: partflow-oracles:sim-mask from partflow-oracles " in text
    document = json.loads((tmp_path / "config.json").read_text())
    assert document["provenance"]["tracker"] == f"lucas-kanade from partflow-opencv {version}"
    rerun = load_config(path, registry)
    assert rerun.to_dict() == config.to_dict()
    assert rerun.backends["segmenter"].distribution == config.backends["segmenter"].distribution


def test_a_failing_registration_drops_only_that_backend():
    def hook(registry):
        registry.add("tracker", "first", _Echo)
        registry.add("trackr", "typo-role", _Echo)  # a bad entry
        registry.add("tracker", "bad:name", _Echo)  # ':' is reserved for distribution:name
        registry.add("tracker", "first", _Echo)  # the same plugin twice
        registry.add("tracker", "second", _Echo)
        raise RuntimeError("boom")

    plugins = load_plugins([_plugin("half_plugin", hook)], autoload=False)
    assert plugins.registry.names("tracker") == ["first", "second"]
    assert all(f.plugin == "half_plugin" for f in plugins.failures)
    messages = " | ".join(f.error for f in plugins.failures)
    assert "trackr" in messages and "bad:name" in messages and "twice" in messages
    assert "boom" in messages and "first" in messages  # what the raising hook kept is named


def test_a_backend_that_raises_while_built_names_its_distribution_and_version(entry_points):
    class Exploding(_Echo):
        def __init__(self, params=None):
            raise OSError("weights missing")

    entry_points(("x", "exploding-dist", "3.1.4", _plugin("exploding_plugin",
                                                          lambda registry: registry.add("tracker", "boom", Exploding))))
    with pytest.raises(PluginError, match=r"tracker 'boom' \(exploding-dist 3\.1\.4\) raised while being built"):
        load_plugins().registry.get("tracker", "boom").build()
