"""Shared fixtures and the skip policy. MuJoCo must render headless: MUJOCO_GL is set before any test imports mujoco.

The skip policy: every built-in plugin and required library is a plain import, so a broken install fails loudly. When
``CI`` is set or ``PARTFLOW_NO_SKIPS=1``, any skip of a test that is not marked ``hardware`` (optional hardware: a GPU, a
display) is turned into a failure, so a suite that skips its way to green cannot pass CI.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402

from partflow.plugins import load_plugins  # noqa: E402

HARDWARE_MARK = "hardware"
"""The one marker whose skips the policy allows."""
HARDWARE_PREFIX = f"{HARDWARE_MARK}: "
"""Allowed skips report their reason with this prefix; ``.ci/run`` counts them in pytest's short summary."""


def skips_forbidden() -> bool:
    """True when skips outside the ``hardware`` marker must fail: ``PARTFLOW_NO_SKIPS=1``, or ``CI`` set (not 0/false)."""
    ci = os.environ.get("CI", "").strip().lower()
    return os.environ.get("PARTFLOW_NO_SKIPS") == "1" or ci not in ("", "0", "false")


def _forbidden_skip_message(reason: str) -> str:
    return (f"skipped ({reason}), but skips are not allowed here (CI or PARTFLOW_NO_SKIPS=1 is set). A missing "
            "built-in plugin or library is a broken install: rerun `bash scripts/setup.sh`. A test that needs optional "
            f"hardware (a GPU, a display) must be marked @pytest.mark.{HARDWARE_MARK}.")


def _skip_reason(report: pytest.TestReport | pytest.CollectReport) -> str:
    # A skip's longrepr is pytest's (path, lineno, "Skipped: reason") tuple.
    longrepr = report.longrepr
    reason = longrepr[2] if isinstance(longrepr, tuple) else str(longrepr)
    return reason.removeprefix("Skipped: ")


def _is_xfail(report: pytest.TestReport) -> bool:
    # pytest marks an expected failure's report, which it files as skipped, with this attribute: it is not a skip.
    return hasattr(report, "wasxfail")


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo) -> pytest.TestReport:
    """Fail a skipped test (setup or call) under the skip policy, unless it is marked ``hardware``."""
    report = yield
    if not report.skipped or _is_xfail(report):
        return report
    reason = _skip_reason(report)
    if item.get_closest_marker(HARDWARE_MARK) is not None:
        if isinstance(report.longrepr, tuple) and not reason.startswith(HARDWARE_PREFIX):
            path, lineno, _ = report.longrepr
            report.longrepr = (path, lineno, f"Skipped: {HARDWARE_PREFIX}{reason}")
    elif skips_forbidden():
        report.outcome = "failed"
        report.longrepr = _forbidden_skip_message(reason)
    return report


@pytest.hookimpl(wrapper=True)
def pytest_make_collect_report(collector: pytest.Collector) -> pytest.CollectReport:
    """Fail a module skipped at import (``pytest.skip(allow_module_level=True)``) under the skip policy."""
    report = yield
    if report.skipped and skips_forbidden():
        report.outcome = "failed"
        report.longrepr = _forbidden_skip_message(_skip_reason(report))
    return report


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
    import mujoco  # noqa: F401
    import partflow_testscene  # noqa: F401
    suite = registry.get("suite", "testscene").build({"width": 64, "height": 48})
    yield suite
    suite.close()


@pytest.fixture
def one_torch_thread():
    """The suite shares two cores: torch runs on one thread in the tests that use this."""
    import torch
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)
