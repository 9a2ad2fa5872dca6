"""The residual agent against the four controllers: ``python -m ffsm_lab.residual_report RUN [RUN ...]``.

Writes ``reports/residual/`` (or ``--out``): the paper's nominal time-varying case and the constant
case (one deterministic episode each), held-out randomized episodes (the training distribution
``Randomization()`` with seeds never used in training), the learning curves and training times of
every run, a tidy ``metrics.csv`` and ``README.md``. Each RUN is a training run directory
(``train.py``'s output); its ``best/`` agent is evaluated. Every evaluation goes through
:func:`ffsm_gym.evaluation.evaluate_policy`, the recorder every other evaluation uses.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any, Final

import numpy as np

from ffsm_gym.files import atomic_directory
from ffsm_gym.metrics import MetricRow
from ffsm_gym.randomization import Randomization
from ffsm_lab.evaluate import Evaluation, evaluate_policy
from ffsm_lab.paper.study import paper_controllers
from ffsm_lab.records import write_metrics_csv
from ffsm_lab.registry import CASES
from ffsm_lab.tables import format_table

#: First seed of the held-out randomized episodes (training uses seeds 0..n_envs+2 and their streams).
HELD_OUT_SEED: Final = 900_000
GOAL_METRICS: Final = ("IAE", "IATE")


def _mean(rows: Sequence[MetricRow], policy: str, metric: str, joint: str) -> float:
    values = [r.value for r in rows if r.policy == policy and r.metric == metric and r.joint == joint
              and r.convention in ("integral", "-") and r.window == "full" and not r.diverged]
    return float(np.mean(values)) if values else float("nan")


def _misses(rows: Sequence[MetricRow], agent: str) -> list[str]:
    """Where ``agent`` fails the goal: IAE/IATE not below TD-LnSMC's, or ISE above, per joint."""
    fails = []
    for joint in ("q0", "q1", "q2"):
        for metric in (*GOAL_METRICS, "ISE"):
            ours, base = _mean(rows, agent, metric, joint), _mean(rows, "tdlnsmc", metric, joint)
            if not ours < base if metric in GOAL_METRICS else ours > base:
                fails.append(f"{metric} {joint} {ours:.4g} vs {base:.4g}")
    return fails


def _goal_lines(rows: Sequence[MetricRow], agents: Sequence[str]) -> list[str]:
    """Per agent: does it beat TD-LnSMC on IAE and IATE on every joint, without worse ISE?"""
    lines = []
    for agent in agents:
        fails = _misses(rows, agent)
        lines.append(f"- {agent}: " + ("**meets the goal**" if not fails else "misses: " + "; ".join(fails)))
    return lines


def _findings(evaluations: dict[str, list[Evaluation]], agents: list[str]) -> list[str]:
    """Data-driven summary: how many seeds meet the goal per case, and the size of the changes."""
    lines = ["## Findings", ""]
    for case, evals in evaluations.items():
        rows = [r for e in evals for r in e.rows]
        met = [a for a in agents if not _misses(rows, a)]
        ratios = {m: [_mean(rows, a, m, "q2") / _mean(rows, "tdlnsmc", m, "q2") for a in agents]
                  for m in ("IAE", "IATE")}
        tv = [sum(_mean(rows, a, "torque_tv", j) for j in ("q0", "q1", "q2"))
              / sum(_mean(rows, "tdlnsmc", "torque_tv", j) for j in ("q0", "q1", "q2")) for a in agents]
        lines.append(f"- **{case}**: {len(met)} of {len(agents)} seeds meet the goal"
                     + (f" ({', '.join(met)})" if met else "")
                     + f"; joint 2's IAE is {min(ratios['IAE']):.2f}-{max(ratios['IAE']):.2f} and its "
                     f"IATE {min(ratios['IATE']):.2f}-{max(ratios['IATE']):.2f} times TD-LnSMC's across the "
                     f"seeds; the torque total variation (sum over joints) is {min(tv):.2f}-{max(tv):.2f} "
                     "times TD-LnSMC's.")
    return lines


def _curve_lines(training: list[dict[str, Any]]) -> list[str]:
    """How each learning curve left and regained its first evaluation's return."""
    out = []
    for t in training:
        back = "never above it again"
        if t["recovered_at"]:
            back = f"first above it again at {t['recovered_at']:,} steps"
        out.append(f"- seed {t['seed']}: first evaluation {t['first']:.0f}, lowest {t['lowest']:.0f} at "
                   f"{t['lowest_at']:,} steps, {back}; best {t['best']:.0f}.")
    return out


def _spread_table(rows: Sequence[MetricRow], policies: Sequence[str]) -> str:
    """Mean +/- std over the randomized episodes (integral convention), policies as rows."""
    head = "| policy | " + " | ".join(f"{m} {j}" for m in ("ISE", "IAE", "IATE") for j in ("q0", "q1", "q2"))
    lines = [head + " | diverged |", "|---" * 11 + "|"]
    for p in policies:
        cells = []
        for m in ("ISE", "IAE", "IATE"):
            for j in ("q0", "q1", "q2"):
                v = [r.value for r in rows if r.policy == p and r.metric == m and r.joint == j
                     and r.convention == "integral" and r.window == "full" and not r.diverged]
                cells.append(f"{np.mean(v):.4g} +/- {np.std(v):.2g}" if v else "n/a")
        n_div = len({r.episode for r in rows if r.policy == p and r.diverged})
        lines.append(f"| {p} | " + " | ".join(cells) + f" | {n_div} |")
    return "\n".join(lines)


def _learning_curves(runs: Sequence[Path], path: Path) -> list[dict[str, Any]]:
    from ffsm_lab.plots import new_figure, save

    fig, axes = new_figure(1, figsize=(8, 4.5))
    ax = axes[0, 0]
    info = []
    for run in runs:
        curve = np.load(run / "eval" / "evaluations.npz")
        config = json.loads((run / "best" / "config.json").read_text())
        timing = json.loads((run / "train_time.json").read_text())
        steps, returns = curve["timesteps"], curve["results"].mean(axis=1)
        ax.plot(steps / 1e6, returns, label=f"seed {config['seed']}")
        low = int(np.argmin(returns))
        again = np.flatnonzero(returns[low:] > returns[0])
        info.append({"run": run.name, "seed": config["seed"], "best_at": config["num_timesteps"],
                     "first": float(returns[0]), "lowest": float(returns[low]), "lowest_at": int(steps[low]),
                     "recovered_at": int(steps[low + again[0]]) if len(again) else None,
                     "best": float(returns.max()),
                     "timesteps": timing["timesteps"], "seconds": timing["seconds"],
                     "steps_per_second": timing["steps_per_second"]})
    ax.set_xlabel("agent steps [millions] (1 agent step = 10 ms)")
    ax.set_ylabel("return on the nominal case [-]")
    ax.set_title("learning curves: deterministic return of one nominal 20 s episode")
    ax.grid(True, alpha=0.3)
    ax.legend()
    save(fig, path)
    return info


def run_comparison(runs: Sequence[Path], out: Path, n_random: int = 20, progress: bool = False) -> Path:
    """Evaluate every run's best agent and the controllers; write the report to ``out``."""
    runs = [Path(r) for r in runs]
    agents = {f"residual-ppo s{json.loads((r / 'best' / 'config.json').read_text())['seed']}": r / "best"
              for r in runs}
    randomized = replace(CASES["time-varying"], name="randomized",
                         label="randomized (training distribution, held-out seeds)",
                         env_items=(("randomization", Randomization()),))
    cases = [(CASES["time-varying"], 1, 0), (CASES["constant"], 1, 0),
             (randomized, n_random, HELD_OUT_SEED)]
    evaluations: dict[str, list[Evaluation]] = {}
    for scenario, episodes, seed in cases:
        evals = [evaluate_policy(name, scenario, episodes, seed, progress=progress)
                 for name in paper_controllers()]
        evals += [evaluate_policy("residual-ppo", scenario, episodes, seed, model_path=path, label=label,
                                  progress=progress) for label, path in agents.items()]
        evaluations[scenario.name] = evals
    with atomic_directory(out) as tmp:
        (tmp / "figures").mkdir()
        training = _learning_curves(runs, tmp / "figures" / "learning_curves.png")
        _figures(evaluations, tmp / "figures", next(iter(agents)))
        rows = [r for evals in evaluations.values() for e in evals for r in e.rows]
        write_metrics_csv(tmp / "metrics.csv", rows)
        (tmp / "README.md").write_text(_report(evaluations, list(agents), training, n_random))
    return out


def _figures(evaluations: dict[str, list[Evaluation]], directory: Path, agent: str) -> None:
    from ffsm_lab.plots import plot_joints

    for case in ("time-varying", "constant"):
        evals = {e.policy: e for e in evaluations[case]}
        traj = {p: evals[p].result.trajectories[0] for p in ("tdlnsmc", agent)}
        onset = evals["tdlnsmc"].result.onset
        plot_joints(traj, "errors", directory / f"{case}_errors.png", onset,
                    title=f"{case}: tracking error, TD-LnSMC and {agent}")
        plot_joints(traj, "errors", directory / f"{case}_errors_zoom.png", onset, xlim=(5.0, 20.0),
                    title=f"{case}: tracking error after the transient (5-20 s)")
        plot_joints(traj, "torques", directory / f"{case}_torques.png", onset,
                    title=f"{case}: applied torque, TD-LnSMC and {agent}")


def _report(evaluations: dict[str, list[Evaluation]], agents: list[str], training: list[dict[str, Any]],
            n_random: int) -> str:
    lines = ["# The PPO residual agent against the sliding-mode controllers", "",
             "Generated by `python -m ffsm_lab.residual_report "
             + " ".join(f"runs/{t['run']}" for t in training)
             + " --out reports/residual` (do not edit by hand). The agent adds a learned torque (at most "
             "50 N m per joint, held 10 ms) to TD-LnSMC's; it was trained on randomized disturbances and "
             "model mismatch (`ffsm_gym.randomization.Randomization`) and is evaluated here on the paper's "
             "nominal cases and on held-out randomized episodes. Metrics are true integrals "
             "(ISE rad^2 s, IAE rad s, IATE rad s^2) of the true error; lower is better.", "",
             "## Training", "",
             "| run | seed | agent steps | wall time [s] | agent steps/s | best model at step |",
             "|---|---|---|---|---|---|"]
    lines += [f"| {t['run']} | {t['seed']} | {t['timesteps']:,} | {t['seconds']:.0f} | "
              f"{t['steps_per_second']:,.0f} | {t['best_at']:,} |" for t in training]
    lines += ["", "Wall times on this 2-core machine, runs partly sharing the cores; the best model is "
              "the one with the highest return on the nominal case during training.", "",
              "![learning curves](figures/learning_curves.png)", "",
              "The first evaluation is after one update (about TD-LnSMC: zero initial residual):", "",
              *_curve_lines(training), ""]
    lines += _findings(evaluations, agents)
    lines += ["What was tried (seed 0, 1.5 M steps each, documented in `agents/residual.py`): an "
              "unweighted reward (the initial transient dominated, no gain on the base), the base attitude's "
              "error weighted 5x (q0's IATE stayed 5 % above TD-LnSMC's), 14x (barely learned) and 10x "
              "(the shipped setting); a learning rate of 1e-4 instead of 3e-4 (seeds 1 and 2 did not "
              "improve within 0.65 M steps). Seeds 1 and 2 were stopped at 1 M steps and resumed to 3 M "
              "(from checkpoints that predate exact resume, so their environments restarted).", ""]
    titles = {"time-varying": "Nominal time-varying case (the paper's)", "constant": "Constant case",
              "randomized": f"{n_random} held-out randomized episodes (mean over episodes)"}
    for case, evals in evaluations.items():
        rows = [r for e in evals for r in e.rows]
        lines += [f"## {titles[case]}", "",
                  "Goal: beat TD-LnSMC on IAE and IATE for every joint without worse ISE.", "",
                  *_goal_lines(rows, agents), "",
                  format_table(rows, "integral", "full", markdown=True), ""]
        if case == "randomized":
            lines += ["Mean +/- standard deviation over the episodes:", "",
                      _spread_table(rows, [e.policy for e in evals]), ""]
        else:
            lines += [f"![errors](figures/{case}_errors.png)", "",
                      f"![errors, zoom](figures/{case}_errors_zoom.png)", "",
                      f"![torques](figures/{case}_torques.png)", ""]
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: the run directories, ``--out``, ``--episodes``."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", type=Path, help="training run directories (train.py output)")
    p.add_argument("--out", type=Path, default=Path("reports/residual"), help="report directory")
    p.add_argument("--episodes", type=int, default=20, help="held-out randomized episodes (>= 1)")
    a = p.parse_args(argv)
    if a.episodes < 1:
        p.error(f"--episodes must be positive, got {a.episodes}")
    for run in a.runs:
        if not (run / "best" / "config.json").is_file() or not (run / "train_time.json").is_file():
            p.error(f"{run} is not a finished training run (needs best/ and train_time.json)")
    print(run_comparison(a.runs, a.out, a.episodes, progress=sys.stderr.isatty()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
