"""The adaptive report's goals, checked on constructed metric rows whose ratios are known by design."""

from __future__ import annotations

import numpy as np
import pytest

from ffsm_gym.metrics import MetricRow
from ffsm_lab.adaptive_report import PAPER, TUNED, oracles, seed_goals, standings
from ffsm_lab.deployment_report import CONDITIONS

JOINTS = ("q0", "q1", "q2")


def rows_for(policy, case, iae, iate, tv, episodes=8, spread=0.01, seed=0):
    """Rows whose per-episode summed IAE, IATE and TV are ``iae``, ``iate``, ``tv`` times 1 +/- ``spread``."""
    rng = np.random.default_rng(seed)
    out = []
    for e in range(episodes):
        f = 1.0 + spread * rng.uniform(-1, 1)
        for metric, total in (("IAE", iae * f), ("IATE", iate * f), ("torque_tv", tv)):
            convention = "-" if metric == "torque_tv" else "integral"
            for joint in JOINTS:
                out.append(MetricRow(joint, metric, convention, "full", total / 3, "", policy, case, e, e,
                                     100, False))
    return out


def table(agent_ratio, peer_ratio=(0.95, 0.93), oracle_ratio=0.7, agent_tv=1.0, paper_ratio=0.9):
    """Rows for TD-LnSMC (ratio 1), the tuned peers, the oracles and one agent seed on every case."""
    rows = []
    for case in (*CONDITIONS, *PAPER):
        n = 1 if case in PAPER else 8
        rows += rows_for("tdlnsmc", case, 1.0, 2.0, 10.0, n, spread=0.0)
        for peer, r in zip(TUNED, peer_ratio, strict=True):
            rows += rows_for(peer, case, r, 2.0 * r, 10.0, n, seed=1)
        for oracle in oracles(case):
            rows += rows_for(oracle, case, oracle_ratio, 2.0 * oracle_ratio, 10.0, n, seed=2)
        ratio = paper_ratio if case in PAPER else agent_ratio
        rows += rows_for("adaptive-ppo s0", case, ratio, 2.0 * ratio, 10.0 * agent_tv, n, seed=3)
    return rows


def test_an_agent_clearly_below_both_peers_meets_goal_1_and_closes_its_share_of_the_gap():
    rows = table(agent_ratio=0.80)
    goals = seed_goals(rows, standings(rows), "adaptive-ppo s0")
    assert goals.mix and not goals.failures and goals.mix_margin > 0
    # gap: best peer 0.93, oracle 0.70, agent 0.80: (0.93 - 0.80) / (0.93 - 0.70) = 0.565 (spread 1 %)
    assert goals.gap == pytest.approx(0.13 / 0.23, abs=0.03)
    assert goals.corners and goals.corner_worst == pytest.approx(0.80 / 0.95, abs=0.02)
    assert goals.paper and goals.paper_worst == pytest.approx(0.9, abs=0.02)


@pytest.mark.parametrize(("kwargs", "field", "expected"), [
    ({"agent_ratio": 0.94}, "mix", False),          # between the peers: intervals overlap
    ({"agent_ratio": 0.80, "agent_tv": 1.3}, "failures", CONDITIONS),  # TV 1.3x > 1.25x everywhere
    ({"agent_ratio": 0.985}, "corners", False),     # 0.985 / 0.95 = 1.037 > 1.02
    ({"agent_ratio": 0.80, "paper_ratio": 1.05}, "paper", False),
])
def test_each_goal_fails_when_its_condition_is_planted(kwargs, field, expected):
    rows = table(**kwargs)
    goals = seed_goals(rows, standings(rows), "adaptive-ppo s0")
    assert getattr(goals, field) == expected


@pytest.mark.slow  # writes the 24-seed report twice (bootstrap intervals): about 30 s
def test_adding_to_a_report_evaluates_only_the_seeds_it_does_not_hold(tmp_path, monkeypatch):
    """``--add`` on the committed report evaluates only the run whose rows were taken out.

    No peer is evaluated again, and the report written from the kept and the new rows is the one it was.
    """
    import shutil
    from pathlib import Path

    from ffsm_lab import adaptive_report
    from ffsm_lab.records import read_metrics_csv, write_metrics_csv
    from ffsm_lab.schedule_probe import read_probes

    committed = Path(__file__).resolve().parents[1] / "reports" / "adaptive"
    if not (committed / "metrics.csv").is_file():
        pytest.skip("no committed adaptive report")
    out = tmp_path / "adaptive"
    shutil.copytree(committed, out)
    readme = adaptive_report.rerender(out, plots=False).joinpath("README.md").read_text()
    rows = read_metrics_csv(out / "metrics.csv")
    taken = "adaptive-ppo s3"
    write_metrics_csv(out / "metrics.csv", [r for r in rows if r.policy != taken])
    calls = []

    def fake_evaluate(runs, episodes, backend=None, peers=True):
        calls.append(([r.label for r in runs], peers))
        return [r for r in rows if r.policy in {run.label for run in runs}]

    monkeypatch.setattr(adaptive_report, "evaluate", fake_evaluate)
    probes = out / adaptive_report.PROBES_FILE  # the shipped models' probes, as committed
    monkeypatch.setattr(adaptive_report, "shipped_probes",
                        lambda: read_probes(probes) if probes.is_file() else [])
    episodes = max(r.episode for r in rows if r.case == CONDITIONS[0]) + 1
    command = readme.split("`", 2)[1]
    adaptive_report.run_adaptive_report([out / "runs"], out, episodes, plots=False, command=command, add=True)
    assert calls == [([taken], False)]
    assert (out / "README.md").read_text() == readme
    with pytest.raises(ValueError, match="pass --episodes"):
        adaptive_report.run_adaptive_report([out / "runs"], out, episodes + 1, plots=False, add=True)
