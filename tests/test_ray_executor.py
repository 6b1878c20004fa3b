"""The Ray executor of ``partflow eval``: the same records as in-process, quiet, nothing in ~/.ray, named errors."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

import metaworld  # noqa: F401
import pytest
import ray
from ray.exceptions import ActorDiedError, RayTaskError

from partflow.config import load_config_file, resolve_config
from partflow.episodes import EpisodeKey
from partflow.errors import PluginError
from partflow.evaluation import evaluate
from partflow.ray_executor import SOCKET_LIMIT, SOCKET_SUFFIX, RayExecutor, _error_text, ray_temp_dir

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "examples" / "metaworld-oracle.toml"
OVERRIDES = ["planner.reach_budget_s=600"]
"""The reach check's wall-clock budget would make a record depend on how loaded the machine is, not on the executor."""
COMPARED = ("task", "camera", "seed", "success", "steps", "replans", "status")


def _outcomes(records: list[dict]) -> list[tuple]:
    return sorted(tuple(r.get(k) for k in COMPARED) for r in records)


@pytest.fixture
def home(tmp_path, monkeypatch):
    """A fresh home folder for this test and the Ray processes it starts, to see what Ray writes there."""
    path = tmp_path / "home"
    path.mkdir()
    monkeypatch.setenv("HOME", str(path))
    return path


def test_ray_and_in_process_evaluations_give_the_same_records(registry, tmp_path, home):
    raw = load_config_file(CONFIG)
    config = resolve_config(raw, registry, OVERRIDES)
    tasks, cameras, seeds = ["faucet-open", "button-press"], ["corner"], [0, 1]
    evaluate(config, raw, tasks, cameras, seeds, tmp_path / "local", progress=False)
    before = set(Path(tempfile.gettempdir()).glob("pf-ray-*"))

    evaluate(config, raw, tasks, cameras, seeds, tmp_path / "ray", progress=False, executor="ray", workers=2)

    local = json.loads((tmp_path / "local" / "results.json").read_text())["episodes"]
    got = json.loads((tmp_path / "ray" / "results.json").read_text())["episodes"]
    assert len(got) == len(local) == 4
    assert _outcomes(got) == _outcomes(local)
    assert any(r["success"] for r in got), "the oracle config should solve some of these episodes"
    assert not ray.is_initialized(), "close() stops the Ray it started"
    assert not (home / ".ray").exists(), f"Ray wrote into the home folder: {sorted((home / '.ray').iterdir())}"
    assert set(Path(tempfile.gettempdir()).glob("pf-ray-*")) == before, "the short temp dir is removed at close"


def test_a_worker_that_cannot_build_its_backends_is_a_plugin_error_naming_ray(tmp_path, home, monkeypatch, capfd):
    inits = []
    real_init = ray.init
    monkeypatch.setattr(ray, "init", lambda **kwargs: inits.append(kwargs) or real_init(**kwargs))
    deep = tmp_path / "out" / ".ray"  # too deep for Ray's sockets: the executor moves to a short folder under /tmp
    executor = RayExecutor({"suite": {"name": "no-such-suite"}}, [], 1, None, deep)
    try:
        with executor:
            (init,) = inits
            assert init["num_cpus"] == 1 and init["include_dashboard"] is False and init["log_to_driver"] is False
            assert Path(init["_temp_dir"]) == executor.temp_dir
            niceness = ray.remote(num_cpus=0)(lambda: os.nice(0))  # no CPU: the actor holds the only one
            assert ray.get(niceness.remote()) == 0, "Ray's workers run at the local pool's priority, not Ray's nice 15"
            with pytest.raises(PluginError) as failure:
                list(executor.run([EpisodeKey("door-open", "corner", 0)], 1))
        message = str(failure.value)
        assert message.startswith("Ray worker 0 raised while running door-open / corner / seed 0: UnknownBackendError")
        assert "no-such-suite" in message and "Traceback" not in message
        assert f"logs are under {executor.temp_dir}" in message and executor.temp_dir.is_dir(), "logs are kept"
        assert len(os.fsencode(executor.temp_dir)) + SOCKET_SUFFIX <= SOCKET_LIMIT and not deep.exists()
    finally:  # the executor closed (Ray stopped) on the way out of the with block, even when an assertion failed
        shutil.rmtree(executor.temp_dir, ignore_errors=True)
    assert not ray.is_initialized()
    assert not (home / ".ray").exists()
    assert capfd.readouterr().err == "", "starting and stopping Ray prints nothing on the terminal"


def test_a_dead_actor_is_reported_by_its_reason_not_a_traceback():
    assert _error_text(ActorDiedError()) == "The actor died unexpectedly before finishing this task."
    traceback = ('Traceback (most recent call last):\n  File "worker.py", line 1, in <module>\n    import partflow\n'
                 "ModuleNotFoundError: No module named 'partflow'")
    not_created = ActorDiedError(RayTaskError("_EpisodeActor.__init__", traceback, ModuleNotFoundError("partflow")))
    text = _error_text(not_created)
    assert text.startswith("the actor could not be created: ModuleNotFoundError: No module named 'partflow'")
    assert "\x1b" not in text and "File " not in text


def test_a_temp_dir_too_deep_for_unix_sockets_moves_to_a_short_one(tmp_path):
    deep = tmp_path.joinpath(*["d" * 20] * 6)
    where, fresh = ray_temp_dir(deep)
    try:
        assert fresh and where.is_dir() and not deep.exists()
        assert len(os.fsencode(where)) + SOCKET_SUFFIX <= SOCKET_LIMIT
        assert not where.is_relative_to(Path.home())
    finally:
        where.rmdir()
    short = Path(tempfile.mkdtemp(prefix="pf-test-", dir="/tmp"))
    try:
        assert ray_temp_dir(short) == (short.resolve(), False)
    finally:
        short.rmdir()
