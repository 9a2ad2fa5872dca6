"""Train the PPO residual agent on top of TD-LnSMC (``agents.training``).

    python train.py                       # hyperparams/ppo.yml, seed 0, runs/<run name>/
    python train.py --timesteps 200000 --seed 1 --n-envs 16 --out runs
    python train.py --resume runs/<run>/checkpoints/step_000400000

Ctrl-C saves ``checkpoints/interrupted`` in the run directory; ``--resume`` continues from any
checkpoint. Needs the ``rl`` extra (``pip install -e ".[rl]"``).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Final

from agents.training import DEFAULT_HYPERPARAMS, TrainSettings, train

#: Largest seed: SB3 seeds numpy's global generator, which takes ``[0, 2**32 - 1]``.
MAX_SEED: Final = 2**32 - 1


def parse_args(argv: list[str] | None = None) -> TrainSettings:
    """Parse the command line into :class:`~agents.training.TrainSettings`."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--timesteps", type=int, help="total agent steps (default: n_timesteps of the file)")
    p.add_argument("--seed", type=int, default=0, help="seed of PPO, torch and the envs (default 0)")
    p.add_argument("--n-envs", type=int, help="parallel plants (default: n_envs of the file)")
    p.add_argument("--out", type=Path, default=Path("runs"), help="parent of the run directory")
    p.add_argument("--resume", type=Path, help="checkpoint directory to continue from")
    p.add_argument("--hyperparams", type=Path, default=DEFAULT_HYPERPARAMS, help="rl-zoo3 style YAML file")
    p.add_argument("--eval-freq", type=int, default=25_000, help="agent steps between evaluations")
    p.add_argument("--checkpoint-freq", type=int, default=50_000, help="agent steps between checkpoints")
    p.add_argument("--run-name", help="run directory name (default residual_ppo_s<seed>_<time>)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    a = p.parse_args(argv)
    for name in ("timesteps", "n_envs", "eval_freq", "checkpoint_freq"):
        value = getattr(a, name)
        if value is not None and value < 1:
            p.error(f"--{name.replace('_', '-')} must be positive, got {value}")
    if not 0 <= a.seed <= MAX_SEED:
        p.error(f"--seed must lie in [0, {MAX_SEED}] (numpy's global seed range), got {a.seed}")
    for name in ("out", "resume", "hyperparams"):
        value = getattr(a, name)
        if value is not None and "\0" in str(value):
            p.error(f"--{name} must not contain a NUL character, got {str(value)!r}")
    name = a.run_name
    if name is not None and (name in ("", ".", "..") or "\0" in name or Path(name).name != name):
        p.error(f"--run-name must be a plain directory name (no path separator or NUL, not '.' or '..'), "
                f"got {a.run_name!r}")
    return TrainSettings(out=a.out, hyperparams=a.hyperparams, timesteps=a.timesteps, seed=a.seed,
                         n_envs=a.n_envs, resume=a.resume, eval_freq=a.eval_freq,
                         checkpoint_freq=a.checkpoint_freq, run_name=a.run_name,
                         progress_bar=not a.no_progress)


def main(argv: list[str] | None = None) -> int:
    """Run training; return the exit code."""
    settings = parse_args(argv)
    try:
        run_dir = train(settings)
    except KeyboardInterrupt:
        return 130
    except (FileNotFoundError, ValueError) as exc:
        print(f"train.py: error: {exc}", file=sys.stderr)
        return 2
    print(f"run directory: {run_dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
