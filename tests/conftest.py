"""Shared fixtures. MuJoCo must render headless: MUJOCO_GL is set before any test imports mujoco."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402

from partflow.plugins import load_plugins  # noqa: E402


@pytest.fixture(scope="session")
def plugins():
    """All installed plugins, loaded once through their entry points."""
    return load_plugins(autoload=True)


@pytest.fixture(scope="session")
def registry(plugins):
    return plugins.registry


@pytest.fixture(scope="module")
def small_testscene(registry):
    """The test-scene suite at 64x48 renders (recording and training tests stay fast)."""
    pytest.importorskip("mujoco")
    pytest.importorskip("partflow_testscene")
    suite = registry.get("suite", "testscene").build({"width": 64, "height": 48})
    yield suite
    suite.close()


@pytest.fixture
def one_torch_thread():
    """The suite shares two cores: torch runs on one thread in the tests that use this."""
    torch = pytest.importorskip("torch")
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
