"""PPO training throughput: agent steps per second on the residual env vs on ``Pendulum-v1``.

Same PPO settings for both (``hyperparams/ppo.yml``'s n_envs, n_steps, batch_size, n_epochs, network;
VecNormalize; one torch thread), measured in one run, alternating, medians of the repeats. The
residual env is :class:`agents.vec_env.ResidualVecEnv` (randomized training episodes); Pendulum is
SB3's ``make_vec_env("Pendulum-v1")`` (a ``DummyVecEnv``). The residual env and the PPO settings are
built as ``train.py`` builds them (:func:`agents.training.make_train_env`), for each ``--env-id``
(default: every registered residual id), all interleaved with Pendulum in one run. Goal: each residual
env costs PPO at most 10 % of its Pendulum throughput (ratio of the medians >= 0.9;
``docs/performance.md``). The median of each repeat's own ratio is printed beside it.

Usage: ``python benchmarks/bench_ppo.py [--steps N] [--repeats R] [--env-id ID ...]``.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecNormalize

from agents.env import AGENT_IDS
from agents.training import (
    DEFAULT_HYPERPARAMS,
    TrainSettings,
    load_hyperparams,
    make_train_env,
    run_config,
    schedules,
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=32_768, help="agent steps per measurement")
    parser.add_argument("--repeats", type=int, default=3, help="alternating repeats")
    parser.add_argument("--env-id", choices=list(AGENT_IDS), nargs="+", default=list(AGENT_IDS),
                        help="the residual tasks (their sections of ppo.yml)")
    args = parser.parse_args()
    if args.steps < 1 or args.repeats < 1:
        parser.error("--steps and --repeats must be positive")
    torch.set_num_threads(1)
    runs = {env_id: run_config(TrainSettings(env_id=env_id), load_hyperparams(DEFAULT_HYPERPARAMS, env_id),
                               DEFAULT_HYPERPARAMS) for env_id in args.env_id}
    first = runs[args.env_id[0]]
    n_envs, norm, ppo_kwargs = first["n_envs"], first["normalize"], schedules(first["hyper"])
    makers = {"Pendulum-v1": (lambda: VecNormalize(make_vec_env("Pendulum-v1", n_envs=n_envs, seed=0),
                                                   gamma=ppo_kwargs.get("gamma", 0.99), **norm), first)}
    for env_id, run in runs.items():
        makers[env_id] = (lambda run=run: make_train_env(run, seed=0), run)
    models = {}
    for name, (make, run) in makers.items():
        print(f"warming up {name} ...", flush=True)
        models[name] = PPO(run["policy"], make(), seed=0, device="cpu", policy_kwargs=run["policy_kwargs"],
                           verbose=0, **schedules(run["hyper"]))
        models[name].learn(ppo_kwargs["n_steps"] * n_envs)  # warm-up: compilation, first update
    rates: dict[str, list[float]] = {name: [] for name in models}
    for r in range(args.repeats):
        for name in (list(models) if r % 2 == 0 else list(models)[::-1]):
            start = time.perf_counter()
            models[name].learn(args.steps, reset_num_timesteps=False)
            rates[name].append(args.steps / (time.perf_counter() - start))
        print(f"repeat {r + 1}/{args.repeats} done", flush=True)
    print(f"PPO with n_envs={n_envs}, n_steps={ppo_kwargs['n_steps']}, "
          f"batch_size={ppo_kwargs['batch_size']}, n_epochs={ppo_kwargs['n_epochs']}; "
          f"{args.repeats} repeats of {args.steps} agent steps, 1 torch thread")
    for name, values in rates.items():
        print(f"{name:<22} median {statistics.median(values):>9,.0f} agent steps/s   "
              f"(min {min(values):,.0f}, max {max(values):,.0f})")
    pendulum = statistics.median(rates["Pendulum-v1"])
    for env_id in args.env_id:
        ratio = statistics.median(rates[env_id]) / pendulum
        # the same ratio repeat by repeat (each against the Pendulum run of its own round): robust to drift
        paired = statistics.median(x / p for x, p in zip(rates[env_id], rates["Pendulum-v1"], strict=True))
        verdict = "holds" if ratio >= 0.9 else "FAILS"
        print(f"ratio {env_id} / Pendulum: {ratio:.2f} (goal >= 0.90: {verdict}); "
              f"median of the repeats' own ratios {paired:.2f}")


if __name__ == "__main__":
    main()
