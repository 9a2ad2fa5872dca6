"""Evaluate the sliding-mode controllers and the residual PPO agent on FFSMTrack-v0.

A thin CLI: the work lives in :func:`ffsm_lab.evaluate.run_evaluation`,
:func:`ffsm_lab.paper.run.run_paper_study` and :func:`ffsm_lab.sweep.run.run_sweep`.

Examples::

    python evaluate.py --policy all                  # the four controllers (+ residual-ppo if trained)
    python evaluate.py --episodes 1000               # TD-LnSMC, 1000 episodes, batched
    python evaluate.py --study paper --out reports/paper   # regenerate the paper study report
    python evaluate.py --sweep default               # the robustness sweep report (reports/robustness)
"""

from __future__ import annotations

import argparse
import math
import shlex
import sys
import time
from pathlib import Path
from typing import Final

from baselines.gains import PRESETS
from ffsm_gym.metrics import CONVENTIONS
from ffsm_lab.evaluate import EvaluateOptions, run_evaluation
from ffsm_lab.registry import CASES, policies
from ffsm_lab.rollout import DEFAULT_THREADS
from ffsm_lab.sweep.spec import AXES, SWEEPS

#: The repository's report directories (the defaults of --study and --sweep default).
REPORTS: Final = Path(__file__).resolve().parent / "reports"

EPILOG = """\
the paper study (MODEL.md sections 4-6; about a minute):
  python evaluate.py --study paper [--out reports/paper]
regenerates reports/paper/ (README.md report, figures, metrics.csv). Only --out and --seed apply.

robustness sweeps (ffsm_lab.sweep; the default one takes about 3 minutes on 2 cores):
  python evaluate.py --sweep default [--out reports/robustness] [--seeds N] [--axes a,b]
  python evaluate.py --sweep quick [--out DIR]     # 2 values per axis, 1 seed: a smoke test
sweeps disturbance amplitude and frequency, model mismatch, measurement noise, payload and the
learned agents' period around the paper's time-varying case (table 2 gains), for every policy
whose model exists; writes metrics.csv, summary.csv, one figure per axis and README.md. Finished
points are kept in DIR/points/: an interrupted sweep (Ctrl-C) resumes where it stopped when rerun
with the same options. Only --out, --seed, --seeds, --axes, --threads and --no-plots apply; the
default --out is reports/robustness (default) or runs/sweep/<name>.

outputs: without --out, results go to runs/evaluate/<scenario>__<policy>__s<seed>__<time>/
(metrics.csv, trajectories.npz, figures).
"""


def positive_int(text: str) -> int:
    """Parse a positive integer (an argparse ``type``)."""
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text}")
    return value


def nonnegative_int(text: str) -> int:
    """Parse an integer >= 0 (an argparse ``type``: seeds)."""
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be a non-negative integer, got {text}")
    return value


def positive_float(text: str) -> float:
    """Parse a finite number > 0 (an argparse ``type``: durations in s)."""
    value = float(text)
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a positive finite number, got {text}")
    return value


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of ``evaluate.py``."""
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], epilog=EPILOG,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    table = policies()
    p.add_argument("--policy", default="tdlnsmc", choices=[*table, "all"],
                   help="policy to evaluate; 'all' = every controller, plus each learned policy whose "
                        "model exists (default: tdlnsmc): " + "; ".join(
                            f"{k}: {v.summary}" for k, v in table.items()))
    p.add_argument("--scenario", default="time-varying", choices=list(CASES),
                   help="evaluation case (default: time-varying): " + "; ".join(
                       f"{k}: {v.label}" for k, v in CASES.items()))
    p.add_argument("--gains", default=None, choices=list(PRESETS),
                   help="gain preset of the controllers that follow the case's gains, overriding the "
                        "case's (table 2 = paper-high, table 4 = paper-low)")
    p.add_argument("--episodes", type=positive_int, default=1,
                   help="episodes per policy, seeded seed + j (default: 1)")
    p.add_argument("--seed", type=nonnegative_int, default=None,
                   help="seed of episode 0 (default: the case's, 0 for the paper's cases)")
    p.add_argument("--convention", default="integral", choices=list(CONVENTIONS),
                   help="convention of the printed table: integral (rad^2 s, rad s, rad s^2) or paper "
                        "(sums over the 1 ms samples) (default: integral)")
    p.add_argument("--duration", type=positive_float, default=None,
                   help="episode length in s (default: the env's 20 s)")
    p.add_argument("--out", type=Path, default=None, help="output directory (written atomically)")
    p.add_argument("--no-plots", action="store_true", help="do not write figures")
    p.add_argument("--model", type=Path, default=None,
                   help="model directory of the learned --policy (default: its shipped model)")
    p.add_argument("--batch-size", type=positive_int, default=256,
                   help="most episodes stepped together (default: 256)")
    p.add_argument("--threads", type=positive_int, default=DEFAULT_THREADS,
                   help=f"numba threads of the batched env (default: {DEFAULT_THREADS}; more only help "
                        "on an otherwise idle machine with large batches)")
    p.add_argument("--study", choices=["paper"], default=None,
                   help="run the paper study instead (see below)")
    p.add_argument("--sweep", choices=list(SWEEPS), default=None,
                   help="run a robustness sweep instead (see below)")
    p.add_argument("--seeds", type=positive_int, default=None,
                   help="--sweep: episodes (seeds) per point (default: 3; quick: 1)")
    p.add_argument("--axes", default=None,
                   help="--sweep: comma-separated subset of the axes (default: all: "
                        + ",".join(AXES) + ")")
    return p


def main(argv: list[str] | None = None) -> int:
    """Parse ``argv``, run the evaluation or the study, print the result."""
    parser = build_parser()
    args = parser.parse_args(argv)
    start = time.perf_counter()
    if args.sweep is not None:
        return run_sweep_command(parser, args, sys.argv[1:] if argv is None else argv)
    if args.study == "paper":
        from ffsm_lab.paper.run import run_paper_study

        out = run_paper_study(args.out or REPORTS / "paper", seed=args.seed or 0, plots=not args.no_plots,
                              progress=None)
        print(f"wrote {out} in {time.perf_counter() - start:.1f} s")
        return 0
    out = args.out
    if out is None:
        stamp = time.strftime("%Y%m%d-%H%M%S")
        seed = "default" if args.seed is None else args.seed
        out = Path("runs") / "evaluate" / f"{args.scenario}__{args.policy}__s{seed}__{stamp}"
    overrides = () if args.duration is None else (("duration", args.duration),)
    options = EvaluateOptions(policy=args.policy, scenario=args.scenario, gains=args.gains,
                              episodes=args.episodes, seed=args.seed, convention=args.convention, out=out,
                              plots=not args.no_plots, model=args.model, batch_size=args.batch_size,
                              env_overrides=overrides, progress=None, num_threads=args.threads)
    try:
        report = run_evaluation(options)
    except (FileNotFoundError, ValueError) as exc:  # a missing --model is a usage error, not a crash
        parser.error(str(exc))
    print(report.table)
    for skipped in report.skipped:
        print(f"skipped: {skipped}")
    print(f"wrote {report.out_dir} in {time.perf_counter() - start:.1f} s")
    return 0


def run_sweep_command(parser: argparse.ArgumentParser, args: argparse.Namespace, argv: list[str]) -> int:
    """Run ``--sweep`` (see :mod:`ffsm_lab.sweep.run`); Ctrl-C keeps the finished points."""
    from ffsm_lab.sweep.run import run_sweep
    from ffsm_lab.sweep.spec import get_sweep

    try:
        sweep = get_sweep(args.sweep, seeds=args.seeds, seed=args.seed or 0,
                          axes=None if args.axes is None else [a.strip() for a in args.axes.split(",")])
    except ValueError as exc:
        parser.error(str(exc))
    default_out = REPORTS / "robustness" if args.sweep == "default" else Path("runs") / "sweep" / args.sweep
    out = args.out or default_out
    try:
        report = run_sweep(sweep, out, num_threads=args.threads, plots=not args.no_plots,
                           command=shlex.join(["python", "evaluate.py", *argv]))
    except FileNotFoundError as exc:
        parser.error(str(exc))
    except KeyboardInterrupt:
        print(f"\ninterrupted: finished points are kept in {Path(out) / 'points'}; rerun the same command "
              "to resume", file=sys.stderr)
        return 130
    print(f"wrote {report.out_dir}: {report.points} points ({report.computed} evaluated, {report.reused} "
          f"reused) in {report.seconds:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
