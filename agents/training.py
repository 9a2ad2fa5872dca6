"""Training of the residual agents: settings, environments, callbacks, interruption and resume.

``train.py`` is the command line; everything it does is :func:`train` with a :class:`TrainSettings`.
Hyperparameters come from a YAML file in rl-zoo3's layout (``agents/hyperparams/<algo>.yml``: one
top-level key per registered env id, the algorithm's keyword arguments below it, ``policy_kwargs`` as
a Python ``dict(...)`` string, ``normalize`` as a dict string, ``env_kwargs`` the keywords of the
env id's entry point, :func:`agents.env.make_residual_env`, and rl-zoo3's ``lin_<value>`` linear
schedules for the keys of :data:`SCHEDULE_KEYS`). rl-zoo3 reads the same file
(``python -m rl_zoo3.train --algo ppo --env FFSMResidual-v0 --gym-packages agents -conf
agents/hyperparams/ppo.yml``); :func:`train` runs it on the batched simulator instead of one env per
process, selects the best model on validation episodes (seeds from
:data:`~ffsm_gym.randomization.VALIDATION_SEED`, disjoint from the evaluation seeds) and records
what it did.
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import json
import platform
import shutil
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np
import yaml

from agents.env import RESIDUAL_IDS, check_pairs, noise_levels, residual_setup
from agents.files import read_config, save_agent
from agents.policy import algorithm_class
from ffsm_gym.randomization import RANDOM_REFERENCE, VALIDATION_SEED, Randomization, ReferenceRandomization

#: The default env id (the residual on TD-LnSMC).
ENV_ID: Final = "FFSMResidual-v0"
#: The packaged hyperparameter files, one per algorithm (``agents/hyperparams/<algo>.yml``).
HYPERPARAMS_DIR: Final = Path(str(importlib.resources.files("agents") / "hyperparams"))
DEFAULT_HYPERPARAMS: Final = HYPERPARAMS_DIR / "ppo.yml"
#: The file of a checkpoint that makes a resume exact (environments and RNG states).
RESUME_FILE: Final = "resume.pkl"
#: Keys of the file that are not keyword arguments of the algorithm.
META_KEYS: Final = ("n_envs", "n_timesteps", "policy", "policy_kwargs", "normalize", "env_kwargs")
#: Validation episodes of the best-model selection by default (one per sub-env of the evaluation env).
VALIDATION_EPISODES: Final = 4
#: Keys that take an SB3 schedule, which the file may give as rl-zoo3's ``lin_<value>``.
SCHEDULE_KEYS: Final = ("learning_rate", "clip_range", "clip_range_vf")


@dataclass(frozen=True)
class LinearSchedule:
    """rl-zoo3's ``lin_<value>``: ``value * progress_remaining``, from ``value`` at the first update to 0.

    SB3 calls a schedule with ``progress_remaining = 1 - steps / total steps``; a resume continues it
    (the total is the run's). SB3 pickles the schedule into the saved model; a class pickles by its
    importable name, where a closure would be pickled by value.
    """

    initial: float

    def __call__(self, progress_remaining: float) -> float:
        """The value at ``progress_remaining`` (1 at the start of training, 0 at its end)."""
        return self.initial * progress_remaining


def schedules(hyper: dict[str, Any]) -> dict[str, Any]:
    """``hyper`` with each ``lin_<value>`` of :data:`SCHEDULE_KEYS` as a :class:`LinearSchedule`."""
    return {key: LinearSchedule(_linear_start(value)) if key in SCHEDULE_KEYS and isinstance(value, str)
            else value for key, value in hyper.items()}


@dataclass(frozen=True)
class TrainSettings:
    """What one training run does (the command-line options of ``train.py``)."""

    out: Path = Path("runs")  #: run directory parent; the run goes to ``out/<run name>``
    env_id: str = ENV_ID  #: a registered residual id (:data:`agents.env.RESIDUAL_IDS`)
    algo: str = "ppo"  #: a key of :data:`agents.policy.ALGORITHMS`
    hyperparams: Path | None = None  #: rl-zoo3 style YAML file (default: ``agents/hyperparams/<algo>.yml``)
    timesteps: int | None = None  #: total agent steps (default: the file's ``n_timesteps``)
    seed: int = 0  #: seeds PPO, torch and every environment
    n_envs: int | None = None  #: parallel plants (default: the file's ``n_envs``)
    resume: Path | None = None  #: a checkpoint directory to continue from
    #: [agent steps, all envs] between validations (recorded in the run's config; a resume keeps its
    #: run's, or takes this one if its config predates the record)
    eval_freq: int = 25_000
    #: validate in a second process beside training (:mod:`agents.validation`; the same numbers);
    #: ``False``: in the training process, with SB3's ``EvalCallback``
    validation_worker: bool = True
    #: episodes of the best-model selection (seeds from ``VALIDATION_SEED``; each validation costs
    #: about 2000 steps of as many plants, so more episodes slow it in proportion); a resume keeps
    #: its run's
    validation_episodes: int = VALIDATION_EPISODES
    checkpoint_freq: int = 50_000  #: [agent steps, all envs] between checkpoints
    run_name: str | None = None  #: default ``<env id>_<algo>_s<seed>_<UTC time>``
    progress_bar: bool = True  #: show SB3's progress bar
    extra: dict[str, Any] = field(default_factory=dict)  #: overrides of hyperparameter keys


def load_hyperparams(path: Path, env_id: str = ENV_ID, algo: str = "ppo") -> dict[str, Any]:
    """Read the ``env_id`` section of an rl-zoo3 style hyperparameter file for ``algo``.

    Raises:
        FileNotFoundError: if the file does not exist.
        ValueError: naming the file and key if the section is missing or a key is neither a meta key
            nor a keyword argument of the algorithm.
    """
    import inspect

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"hyperparameter file {path} does not exist")
    with open(path) as f:
        doc = yaml.safe_load(f)
    if not isinstance(doc, dict) or env_id not in doc or not isinstance(doc[env_id], dict):
        raise ValueError(f"{path} has no section {env_id!r}")
    params = dict(doc[env_id])
    valid = set(inspect.signature(algorithm_class(algo).__init__).parameters) - {"self", "env", "policy"}
    unknown = set(params) - valid - set(META_KEYS)
    if unknown:
        raise ValueError(f"{path}: unknown key(s) {sorted(unknown)} in {env_id} for {algo}; valid: "
                         f"{sorted(valid | set(META_KEYS))}")
    for key in ("policy_kwargs", "normalize"):
        if isinstance(params.get(key), str):
            params[key] = _parse_dict(path, key, params[key])
    for key in SCHEDULE_KEYS:
        value = params.get(key)
        if isinstance(value, str) and _linear_start(value) is None:
            raise ValueError(f"{path}: {key} must be a number or rl-zoo3's lin_<positive number>, "
                             f"got {value!r}")
    return params


def _linear_start(text: str) -> float | None:
    """The ``value`` of rl-zoo3's ``lin_<value>``; ``None`` unless ``text`` is one, finite and positive."""
    if not text.startswith("lin_"):
        return None
    try:
        value = float(text.removeprefix("lin_"))
    except ValueError:
        return None
    return value if np.isfinite(value) and value > 0 else None


def _parse_dict(path: Path, key: str, text: str) -> dict[str, Any]:
    """Evaluate rl-zoo3's ``dict(...)`` / ``{...}`` strings with nothing but ``dict`` in scope."""
    try:
        value = eval(text, {"__builtins__": {}}, {"dict": dict, "True": True, "False": False})  # noqa: S307
    except Exception as exc:
        raise ValueError(f"{path}: {key} is not a dict expression: {text!r} ({exc})") from None
    if not isinstance(value, dict):
        raise ValueError(f"{path}: {key} must be a dict, got {text!r}")
    return value


def run_config(settings: TrainSettings, params: dict[str, Any], hyperparams: Path) -> dict[str, Any]:
    """The JSON-serializable record of everything that defines the run."""
    import gymnasium as gym
    import stable_baselines3
    import torch

    env_kwargs = {**gym.spec(settings.env_id).kwargs, **dict(params.get("env_kwargs") or {})}
    residual, physics, scenarios = residual_setup(**env_kwargs)  # validates the keywords
    return {
        "env_id": settings.env_id,
        "algo": settings.algo,
        "env_kwargs": env_kwargs,
        "residual": dataclasses.asdict(residual),
        "scenarios": list(scenarios),
        "randomization": dataclasses.asdict(Randomization()) if "randomization" in physics else None,
        "reference_randomization": (dataclasses.asdict(ReferenceRandomization())
                                    if RANDOM_REFERENCE in scenarios else None),
        "noise_std": physics["noise_std"],
        "hyper": {k: v for k, v in params.items() if k not in META_KEYS},
        "policy": params.get("policy", "MlpPolicy"),
        "policy_kwargs": params.get("policy_kwargs", {}),
        "normalize": params.get("normalize", {"norm_obs": True, "norm_reward": True}),
        "n_envs": settings.n_envs or int(params.get("n_envs", 16)),
        "timesteps": int(settings.timesteps or float(params.get("n_timesteps", 1e6))),
        "seed": settings.seed,
        "validation": {"episodes": settings.validation_episodes, "first_seed": VALIDATION_SEED,
                       "eval_freq": settings.eval_freq},
        "hyperparams_file": _display_path(hyperparams),
        "versions": {"python": platform.python_version(), "torch": torch.__version__,
                     "stable_baselines3": stable_baselines3.__version__, "numpy": np.__version__},
    }


def check_recorded_ranges(config: dict[str, Any], where: str | Path) -> None:
    """Check that a run's recorded draw ranges are the defaults its environments are built from.

    A run's ``env_kwargs`` name the randomization (``randomize``, ``random-reference``), and
    :func:`~agents.env.residual_setup` builds ``Randomization()`` and ``ReferenceRandomization()``
    from today's defaults; ``config.json`` records the ranges they had when the run started
    (``randomization``, ``reference_randomization``; absent or ``None``: not drawn, or not recorded).

    Raises:
        ValueError: naming ``where``, the field and both ranges if the defaults have changed since (a
            resumed run would silently train on another distribution than its record says).
    """
    defaults = {"randomization": Randomization(), "reference_randomization": ReferenceRandomization()}
    for key, ranges in defaults.items():
        recorded = json.loads(json.dumps(config.get(key)))  # tuples as written: lists
        current = json.loads(json.dumps(dataclasses.asdict(ranges)))
        if recorded is not None and recorded != current:
            raise ValueError(f"{where}: config.json's {key} {recorded} is not {type(ranges).__name__}()'s "
                             f"defaults {current}, which this code would draw from; use the code the run "
                             f"was trained with")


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


def make_train_env(config: dict[str, Any], seed: int) -> Any:
    """The normalized training env of a run's config (the validation env: :mod:`agents.validation`)."""
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from agents.vec_env import ResidualVecEnv

    residual, physics, scenarios = residual_setup(**config["env_kwargs"])
    train_env = ResidualVecEnv(config["n_envs"], residual, scenarios=scenarios, **physics)
    train_env.seed(seed)
    norm = config["normalize"]
    gamma = config["hyper"].get("gamma", 0.99)
    return VecNormalize(VecMonitor(train_env), gamma=gamma, **norm)


def _callbacks(run_dir: Path, config: dict[str, Any], train_env: Any, settings: TrainSettings) -> list[Any]:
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
        Pending validations are recorded first, so the curve is complete up to the checkpoint.
        """

        def __init__(self, every: int, before_save: Callable[[], None]) -> None:
            super().__init__()
            self.every, self.before_save = every, before_save

        def _on_training_start(self) -> None:
            self.next = (self.num_timesteps // self.every + 1) * self.every

        def _on_rollout_start(self) -> None:
            if self.num_timesteps >= self.next:
                self.next += self.every
                self.before_save()
                save_agent(run_dir / "checkpoints" / f"step_{self.num_timesteps:09d}", self.model, train_env,
                           {**config, "num_timesteps": self.num_timesteps},
                           extra={RESUME_FILE: resume_state(train_env)})
                for old in sorted((run_dir / "checkpoints").glob("step_*"))[:-3]:
                    shutil.rmtree(old, ignore_errors=True)

        def _on_step(self) -> bool:
            return True

    from agents.validation import OverlappedValidation, make_eval_env

    eval_freq = max(1, config["validation"]["eval_freq"] // config["n_envs"])
    if settings.validation_worker:  # the validation env lives in the worker
        evaluation = OverlappedValidation(run_dir, config, train_env, eval_freq)
    else:
        evaluation = EvalCallback(make_eval_env(config), n_eval_episodes=config["validation"]["episodes"],
                                  eval_freq=eval_freq, log_path=str(run_dir / "eval"), deterministic=True,
                                  verbose=0, callback_on_new_best=SaveAgent(run_dir / "best"))
    _continue_learning_curve(evaluation, run_dir / "eval" / "evaluations.npz", config.get("num_timesteps", 0),
                             config["n_envs"])
    drain = getattr(evaluation, "drain", lambda: None)  # EvalCallback has nothing pending
    return [evaluation, Checkpoints(settings.checkpoint_freq, drain)]


def _continue_learning_curve(evaluation: Any, path: Path, up_to: int, n_envs: int) -> None:
    """On resume, keep the evaluations up to step ``up_to`` and the best return seen so far.

    The file is rewritten without the later ones at once, so it never shows evaluations of the
    abandoned continuation (a resume from an earlier checkpoint) beside the resumed run's. The
    callback's call count continues from ``up_to`` (``n_envs`` agent steps a call), so the
    validations fall on the uninterrupted run's steps: both SB3's ``EvalCallback`` and
    :class:`~agents.validation.OverlappedValidation` validate when it is a multiple of their
    ``eval_freq``, and a count restarted from 0 would shift every later validation by the
    checkpoint's offset from that grid.
    """
    from agents.validation import write_curve

    if up_to <= 0:
        return
    evaluation.n_calls = up_to // n_envs
    if not path.is_file():
        return
    curve = np.load(path)
    keep = curve["timesteps"] <= up_to
    evaluation.evaluations_timesteps = list(curve["timesteps"][keep])
    evaluation.evaluations_results = [list(r) for r in curve["results"][keep]]
    evaluation.evaluations_length = [list(r) for r in curve["ep_lengths"][keep]]
    if keep.any():
        evaluation.best_mean_reward = float(curve["results"][keep].mean(axis=1).max())
    if not keep.all():
        write_curve(path, evaluation)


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


def _zero_residual(model: Any) -> None:
    """Zero the action head, so that before training the agent's mean residual is zero (the base)."""
    import torch

    head = getattr(model.policy, "action_net", None)  # PPO
    if head is None:
        head = model.actor.mu  # SAC, TD3 (the actor's mean), TQC
    torch.nn.init.zeros_(head.weight)
    torch.nn.init.zeros_(head.bias)


def _check_counts(config: dict[str, Any]) -> None:
    """Refuse a run whose counts are not positive, or too few plants for its scenario and noise pairs.

    Raises:
        ValueError: naming the count (``n_envs``, ``timesteps``, ``validation_episodes``, ``eval_freq``).
    """
    counts = {"n_envs": config["n_envs"], "timesteps": config["timesteps"],
              "validation_episodes": config["validation"]["episodes"],
              "eval_freq": config["validation"]["eval_freq"]}  # a resume's come from its run
    for key, value in counts.items():
        if value < 1:
            raise ValueError(f"{key} must be positive, got {value}")
    levels = noise_levels(config["noise_std"])
    for key in ("n_envs", "validation_episodes"):
        check_pairs(key, counts[key], config["scenarios"], levels)


def train(settings: TrainSettings) -> Path:
    """Train (or resume) a residual agent; return the run directory.

    The run directory holds ``best/`` (best mean return on the validation episodes), ``final/``,
    ``checkpoints/``, ``eval/evaluations.npz`` (the learning curve on the validation episodes), ``tb/``
    (TensorBoard) and ``train_time.json``. Resuming a PPO run from a periodic checkpoint
    (``checkpoints/step_*``) continues exactly as the uninterrupted run would have (same parameters;
    tested). Ctrl-C saves ``checkpoints/interrupted``: the model and statistics at that moment,
    resumable but not bit-identical (the rollout under way is lost and the environments start new
    episodes; an off-policy algorithm's replay buffer is not saved).

    Raises:
        FileNotFoundError: if the hyperparameter file or the resume checkpoint is missing.
        ValueError: for a bad hyperparameter file, checkpoint or setting.
    """
    import torch

    if settings.seed < 0:
        raise ValueError(f"seed must be non-negative, got {settings.seed}")
    if settings.resume is not None:
        config = read_config(settings.resume)
        check_recorded_ranges(config, settings.resume)
        done = int(config.get("num_timesteps", 0))
        if settings.timesteps is not None:
            config["timesteps"] = int(settings.timesteps)
        config["validation"].setdefault("eval_freq", settings.eval_freq)  # a config from before the record
    else:
        if settings.env_id not in RESIDUAL_IDS:
            raise ValueError(f"unknown env id {settings.env_id!r}; valid: {list(RESIDUAL_IDS)}")
        hyperparams = settings.hyperparams or HYPERPARAMS_DIR / f"{settings.algo}.yml"
        params = load_hyperparams(hyperparams, settings.env_id, settings.algo)
        params.update(settings.extra)
        config = run_config(settings, params, hyperparams)
        done = 0
    _check_counts(config)
    algorithm = algorithm_class(config["algo"])
    seed = config["seed"]
    stamp = time.strftime("%Y%m%dT%H%M%S", time.gmtime())
    name = settings.run_name or f"{config['env_id']}_{config['algo']}_s{seed}_{stamp}"
    resume = None if settings.resume is None else Path(settings.resume)
    in_run = resume is not None and resume.parent.name == "checkpoints"
    run_dir = resume.parent.parent if in_run else settings.out / name
    run_dir.mkdir(parents=True, exist_ok=True)

    torch.set_num_threads(1)  # small MLPs: threads cost more than they give on 2 cores
    train_env = make_train_env(config, seed)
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
        model = algorithm.load(resume / "model.zip", env=train_env, device="cpu", force_reset=state is None,
                               tensorboard_log=str(run_dir / "tb"))
        if state is not None:
            _restore_rng(state["rng"])  # after load, which re-seeds
    else:
        model = algorithm(config["policy"], train_env, seed=seed, device="cpu", verbose=0,
                          tensorboard_log=str(run_dir / "tb"), policy_kwargs=config["policy_kwargs"],
                          **schedules(config["hyper"]))
        _zero_residual(model)  # before training the agent is the base controller
    remaining = config["timesteps"] - model.num_timesteps
    start = time.perf_counter()
    callbacks = _callbacks(run_dir, config, train_env, settings) if remaining > 0 else []
    try:
        if remaining > 0:
            model.learn(remaining, callback=callbacks, progress_bar=settings.progress_bar,
                        reset_num_timesteps=settings.resume is None, tb_log_name=config["algo"])
    except KeyboardInterrupt:
        target = save_agent(run_dir / "checkpoints" / "interrupted", model, train_env,
                            {**config, "num_timesteps": model.num_timesteps})
        print(f"\ninterrupted at {model.num_timesteps} steps; resume with: python train.py --resume {target}",
              file=sys.stderr)
        raise
    finally:
        for callback in callbacks:
            getattr(callback, "close", lambda: None)()  # the validation worker, if any
    elapsed = time.perf_counter() - start
    save_agent(run_dir / "final", model, train_env, {**config, "num_timesteps": model.num_timesteps})
    _record_time(run_dir / "train_time.json", elapsed, done, model.num_timesteps)
    return run_dir
