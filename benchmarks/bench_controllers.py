"""Wall time of 20 s ``FFSMTrack-v0`` episodes under each sliding-mode controller.

For every controller (and every FOSMC memory length asked for) this runs whole episodes of the
default env (time-varying scenario, unknown dynamics, disturbance), timing the episode
(``predict`` + ``env.step``) and, separately, the time spent inside ``predict``. It prints the
median over the repeats and the FOSMC / TD-LnSMC ratio of the episode times (the requirement is
at most 2 for the default FOSMC memory).

Usage: ``python benchmarks/bench_controllers.py [--repeats 5] [--fosmc-memory 2000 20000]``.
"""

from __future__ import annotations

import argparse
import statistics
import time
from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np

import ffsm_gym  # noqa: F401 - registers FFSMTrack-v0
from baselines import CONTROLLERS, make_controller


@dataclass(frozen=True)
class Options:
    """Benchmark options."""

    repeats: int = 5  #: timed episodes per controller (one untimed warm-up episode comes first)
    scenario: str = "time-varying"  #: env scenario
    #: extra FOSMC window lengths [samples] to time beside the default (full episode)
    fosmc_memory: tuple[int, ...] = field(default=(2000,))


@dataclass(frozen=True)
class Timing:
    """Median wall times of one controller's episodes [s]."""

    label: str
    episode: float  #: predict + env.step over the whole episode
    predict: float  #: the part spent in predict
    steps: int


def time_episode(controller: object, env: gym.Env) -> tuple[float, float, int]:
    """Run one episode; return its wall time, the time inside predict [s], and the step count."""
    obs, _ = env.reset(seed=0)
    start = np.ones(1, dtype=bool)
    in_predict, steps, done = 0.0, 0, False
    t0 = time.perf_counter()
    while not done:
        t1 = time.perf_counter()
        action, _ = controller.predict(obs, episode_start=start)  # type: ignore[attr-defined]
        in_predict += time.perf_counter() - t1
        start = np.zeros(1, dtype=bool)
        obs, _, terminated, truncated, _ = env.step(action)
        done = terminated or truncated
        steps += 1
    return time.perf_counter() - t0, in_predict, steps


def bench(label: str, controller: object, env: gym.Env, repeats: int) -> Timing:
    """Time ``repeats`` episodes after one warm-up episode (JIT compilation, caches)."""
    time_episode(controller, env)
    runs = [time_episode(controller, env) for _ in range(repeats)]
    return Timing(label, statistics.median(r[0] for r in runs), statistics.median(r[1] for r in runs),
                  runs[0][2])


def main(opts: Options) -> list[Timing]:
    """Run the benchmark and print one line per controller, then the FOSMC / TD-LnSMC ratios."""
    env = gym.make("FFSMTrack-v0", scenario=opts.scenario)
    timings = [bench(name, make_controller(name, env), env, opts.repeats) for name in CONTROLLERS]
    timings += [bench(f"fosmc[memory={m}]", make_controller("fosmc", env, memory=m), env, opts.repeats)
                for m in opts.fosmc_memory]
    print(f"{opts.scenario} scenario, median of {opts.repeats} episodes "
          f"({timings[0].steps} steps each)")
    print(f"{'controller':<22}{'episode [s]':>12}{'predict [s]':>13}{'predict/step [us]':>19}")
    for t in timings:
        print(f"{t.label:<22}{t.episode:>12.3f}{t.predict:>13.3f}{1e6 * t.predict / t.steps:>19.1f}")
    td = next(t for t in timings if t.label == "tdlnsmc")
    for t in timings:
        if t.label.startswith("fosmc"):
            print(f"ratio {t.label} / tdlnsmc: episode {t.episode / td.episode:.2f}, "
                  f"predict {t.predict / td.predict:.2f}")
    return timings


def parse_args() -> Options:
    """Read :class:`Options` from the command line."""
    defaults = Options()
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=defaults.repeats)
    parser.add_argument("--scenario", default=defaults.scenario)
    parser.add_argument("--fosmc-memory", type=int, nargs="*", default=list(defaults.fosmc_memory))
    args = parser.parse_args()
    return Options(args.repeats, args.scenario, tuple(args.fosmc_memory))


if __name__ == "__main__":
    main(parse_args())
