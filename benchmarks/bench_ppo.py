"""PPO training throughput: agent steps per second on the residual env vs on ``Pendulum-v1``.

Same PPO settings for both (``hyperparams/ppo.yml``'s n_envs, n_steps, batch_size, n_epochs, network;
VecNormalize; one torch thread), measured in one run, alternating, medians of the repeats. The
residual env is :class:`agents.vec_env.ResidualVecEnv` (randomized training episodes); Pendulum is
SB3's ``make_vec_env("Pendulum-v1")`` (a ``DummyVecEnv``). The residual env and the PPO settings are
built as ``train.py`` builds them (:func:`agents.training.make_train_env`), for ``--env-id``. Goal: the
residual env costs PPO at most 20 % of its Pendulum throughput (ratio >= 0.8; not met, see
``docs/performance.md``).

Usage: ``python benchmarks/bench_ppo.py [--steps N] [--repeats R] [--env-id ID]``.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecNormalize

from agents.env import RESIDUAL_IDS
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
    parser.add_argument("--env-id", choices=list(RESIDUAL_IDS), default="FFSMResidual-v0",
                        help="the residual task (its section of ppo.yml)")
    args = parser.parse_args()
    if args.steps < 1 or args.repeats < 1:
        parser.error("--steps and --repeats must be positive")
    torch.set_num_threads(1)
    run = run_config(TrainSettings(env_id=args.env_id), load_hyperparams(DEFAULT_HYPERPARAMS, args.env_id),
                     DEFAULT_HYPERPARAMS)
    n_envs, norm, ppo_kwargs = run["n_envs"], run["normalize"], schedules(run["hyper"])
    makers = {
        "Pendulum-v1": lambda: VecNormalize(make_vec_env("Pendulum-v1", n_envs=n_envs, seed=0),
                                            gamma=ppo_kwargs.get("gamma", 0.99), **norm),
        args.env_id: lambda: make_train_env(run, seed=0),
    }
    models = {}
    for name, make in makers.items():
        models[name] = PPO(run["policy"], make(), seed=0, device="cpu",
                           policy_kwargs=run["policy_kwargs"], verbose=0, **ppo_kwargs)
        models[name].learn(ppo_kwargs["n_steps"] * n_envs)  # warm-up: compilation, first update
    rates: dict[str, list[float]] = {name: [] for name in models}
    for r in range(args.repeats):
        for name in (list(models) if r % 2 == 0 else list(models)[::-1]):
            start = time.perf_counter()
            models[name].learn(args.steps, reset_num_timesteps=False)
            rates[name].append(args.steps / (time.perf_counter() - start))
    print(f"PPO with n_envs={n_envs}, n_steps={ppo_kwargs['n_steps']}, "
          f"batch_size={ppo_kwargs['batch_size']}, n_epochs={ppo_kwargs['n_epochs']}; "
          f"{args.repeats} repeats of {args.steps} agent steps, 1 torch thread")
    for name, values in rates.items():
        print(f"{name:<20} median {statistics.median(values):>9,.0f} agent steps/s   "
              f"(min {min(values):,.0f}, max {max(values):,.0f})")
    ratio = statistics.median(rates[args.env_id]) / statistics.median(rates["Pendulum-v1"])
    verdict = "holds" if ratio >= 0.8 else "FAILS"
    print(f"ratio {args.env_id} / Pendulum: {ratio:.2f} (goal >= 0.80: {verdict})")


if __name__ == "__main__":
    main()
