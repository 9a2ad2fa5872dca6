"""Every benchmark script still imports and parses its command line (``--help``).

The benchmarks are not run by the suite (their figures are timings), so nothing else notices when a
refactor renames what they import: ``bench_ppo.py`` and ``bench_controllers.py`` both broke that way.
Each script is run as ``python benchmarks/<name>.py --help`` would run it (its folder first on
``sys.path``), in this process. A missing optional third-party package skips (CI installs them all
and fails on a skip, ``conftest.py``); any other import error fails.
"""

from __future__ import annotations

import runpy
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
#: the repository's own top-level modules: failing to import one of them is a bug, never a skip
PROJECT_MODULES = {"ffsm_gym", "baselines", "agents", "ffsm_lab", "oracles", "support"}


def _scripts() -> list[Path]:
    return sorted(BENCHMARKS.glob("bench_*.py"))


def test_the_benchmark_folder_is_found() -> None:
    assert len(_scripts()) >= 6


@pytest.mark.parametrize("script", _scripts(), ids=lambda p: p.stem)
def test_a_benchmark_imports_and_answers_help(script: Path, monkeypatch: pytest.MonkeyPatch,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr(sys, "argv", [str(script), "--help"])
    monkeypatch.syspath_prepend(str(BENCHMARKS))
    local = {p.stem for p in BENCHMARKS.glob("*.py")}
    try:
        with pytest.raises(SystemExit) as exit_info:
            runpy.run_path(str(script), run_name="__main__")
    except ModuleNotFoundError as error:
        top = (error.name or "").split(".")[0]
        if top in PROJECT_MODULES or top in local:
            raise
        pytest.skip(f"{script.name} needs the optional package {top!r}")
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("usage:") and script.name in out
