"""The skip policy of ``tests/conftest.py``: under ``PARTFLOW_NO_SKIPS=1`` or ``CI``, a skip fails unless the test is
marked ``hardware``. Each case runs a tiny test file in a fresh pytest process with the real conftest and the project's
pytest options."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest

pytest_plugins = ["pytester"]

ROOT = Path(__file__).resolve().parents[1]

SKIPPING_TESTS = '''
import pytest


def test_plain_skip():
    pytest.skip("libfoo is not installed")


@pytest.mark.hardware
def test_needs_a_gpu():
    pytest.skip("no GPU here")


@pytest.mark.skipif(True, reason="skipped by a mark")
def test_skipif_mark():
    pass


@pytest.fixture
def missing_library():
    pytest.importorskip("partflow_no_such_library")


def test_skip_in_a_fixture(missing_library):
    pass


@pytest.mark.xfail(reason="a known bug", strict=True)
def test_expected_failure():
    assert False


def test_passes():
    assert True
'''


@pytest.fixture
def policy_run(pytester: pytest.Pytester, monkeypatch: pytest.MonkeyPatch):
    """Runs SKIPPING_TESTS under the project's pytest options and conftest with the given environment."""
    options = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["pytest"]["ini_options"]
    markers = "".join(f"    {marker}\n" for marker in options["markers"])
    pytester.makeini(f"[pytest]\naddopts = {options['addopts']}\nmarkers =\n{markers}")
    pytester.makeconftest((ROOT / "tests" / "conftest.py").read_text())
    pytester.makepyfile(test_skipping=SKIPPING_TESTS)

    def run(**env: str) -> pytest.RunResult:
        for name in ("CI", "PARTFLOW_NO_SKIPS"):
            monkeypatch.delenv(name, raising=False)
        for name, value in env.items():
            monkeypatch.setenv(name, value)
        return pytester.runpytest_subprocess("-q")

    return run


def test_the_hardware_marker_is_registered_for_strict_markers():
    options = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["pytest"]["ini_options"]
    assert "--strict-markers" in options["addopts"]
    assert any(marker.startswith("hardware:") for marker in options["markers"])


def test_without_the_policy_skips_stay_skips(policy_run):
    result = policy_run()
    result.assert_outcomes(passed=1, skipped=4, xfailed=1)
    assert result.ret == 0


@pytest.mark.parametrize("env", [{"PARTFLOW_NO_SKIPS": "1"}, {"CI": "true"}], ids=["PARTFLOW_NO_SKIPS", "CI"])
def test_under_the_policy_only_hardware_skips_pass(policy_run, env):
    result = policy_run(**env)
    # the plain skip fails in its call; the skipif mark and the fixture's importorskip skip in setup: setup errors
    result.assert_outcomes(passed=1, failed=1, errors=2, skipped=1, xfailed=1)
    assert result.ret == pytest.ExitCode.TESTS_FAILED
    output = result.stdout.str()
    assert "skipped (libfoo is not installed), but skips are not allowed here" in output
    assert "skipped (skipped by a mark)" in output
    assert "partflow_no_such_library" in output
    # the allowed skip carries the prefix that .ci/run counts; pytest's closing line is intact
    result.stdout.re_match_lines([r"SKIPPED \[1\] test_skipping.py:\d+: hardware: no GPU here"])
    result.stdout.re_match_lines([r"1 failed, 1 passed, 1 skipped, 1 xfailed, 2 errors in [\d.]+s"])


def test_ci_false_does_not_turn_the_policy_on(policy_run):
    result = policy_run(CI="false", PARTFLOW_NO_SKIPS="0")
    result.assert_outcomes(passed=1, skipped=4, xfailed=1)


def test_a_module_skipped_at_import_fails_collection_under_the_policy(pytester, policy_run):
    pytester.makepyfile(test_module_skip='import pytest\n\npytest.importorskip("partflow_no_such_library")\n')
    result = policy_run(PARTFLOW_NO_SKIPS="1")
    assert result.ret != pytest.ExitCode.OK
    result.stdout.fnmatch_lines(["*ERROR collecting test_module_skip.py*", "*skips are not allowed here*"])
