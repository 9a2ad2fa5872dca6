"""Step-rate benchmark: ``FFSMTrack-v0`` vs ``Pendulum-v1``, and our dynamics step vs MuJoCo's ``mj_step``.

Measured in one run, interleaved across repeats (the order is rotated every repeat), medians reported:

- ``env.step`` of ``gymnasium.make("FFSMTrack-v0")`` (defaults, zero action, reset on episode end) and of
  ``gymnasium.make("Pendulum-v1")`` (zero action), both with Gymnasium's default wrappers;
- the raw dynamics step :func:`ffsm_gym.dynamics.step` (``B = 1``, the ideal Table 1 plant, no
  disturbance, zero torque) with ``euler`` and ``rk4``, and ``mujoco.mj_step`` on the equivalent MJCF
  (:func:`oracles.mujoco_model.build_mjcf`, the tests' oracle; same ``dt`` and integrator), both
  called from Python.

Goals: ``env.step`` at least as fast as ``Pendulum-v1``; the raw step at least as fast as ``mj_step``.

Usage: ``python benchmarks/bench_env.py [--steps N] [--repeats R]``.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np

import ffsm_gym  # noqa: F401  (registers FFSMTrack-v0)
from ffsm_gym import dynamics
from ffsm_gym.params import ChainParams

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the MuJoCo oracle lives there
from oracles import mujoco_model  # noqa: E402

DT = 0.001
Q0 = np.array([np.pi / 4, np.pi / 6, np.pi / 6])
QDOT0 = np.array([0.3, -0.5, 0.8])


def env_runner(env_id: str) -> Callable[[int], float]:
    """Return ``run(steps) -> seconds`` stepping ``gym.make(env_id)`` with zero action."""
    env = gym.make(env_id)
    action = np.zeros(env.action_space.shape, dtype=env.action_space.dtype)
    env.reset(seed=0)

    def run(steps: int) -> float:
        step, reset = env.step, env.reset
        start = time.perf_counter()
        for _ in range(steps):
            _, _, terminated, truncated, _ = step(action)
            if terminated or truncated:
                reset()
        return time.perf_counter() - start

    return run


def raw_runner(integrator: str) -> Callable[[int], float]:
    """Return ``run(steps) -> seconds`` calling :func:`ffsm_gym.dynamics.step` with ``B = 1``."""
    _, plant = dynamics.make_plant(ChainParams(), None, None)
    tau = np.zeros((1, 3))
    t = np.zeros(1)
    state = [Q0[None].copy(), QDOT0[None].copy()]

    def run(steps: int) -> float:
        step = dynamics.step
        q, qd = state
        start = time.perf_counter()
        for _ in range(steps):
            step(plant, q, qd, tau, t, DT, integrator, (q, qd))  # in place, like mj_step
        elapsed = time.perf_counter() - start
        state[:] = [q, qd]
        return elapsed

    return run


def mujoco_runner(integrator: str) -> Callable[[int], float]:
    """Return ``run(steps) -> seconds`` calling ``mujoco.mj_step`` on the equivalent model."""
    model, data = mujoco_model.load_model(ChainParams(), DT, integrator)
    mujoco_model.set_reduced_state(model, data, Q0, QDOT0)

    def run(steps: int) -> float:
        step = mujoco.mj_step
        start = time.perf_counter()
        for _ in range(steps):
            step(model, data)
        return time.perf_counter() - start

    return run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000, help="steps per measurement (default 20000)")
    parser.add_argument("--repeats", type=int, default=7, help="interleaved repeats (default 7)")
    args = parser.parse_args()
    if args.steps < 1 or args.repeats < 1:
        parser.error("--steps and --repeats must be positive")

    runners = {
        "FFSMTrack-v0 env.step": env_runner("FFSMTrack-v0"),
        "Pendulum-v1 env.step": env_runner("Pendulum-v1"),
        "dynamics.step euler (B=1)": raw_runner("euler"),
        "mujoco mj_step Euler": mujoco_runner("euler"),
        "dynamics.step rk4 (B=1)": raw_runner("rk4"),
        "mujoco mj_step RK4": mujoco_runner("rk4"),
    }
    warmup = min(args.steps, 2_000)
    for run in runners.values():  # numba compilation / cache load, gymnasium checker, caches
        run(warmup)

    names = list(runners)
    rates: dict[str, list[float]] = {name: [] for name in names}
    for r in range(args.repeats):
        for name in names[r % len(names):] + names[:r % len(names)]:
            rates[name].append(args.steps / runners[name](args.steps))

    print(f"steps per measurement: {args.steps}, repeats: {args.repeats} (interleaved), dt = {DT} s, "
          f"mujoco {mujoco.__version__}, gymnasium {gym.__version__}")
    print()
    header = f"{'measurement':<28} {'median steps/s':>15} {'min':>11} {'max':>11} {'us/step':>9}"
    print(header)
    print("-" * len(header))
    for name in names:
        med = statistics.median(rates[name])
        print(f"{name:<28} {med:>15,.0f} {min(rates[name]):>11,.0f} {max(rates[name]):>11,.0f} "
              f"{1e6 / med:>9.2f}")
    print()

    comparisons = [
        ("FFSM env / Pendulum-v1", "FFSMTrack-v0 env.step", "Pendulum-v1 env.step"),
        ("raw euler / mujoco Euler", "dynamics.step euler (B=1)", "mujoco mj_step Euler"),
        ("raw rk4 / mujoco RK4", "dynamics.step rk4 (B=1)", "mujoco mj_step RK4"),
    ]
    header = f"{'ratio (goal >= 1)':<28} {'of medians':>11} {'paired median':>14} {'goal':>6}"
    print(header)
    print("-" * len(header))
    for label, ours, theirs in comparisons:
        of_medians = statistics.median(rates[ours]) / statistics.median(rates[theirs])
        paired = statistics.median(a / b for a, b in zip(rates[ours], rates[theirs], strict=True))
        print(f"{label:<28} {of_medians:>11.3f} {paired:>14.3f} {'holds' if of_medians >= 1 else 'FAILS':>6}")


if __name__ == "__main__":
    main()
