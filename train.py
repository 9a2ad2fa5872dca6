"""Train the PPO residual agent on top of TD-LnSMC (``agents.training``).

    python train.py                       # FFSMResidual-v0, agents/hyperparams/ppo.yml, seed 0
    python train.py --env-id FFSMResidualTDE-v0 --seed 1 --timesteps 200000 --out runs
    python train.py --algo sac            # agents/hyperparams/sac.yml
    python train.py --seeds 0-4 --out runs/residual    # five seeds, a local process pool
    python train.py --seeds 0-4 --backend ray --ray-address auto   # on a Ray cluster
    python train.py --resume runs/<run>/checkpoints/step_000400000

Ctrl-C saves ``checkpoints/interrupted`` in the run directory; ``--resume`` continues from any
checkpoint, with the settings of its ``config.json`` (``--timesteps`` sets a new total; the options
of :data:`RESUME_FIXED` are refused). With ``--seeds`` (not beside ``--seed``) each seed trains into
``<out>/<run name>_s<seed>``; rerunning the same command skips the finished seeds and resumes the
others from their newest checkpoint. Needs the ``rl`` extra
(``pip install -e ".[rl]"``); ``--backend ray`` the ``dist`` extra.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Final, NamedTuple

from agents.env import RESIDUAL_IDS
from agents.policy import ALGORITHMS
from agents.training import TrainSettings, train
from ffsm_lab.backends import BACKENDS, Backend
from ffsm_lab.cli import seed_list

#: Largest seed: SB3 seeds numpy's global generator, which takes ``[0, 2**32 - 1]``.
MAX_SEED: Final = 2**32 - 1
#: Options a resume takes from its checkpoint's ``config.json``, so refuses (their parser default is
#: ``None``, so an explicit value can be told from none; :class:`TrainSettings` fills in the defaults).
RESUME_FIXED: Final = ("env_id", "algo", "seed", "n_envs", "hyperparams", "eval_freq", "validation_episodes")


class TrainCommand(NamedTuple):
    """What the command line asks for: one run's settings, or several seeds on a backend."""

    settings: TrainSettings
    seeds: list[int] | None  #: ``--seeds`` (``None``: the one ``--seed`` of ``settings``)
    backend: Backend


def parse_args(argv: list[str] | None = None) -> TrainSettings:
    """Parse the command line into :class:`~agents.training.TrainSettings` (of ``--seed``)."""
    return parse_command(argv).settings


def parse_command(argv: list[str] | None = None) -> TrainCommand:
    """Parse the command line into a :class:`TrainCommand`."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    bases = ", ".join(f"{i} on {b}" for i, b in RESIDUAL_IDS.items())
    p.add_argument("--env-id", default=None, choices=list(RESIDUAL_IDS),
                   help=f"the residual task, by the controller under the residual (default "
                        f"{TrainSettings.env_id}): {bases}")
    p.add_argument("--algo", default=None, choices=list(ALGORITHMS),
                   help=f"learning algorithm (default {TrainSettings.algo})")
    p.add_argument("--timesteps", type=int, help="total agent steps (default: n_timesteps of the file)")
    p.add_argument("--seed", type=int, default=None,
                   help=f"seed of PPO, torch and the envs (default {TrainSettings.seed})")
    p.add_argument("--seeds", type=seed_list, default=None,
                   help="train several seeds: a range 0-4 or a list 0,2,7 (resumable, see above)")
    p.add_argument("--backend", choices=BACKENDS, default="local",
                   help="--seeds: where the seeds run: local (a process pool, default), ray, serial")
    p.add_argument("--workers", type=int, default=None,
                   help="--seeds: seeds trained at once (default: the CPU count)")
    p.add_argument("--ray-address", default=None,
                   help="--backend ray: 'auto' or ray://HOST:PORT (default: start a local Ray instance)")
    p.add_argument("--n-envs", type=int, help="parallel plants (default: n_envs of the file)")
    p.add_argument("--out", type=Path, default=Path("runs"), help="parent of the run directory")
    p.add_argument("--resume", type=Path, help="checkpoint directory to continue from")
    p.add_argument("--hyperparams", type=Path, default=None,
                   help="rl-zoo3 style YAML file (default: agents/hyperparams/<algo>.yml)")
    p.add_argument("--eval-freq", type=int, default=None,
                   help=f"agent steps between validations (default {TrainSettings.eval_freq})")
    p.add_argument("--checkpoint-freq", type=int, default=50_000, help="agent steps between checkpoints")
    p.add_argument("--run-name", help="run directory name (default <env id>_<algo>_s<seed>_<time>)")
    p.add_argument("--inline-validation", action="store_true",
                   help="validate in the training process (SB3's EvalCallback) instead of a second "
                        "process beside it (the same numbers)")
    p.add_argument("--validation-episodes", type=int, default=None,
                   help="validation episodes of the best-model selection "
                        f"(default {TrainSettings.validation_episodes})")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    a = p.parse_args(argv)
    for name in ("timesteps", "n_envs", "eval_freq", "checkpoint_freq", "workers", "validation_episodes"):
        value = getattr(a, name)
        if value is not None and value < 1:
            p.error(f"--{name.replace('_', '-')} must be positive, got {value}")
    if a.seed is not None and not 0 <= a.seed <= MAX_SEED:
        p.error(f"--seed must lie in [0, {MAX_SEED}] (numpy's global seed range), got {a.seed}")
    for name in ("out", "resume", "hyperparams"):
        value = getattr(a, name)
        if value is not None and "\0" in str(value):
            p.error(f"--{name} must not contain a NUL character, got {str(value)!r}")
    name = a.run_name
    if name is not None and (name in ("", ".", "..") or "\0" in name or Path(name).name != name):
        p.error(f"--run-name must be a plain directory name (no path separator or NUL, not '.' or '..'), "
                f"got {a.run_name!r}")
    if a.seeds is not None and a.resume is not None:
        p.error("--seeds resumes by itself (rerun the same command); it does not take --resume")
    if a.seeds is not None and a.seed is not None:
        p.error("--seeds gives every run its seed; it does not take --seed")
    fixed = [f"--{name.replace('_', '-')}" for name in RESUME_FIXED if getattr(a, name) is not None]
    if a.resume is not None and fixed:  # read from the checkpoint's config.json, so never silently ignored
        p.error(f"--resume continues its run with the settings of the checkpoint's config.json; "
                f"it does not take {', '.join(fixed)}")
    if a.seeds is not None and max(a.seeds) > MAX_SEED:
        p.error(f"--seeds must lie in [0, {MAX_SEED}], got {max(a.seeds)}")
    try:
        backend = Backend(a.backend, a.workers, a.ray_address)
    except ValueError as exc:
        p.error(str(exc))
    given = {name: getattr(a, name) for name in RESUME_FIXED if getattr(a, name) is not None}  # else defaults
    settings = TrainSettings(out=a.out, timesteps=a.timesteps, resume=a.resume,
                             checkpoint_freq=a.checkpoint_freq, run_name=a.run_name,
                             validation_worker=not a.inline_validation, progress_bar=not a.no_progress,
                             **given)
    return TrainCommand(settings, a.seeds, backend)


def main(argv: list[str] | None = None) -> int:
    """Run training; return the exit code."""
    command = parse_command(argv)
    try:
        if command.seeds is None:
            run_dirs = [train(command.settings)]
        else:
            from ffsm_lab.trainer import train_seeds

            run_dirs = train_seeds(command.settings, command.seeds, command.backend,
                                   progress=command.settings.progress_bar and sys.stderr.isatty())
    except KeyboardInterrupt:
        print("interrupted: rerun the same command to resume", file=sys.stderr)
        return 130
    except (FileNotFoundError, ValueError, ImportError, RuntimeError) as exc:
        print(f"train.py: error: {exc}", file=sys.stderr)
        return 2
    for run_dir in run_dirs:
        print(f"run directory: {run_dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
