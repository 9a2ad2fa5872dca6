"""The test suite's own rules: a skip fails CI, skips are shown, and no project module is ever skipped."""

from __future__ import annotations

import re
import shutil
import tomllib
from pathlib import Path

import pytest

TESTS = Path(__file__).resolve().parent
ROOT = TESTS.parent
PROJECT_PACKAGES = ("ffsm_gym", "baselines", "agents", "ffsm_lab", "oracles", "support")

INNER_TESTS = '''
import pytest

def test_passes():
    pass

def test_skips():
    pytest.skip("an optional package is missing")
'''


@pytest.fixture
def inner_repo(pytester: pytest.Pytester) -> pytest.Pytester:
    """A copy of the repository's test configuration (pyproject, conftest, support) around two tests."""
    shutil.copy(ROOT / "pyproject.toml", pytester.path / "pyproject.toml")
    tests = pytester.mkdir("tests")
    for name in ("conftest.py", "support.py"):
        shutil.copy(TESTS / name, tests / name)
    (tests / "test_inner.py").write_text(INNER_TESTS)
    return pytester


@pytest.mark.parametrize(("flag", "code"), [(None, pytest.ExitCode.OK), ("0", pytest.ExitCode.OK),
                                            ("1", pytest.ExitCode.TESTS_FAILED)])
def test_a_skip_fails_the_run_exactly_when_ffsm_fail_on_skip_is_set(inner_repo, monkeypatch, flag, code):
    """The conftest hook: with ``FFSM_FAIL_ON_SKIP=1`` one skipped test makes the run fail; else it passes."""
    if flag is None:
        monkeypatch.delenv("FFSM_FAIL_ON_SKIP", raising=False)
    else:
        monkeypatch.setenv("FFSM_FAIL_ON_SKIP", flag)
    result = inner_repo.runpytest()
    result.assert_outcomes(passed=1, skipped=1)
    assert result.ret == code
    # -rs (pyproject's addopts) lists the skip and its reason in the summary
    result.stdout.fnmatch_lines(["*SKIPPED*test_inner.py*an optional package is missing*"])
    assert ("FFSM_FAIL_ON_SKIP: 1 test(s) skipped" in result.stdout.str()) == (flag == "1")


def test_without_a_skip_the_hook_changes_nothing(inner_repo, monkeypatch):
    monkeypatch.setenv("FFSM_FAIL_ON_SKIP", "1")
    (inner_repo.path / "tests" / "test_inner.py").write_text("def test_passes():\n    pass\n")
    result = inner_repo.runpytest()
    result.assert_outcomes(passed=1)
    assert result.ret == pytest.ExitCode.OK


def test_skips_are_reported_and_slow_is_a_marker():
    options = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["pytest"]["ini_options"]
    assert "-rs" in options["addopts"].split()
    assert any(m.startswith("slow:") for m in options["markers"])


def test_no_test_skips_on_a_project_module():
    """``importorskip`` / ``skipif`` only for third-party packages: a broken project module must fail."""
    pattern = re.compile(r"importorskip\(\s*['\"](" + "|".join(PROJECT_PACKAGES) + r")\b")
    offenders = [f"{path.name}: {m.group(0)}" for path in sorted(TESTS.glob("*.py"))
                 for m in pattern.finditer(path.read_text())]
    assert offenders == []
