"""PPO training of the residual agent: settings, environments, callbacks, interruption and resume.

``train.py`` is the command line; everything it does is :func:`train` with a :class:`TrainSettings`.
Hyperparameters come from a YAML file in rl-zoo3's layout (``hyperparams/ppo.yml``: one top-level
key per env id, PPO keyword arguments below it, ``policy_kwargs`` as a Python ``dict(...)`` string,
``normalize`` as a dict string, ``env_kwargs`` for the residual interface).
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import json
import platform
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np
import yaml

from agents.files import read_config, save_agent
from agents.interface import ResidualConfig
from ffsm_gym.randomization import Randomization

#: The hyperparameter file's key for this task.
ENV_ID: Final = "FFSMResidual-v0"
#: The packaged hyperparameter file (``agents/hyperparams/ppo.yml``).
DEFAULT_HYPERPARAMS: Final = Path(str(importlib.resources.files("agents") / "hyperparams" / "ppo.yml"))
#: PPO keyword arguments taken from the hyperparameter file.
PPO_KEYS: Final = ("n_steps", "batch_size", "n_epochs", "gamma", "gae_lambda", "clip_range", "ent_coef",
                   "vf_coef", "max_grad_norm", "learning_rate", "target_kl")
#: The file of a checkpoint that makes a resume exact (environments and RNG states).
RESUME_FILE: Final = "resume.pkl"
#: Keys of the file that are not PPO keyword arguments.
META_KEYS: Final = ("n_envs", "n_timesteps", "policy", "policy_kwargs", "normalize", "env_kwargs")


@dataclass(frozen=True)
class TrainSettings:
    """What one training run does (the command-line options of ``train.py``)."""

    out: Path = Path("runs")  #: run directory parent; the run goes to ``out/<run name>``
    hyperparams: Path = DEFAULT_HYPERPARAMS  #: rl-zoo3 style YAML file
    timesteps: int | None = None  #: total agent steps (default: the file's ``n_timesteps``)
    seed: int = 0  #: seeds PPO, torch and every environment
    n_envs: int | None = None  #: parallel plants (default: the file's ``n_envs``)
    resume: Path | None = None  #: a checkpoint directory to continue from
    eval_freq: int = 25_000  #: [agent steps, all envs] between evaluations on the nominal case
    checkpoint_freq: int = 50_000  #: [agent steps, all envs] between checkpoints
    run_name: str | None = None  #: default ``residual_ppo_s<seed>_<UTC time>``
    progress_bar: bool = True  #: show SB3's progress bar
    extra: dict[str, Any] = field(default_factory=dict)  #: overrides of hyperparameter keys


def load_hyperparams(path: Path, env_id: str = ENV_ID) -> dict[str, Any]:
    """Read the ``env_id`` section of an rl-zoo3 style hyperparameter file.

    Raises:
        FileNotFoundError: if the file does not exist.
        ValueError: naming the file and key if the section is missing or a key is unknown.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"hyperparameter file {path} does not exist")
    with open(path) as f:
        doc = yaml.safe_load(f)
    if not isinstance(doc, dict) or env_id not in doc:
        raise ValueError(f"{path} has no section {env_id!r}")
    params = dict(doc[env_id])
    unknown = set(params) - set(PPO_KEYS) - set(META_KEYS)
    if unknown:
        raise ValueError(f"{path}: unknown key(s) {sorted(unknown)} in {env_id}; valid: "
                         f"{sorted(PPO_KEYS + META_KEYS)}")
    for key in ("policy_kwargs", "normalize"):
        if isinstance(params.get(key), str):
            params[key] = _parse_dict(path, key, params[key])
    return params


def _parse_dict(path: Path, key: str, text: str) -> dict[str, Any]:
    """Evaluate rl-zoo3's ``dict(...)`` / ``{...}`` strings with nothing but ``dict`` in scope."""
    try:
        value = eval(text, {"__builtins__": {}}, {"dict": dict, "True": True, "False": False})  # noqa: S307
    except Exception as exc:
        raise ValueError(f"{path}: {key} is not a dict expression: {text!r} ({exc})") from None
    if not isinstance(value, dict):
        raise ValueError(f"{path}: {key} must be a dict, got {text!r}")
    return value


def _run_config(settings: TrainSettings, params: dict[str, Any]) -> dict[str, Any]:
    """The JSON-serializable record of everything that defines the run."""
    env_kwargs = dict(params.get("env_kwargs") or {})
    randomize = env_kwargs.pop("randomize", True)
    residual = ResidualConfig(**env_kwargs)
    import stable_baselines3
    import torch

    return {
        "residual": dataclasses.asdict(residual),
        "randomization": dataclasses.asdict(Randomization()) if randomize else None,
        "ppo": {k: params[k] for k in PPO_KEYS if k in params},
        "policy": params.get("policy", "MlpPolicy"),
        "policy_kwargs": params.get("policy_kwargs", {}),
        "normalize": params.get("normalize", {"norm_obs": True, "norm_reward": True}),
        "n_envs": settings.n_envs or int(params.get("n_envs", 16)),
        "timesteps": int(settings.timesteps or float(params.get("n_timesteps", 1e6))),
        "seed": settings.seed,
        "hyperparams_file": _display_path(settings.hyperparams),
        "versions": {"python": platform.python_version(), "torch": torch.__version__,
                     "stable_baselines3": stable_baselines3.__version__, "numpy": np.__version__},
    }


def resume_state(train_env: Any) -> dict[str, Any]:
    """What a checkpoint needs beyond the model file for an exact resume.

    The environments under the ``VecMonitor`` and ``VecNormalize`` (plants, TD-LnSMC memories, the
    plants' RNGs), the monitor's episode counters, the running returns of the reward normalization,
    and the torch, numpy and Python RNG states (PPO's minibatch order and action sampling).
    """
    import random

    import torch

    rng = {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}
    monitor = train_env.venv  # VecMonitor: its class attributes do not pickle, its counters do
    counters = {k: getattr(monitor, k) for k in _MONITOR_COUNTERS}
    return {"env": monitor.venv, "monitor": counters, "returns": train_env.returns, "rng": rng}


_MONITOR_COUNTERS: Final = ("episode_returns", "episode_lengths", "episode_count")


def _restore_rng(rng: dict[str, Any]) -> None:
    import random

    import torch

    torch.set_rng_state(rng["torch"])
    np.random.set_state(rng["numpy"])
    random.setstate(rng["python"])


def _display_path(path: Path) -> str:
    """``path`` as recorded in a run's config (machine-independent where possible).

    Relative to the package or to the working directory if inside them, else as given.
    """
    resolved = Path(path).resolve()
    for root, prefix in ((DEFAULT_HYPERPARAMS.parents[1], "agents/"), (Path.cwd(), "")):
        try:
            return prefix + str(resolved.relative_to(root.resolve()))
        except ValueError:
            continue
    return str(path)


def make_envs(config: dict[str, Any], seed: int) -> tuple[Any, Any]:
    """Training env (randomized, normalized) and evaluation env (the paper's nominal case)."""
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from agents.vec_env import ResidualVecEnv

    residual = ResidualConfig(**config["residual"])
    rand = config["randomization"]
    train_env = ResidualVecEnv(config["n_envs"], residual,
                               randomization=None if rand is None else Randomization(**rand))
    train_env.seed(seed)
    norm = config["normalize"]
    train_env = VecNormalize(VecMonitor(train_env), gamma=config["ppo"].get("gamma", 0.99), **norm)
    eval_env = ResidualVecEnv(1, residual)  # nominal: the paper's disturbance and unknown dynamics
    eval_env.seed(seed + 10_000)
    eval_env = VecNormalize(VecMonitor(eval_env), training=False, norm_reward=False,
                            norm_obs=norm.get("norm_obs", True))
    return train_env, eval_env


def _callbacks(run_dir: Path, config: dict[str, Any], train_env: Any, eval_env: Any,
               settings: TrainSettings) -> list[Any]:
    from stable_baselines3.common.callbacks import BaseCallback, EvalCallback

    class SaveAgent(BaseCallback):
        """Save the agent directory (model + normalization + config) to ``target``."""

        def __init__(self, target: Path) -> None:
            super().__init__()
            self.target = target

        def _on_step(self) -> bool:
            save_agent(self.target, self.model, train_env, {**config, "num_timesteps": self.num_timesteps})
            return True

    class Checkpoints(BaseCallback):
        """Every ``every`` agent steps, at the start of a rollout, an exact checkpoint (last 3 kept).

        At a rollout's start the update is done and the buffer empty, so the model file, the
        pickled environments and the RNG states (:func:`resume_state`) are the whole training state.
        """

        def __init__(self, every: int) -> None:
            super().__init__()
            self.every = every

        def _on_training_start(self) -> None:
            self.next = (self.num_timesteps // self.every + 1) * self.every

        def _on_rollout_start(self) -> None:
            if self.num_timesteps >= self.next:
                self.next += self.every
                save_agent(run_dir / "checkpoints" / f"step_{self.num_timesteps:09d}", self.model, train_env,
                           {**config, "num_timesteps": self.num_timesteps},
                           extra={RESUME_FILE: resume_state(train_env)})
                for old in sorted((run_dir / "checkpoints").glob("step_*"))[:-3]:
                    shutil.rmtree(old, ignore_errors=True)

        def _on_step(self) -> bool:
            return True

    n_envs = config["n_envs"]
    evaluation = EvalCallback(eval_env, n_eval_episodes=1, eval_freq=max(1, settings.eval_freq // n_envs),
                              log_path=str(run_dir / "eval"), deterministic=True, verbose=0,
                              callback_on_new_best=SaveAgent(run_dir / "best"))
    _continue_learning_curve(evaluation, run_dir / "eval" / "evaluations.npz", config.get("num_timesteps", 0))
    return [evaluation, Checkpoints(settings.checkpoint_freq)]


def _continue_learning_curve(evaluation: Any, path: Path, up_to: int) -> None:
    """On resume, keep the evaluations up to step ``up_to`` and the best return seen so far."""
    if up_to <= 0 or not path.is_file():
        return
    curve = np.load(path)
    keep = curve["timesteps"] <= up_to
    evaluation.evaluations_timesteps = list(curve["timesteps"][keep])
    evaluation.evaluations_results = [list(r) for r in curve["results"][keep]]
    evaluation.evaluations_length = [list(r) for r in curve["ep_lengths"][keep]]
    if keep.any():
        evaluation.best_mean_reward = float(curve["results"][keep].mean(axis=1).max())


def _record_time(path: Path, seconds: float, start_step: int, end_step: int) -> None:
    """Write the training time, adding this segment to those of earlier (resumed-from) segments."""
    import os

    segments = []
    if start_step > 0 and path.is_file():
        segments = [s for s in json.loads(path.read_text()).get("segments", []) if s["to"] <= start_step]
    segments.append({"from": start_step, "to": end_step, "seconds": seconds})
    total = sum(s["seconds"] for s in segments)
    record = {"seconds": total, "timesteps": end_step, "steps_per_second": end_step / max(total, 1e-9),
              "segments": segments, "machine": f"{platform.machine()}, {os.cpu_count()} cores"}
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(record, indent=2) + "\n")
    tmp.replace(path)


def train(settings: TrainSettings) -> Path:
    """Train (or resume) the residual agent; return the run directory.

    The run directory holds ``best/`` (best on the nominal case), ``final/``, ``checkpoints/``,
    ``eval/evaluations.npz`` (the learning curve), ``tb/`` (TensorBoard) and ``train_time.json``.
    Resuming from a periodic checkpoint (``checkpoints/step_*``) continues exactly as the
    uninterrupted run would have (same parameters; tested). Ctrl-C saves ``checkpoints/interrupted``:
    the model and statistics at that moment, resumable but not bit-identical (the rollout under way
    is lost and the environments start new episodes).

    Raises:
        FileNotFoundError: if the hyperparameter file or the resume checkpoint is missing.
        ValueError: for a bad hyperparameter file, checkpoint or setting.
    """
    import torch
    from stable_baselines3 import PPO

    if settings.seed < 0:
        raise ValueError(f"seed must be non-negative, got {settings.seed}")
    if settings.resume is not None:
        config = read_config(settings.resume)
        done = int(config.get("num_timesteps", 0))
        if settings.timesteps is not None:
            config["timesteps"] = int(settings.timesteps)
    else:
        params = load_hyperparams(settings.hyperparams)
        params.update(settings.extra)
        config = _run_config(settings, params)
        done = 0
    for key in ("n_envs", "timesteps"):
        if config[key] < 1:
            raise ValueError(f"{key} must be positive, got {config[key]}")
    seed = config["seed"]
    name = settings.run_name or f"residual_ppo_s{seed}_{time.strftime('%Y%m%dT%H%M%S', time.gmtime())}"
    resume = None if settings.resume is None else Path(settings.resume)
    in_run = resume is not None and resume.parent.name == "checkpoints"
    run_dir = resume.parent.parent if in_run else settings.out / name
    run_dir.mkdir(parents=True, exist_ok=True)

    torch.set_num_threads(1)  # small MLPs: threads cost more than they give on 2 cores
    train_env, eval_env = make_envs(config, seed)
    state = None
    if resume is not None:
        import pickle

        from stable_baselines3.common.vec_env import VecNormalize

        if (resume / RESUME_FILE).is_file():  # exact: the pickled environments and RNG states
            with open(resume / RESUME_FILE, "rb") as f:
                state = pickle.load(f)
            from stable_baselines3.common.vec_env import VecMonitor

            monitor = VecMonitor(state["env"])
            for key, value in state["monitor"].items():
                setattr(monitor, key, value)
            train_env = VecNormalize.load(str(resume / "vecnormalize.pkl"), monitor)
            train_env.returns = state["returns"]
        else:  # e.g. checkpoints/interrupted: same model and statistics, fresh environments
            with open(resume / "vecnormalize.pkl", "rb") as f:
                stats = pickle.load(f)
            train_env.obs_rms, train_env.ret_rms = stats.obs_rms, stats.ret_rms
        # force_reset=False keeps the saved last observation, which belongs to the pickled envs;
        # without them the envs are new and must be reset
        model = PPO.load(resume / "model.zip", env=train_env, device="cpu", force_reset=state is None,
                         tensorboard_log=str(run_dir / "tb"))
        if state is not None:
            _restore_rng(state["rng"])  # after load, which re-seeds
    else:
        model = PPO(config["policy"], train_env, seed=seed, device="cpu", verbose=0,
                    tensorboard_log=str(run_dir / "tb"), policy_kwargs=config["policy_kwargs"],
                    **config["ppo"])
        # Before training the agent is TD-LnSMC: a zero action head gives a zero mean residual.
        torch.nn.init.zeros_(model.policy.action_net.weight)
        torch.nn.init.zeros_(model.policy.action_net.bias)
    remaining = config["timesteps"] - model.num_timesteps
    start = time.perf_counter()
    try:
        if remaining > 0:
            model.learn(remaining, callback=_callbacks(run_dir, config, train_env, eval_env, settings),
                        progress_bar=settings.progress_bar, reset_num_timesteps=settings.resume is None,
                        tb_log_name="ppo")
    except KeyboardInterrupt:
        target = save_agent(run_dir / "checkpoints" / "interrupted", model, train_env,
                            {**config, "num_timesteps": model.num_timesteps})
        print(f"\ninterrupted at {model.num_timesteps} steps; resume with: python train.py --resume {target}",
              file=sys.stderr)
        raise
    elapsed = time.perf_counter() - start
    save_agent(run_dir / "final", model, train_env, {**config, "num_timesteps": model.num_timesteps})
    _record_time(run_dir / "train_time.json", elapsed, done, model.num_timesteps)
    return run_dir
