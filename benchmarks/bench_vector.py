"""Batched-simulation benchmark: aggregate env-steps per second of the batched ``FFSMTrack-v0``.

From one run, interleaved across repeats, medians reported, for N = 1, 16, 64, 256, 1024:

- the natively batched env, ``gymnasium.make_vec(..., vectorization_mode="vector_entry_point")``;
- Gymnasium's ``SyncVectorEnv`` of single envs (``vectorization_mode="sync"``);
- and, as the yardstick, MuJoCo's ``mj_step`` on the equivalent model (:mod:`oracles.mujoco_model`,
  explicit Euler there is MuJoCo's semi-implicit ``Euler``) stepping one model at a time from Python.

By default a batch of at least ``PARALLEL_MIN_BATCH`` (128) is spread over numba's threads;
``--parallel both`` also measures those sizes with ``parallel=False`` (one thread) beside the default.
Run it with ``NUMBA_NUM_THREADS=1`` too, to see what the threads buy. ``--drawn-references`` also
measures the batched env with ``reference_randomization`` (one reference per sub-environment, from
the formula instead of the shared table).

Goals at N = 256: batched >= 10x MuJoCo's one-at-a-time rate and >= 30x ``SyncVectorEnv``.

Usage: ``python benchmarks/bench_vector.py [--seconds S] [--repeats R] [--sizes 1 16 ...]``.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import gymnasium as gym
import numba
import numpy as np
from bench_env import mujoco_runner  # the same MuJoCo yardstick as bench_env (this folder)

import ffsm_gym  # noqa: F401  (registers FFSMTrack-v0)
from ffsm_gym.randomization import ReferenceRandomization
from ffsm_gym.vector import PARALLEL_MIN_BATCH


def vector_runner(num_envs: int, mode: str, **kwargs: object) -> Callable[[int], float]:
    """Return ``run(steps) -> seconds`` stepping ``make_vec`` with zero action."""
    env = gym.make_vec("FFSMTrack-v0", num_envs=num_envs, vectorization_mode=mode, **kwargs)
    env.reset(seed=0)
    action = np.zeros(env.action_space.shape, dtype=np.float32)

    def run(steps: int) -> float:
        start = time.perf_counter()
        for _ in range(steps):
            env.step(action)
        return time.perf_counter() - start

    return run


def measure(runners: dict[str, tuple[Callable[[int], float], int]], seconds: float,
            repeats: int) -> dict[str, list[float]]:
    """Env-steps per second of each runner, ``repeats`` times, in rotating order."""
    plan = {}
    for name, (run, _) in runners.items():
        run(5)  # warm up (compilation, caches)
        per_call = run(20) / 20
        plan[name] = max(5, int(seconds / max(per_call, 1e-9)))
    rates: dict[str, list[float]] = {name: [] for name in runners}
    names = list(runners)
    for r in range(repeats):
        for name in names[r % len(names):] + names[:r % len(names)]:
            run, width = runners[name]
            rates[name].append(plan[name] * width / run(plan[name]))
    return rates


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=0.5, help="time per measurement (default 0.5 s)")
    parser.add_argument("--repeats", type=int, default=5, help="interleaved repeats (default 5)")
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 16, 64, 256, 1024])
    parser.add_argument("--parallel", choices=["default", "both"], default="default",
                        help=f"also measure parallel=False at N >= {PARALLEL_MIN_BATCH}")
    parser.add_argument("--drawn-references", action="store_true",
                        help="also measure the batched env with a reference drawn per sub-environment")
    args = parser.parse_args()
    if args.seconds <= 0 or args.repeats < 1 or min(args.sizes) < 1:
        parser.error("--seconds, --repeats and --sizes must be positive")

    runners: dict[str, tuple[Callable[[int], float], int]] = {
        "mujoco mj_step (one model)": (mujoco_runner("euler"), 1)}
    for n in args.sizes:
        runners[f"batched N={n}"] = (vector_runner(n, "vector_entry_point"), n)
        runners[f"SyncVectorEnv N={n}"] = (vector_runner(n, "sync"), n)
        if args.parallel == "both" and n >= PARALLEL_MIN_BATCH:
            runners[f"serial N={n}"] = (vector_runner(n, "vector_entry_point", parallel=False), n)
        if args.drawn_references:
            runners[f"drawn N={n}"] = (vector_runner(n, "vector_entry_point",
                                                     reference_randomization=ReferenceRandomization()), n)
    rates = measure(runners, args.seconds, args.repeats)
    med = {name: statistics.median(v) for name, v in rates.items()}
    mj = med["mujoco mj_step (one model)"]

    print(f"{args.repeats} interleaved repeats of ~{args.seconds} s each; numba threads: "
          f"{numba.get_num_threads()} ({numba.threading_layer()}); gymnasium {gym.__version__}")
    print(f"MuJoCo mj_step, one model at a time: {mj:,.0f} steps/s\n")
    header = (f"{'N':>6} {'batched env-steps/s':>20} {'SyncVectorEnv':>15} {'batched/Sync':>13} "
              f"{'batched/MuJoCo':>15}")
    print(header)
    print("-" * len(header))
    for n in args.sizes:
        b, s = med[f"batched N={n}"], med[f"SyncVectorEnv N={n}"]
        line = f"{n:>6} {b:>20,.0f} {s:>15,.0f} {b / s:>13.1f} {b / mj:>15.1f}"
        if f"serial N={n}" in med:
            one = med[f"serial N={n}"]
            line += f"   parallel=False: {one:,.0f} (the default is {b / one:.2f}x)"
        if f"drawn N={n}" in med:
            drawn = med[f"drawn N={n}"]
            line += f"   drawn references: {drawn:,.0f} ({drawn / b:.2f}x)"
        print(line)
    if 256 in args.sizes:
        b, s = med["batched N=256"], med["SyncVectorEnv N=256"]
        verdict = {True: "holds", False: "FAILS"}
        print(f"\ngoal at N=256: batched/MuJoCo {b / mj:.1f} (>= 10: {verdict[b / mj >= 10]}), "
              f"batched/Sync {b / s:.1f} (>= 30: {verdict[b / s >= 30]})")


if __name__ == "__main__":
    main()
