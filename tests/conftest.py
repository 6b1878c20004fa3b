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
