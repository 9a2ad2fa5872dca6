"""Shared test fixtures (the repository's scripts as modules) and the no-skip rule of CI.

With ``FFSM_FAIL_ON_SKIP=1`` (``.ci/run`` sets it, with every extra installed) a skipped test fails the
run: a skip there hides a broken module, not a missing optional package. Tests skip only on a missing
third-party package (``pytest.importorskip("mujoco")``); a project module that does not import fails.
Plain helpers shared by the test modules are in ``support.py``.
"""

from __future__ import annotations

import os
from types import ModuleType

import pytest
from support import load_script

#: pytester runs the check of the no-skip hook itself (tests/test_suite.py).
pytest_plugins = ["pytester"]


@pytest.fixture(scope="session")
def evaluate_cli() -> ModuleType:
    """``evaluate.py`` as a module."""
    return load_script("evaluate")


@pytest.fixture(scope="session")
def train_cli() -> ModuleType:
    """``train.py`` as a module (it needs PyYAML, of the ``rl`` extra)."""
    pytest.importorskip("yaml")
    return load_script("train")


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    """Fail the run on any skipped test when ``FFSM_FAIL_ON_SKIP`` is set."""
    if os.environ.get("FFSM_FAIL_ON_SKIP") != "1":
        return
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    skipped = reporter.stats.get("skipped", []) if reporter is not None else []
    if skipped:
        reporter.write_line(f"FFSM_FAIL_ON_SKIP: {len(skipped)} test(s) skipped; with every extra "
                            "installed nothing may skip", red=True)
        session.exitstatus = pytest.ExitCode.TESTS_FAILED
