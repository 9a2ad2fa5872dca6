"""Shared test helpers: the repository's scripts as modules, and the no-skip rule of CI.

With ``FFSM_FAIL_ON_SKIP=1`` (``.ci/run`` sets it, with every extra installed) a skipped test fails the
run: a skip there hides a broken module, not a missing optional package.
"""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parents[1]


def load_script(name: str) -> ModuleType:
    """Import a script of the repository root (``evaluate``, ``train``) by path."""
    path = ROOT / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"_script_{name}", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="session")
def evaluate_cli() -> ModuleType:
    """``evaluate.py`` as a module."""
    return load_script("evaluate")


@pytest.fixture(scope="session")
def train_cli() -> ModuleType:
    """``train.py`` as a module."""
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
