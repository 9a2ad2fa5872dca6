"""What a training run is: its settings, its hyperparameter file, and the record of both in ``config.json``.

Hyperparameters come from a YAML file in rl-zoo3's layout (``agents/hyperparams/<algo>.yml``: one
top-level key per registered env id, the algorithm's keyword arguments below it, ``policy_kwargs`` as
a Python ``dict(...)`` string, ``normalize`` as a dict string, ``env_kwargs`` the keywords of the
env id's entry point, :func:`agents.env.make_residual_env`, and rl-zoo3's ``lin_<value>`` linear
schedules for the keys of :data:`SCHEDULE_KEYS`).
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import json
import platform
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np
import yaml

from agents.env import check_pairs, noise_levels, residual_setup
from agents.policy import algorithm_class
from ffsm_gym.deployment import DeploymentRandomization
from ffsm_gym.randomization import RANDOM_REFERENCE, VALIDATION_SEED, Randomization, ReferenceRandomization

#: The default env id (the residual on TD-LnSMC).
ENV_ID: Final = "FFSMResidual-v0"
#: The packaged hyperparameter files, one per algorithm (``agents/hyperparams/<algo>.yml``).
HYPERPARAMS_DIR: Final = Path(str(importlib.resources.files("agents") / "hyperparams"))
DEFAULT_HYPERPARAMS: Final = HYPERPARAMS_DIR / "ppo.yml"
#: Keys of the file that are not keyword arguments of the algorithm.
META_KEYS: Final = ("n_envs", "n_timesteps", "policy", "policy_kwargs", "normalize", "env_kwargs", "callback")
#: Validation episodes of the best-model selection by default (one per sub-env of the evaluation env).
VALIDATION_EPISODES: Final = 4
#: Keys that take an SB3 schedule, which the file may give as rl-zoo3's ``lin_<value>``.
SCHEDULE_KEYS: Final = ("learning_rate", "clip_range", "clip_range_vf")


@dataclass(frozen=True)
class LinearSchedule:
    """rl-zoo3's ``lin_<value>``: ``value * progress_remaining``, from ``value`` at the first update to 0.

    SB3 calls a schedule with ``progress_remaining = 1 - steps / total steps``; a resume continues it
    (the total is the run's). SB3 pickles the schedule into the saved model; a class pickles by its
    importable name, where a closure would be pickled by value. Models saved before the training
    framework became a package (the shipped ones) name it ``agents.training.LinearSchedule``, which
    :mod:`agents.training` still exports.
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
    #: validate in a second process beside training (:mod:`agents.training.validation`; the same numbers);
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
    if "callback" in params:
        params["callback"] = callback_specs(path, params["callback"])
    for key in SCHEDULE_KEYS:
        value = params.get(key)
        if isinstance(value, str) and _linear_start(value) is None:
            raise ValueError(f"{path}: {key} must be a number or rl-zoo3's lin_<positive number>, "
                             f"got {value!r}")
    return params


def callback_specs(path: Path | str, value: Any) -> list[list[Any]]:
    """rl-zoo3's ``callback`` entry as ``[[class path, keywords], ...]`` (JSON-serializable, checked).

    The entry is a class path, ``{class path: keywords}``, or a list of those (rl-zoo3's syntax).

    Raises:
        ValueError: naming the file and the entry if it is malformed, the class cannot be imported or
            is not an SB3 callback, or its keywords are refused.
    """
    from stable_baselines3.common.callbacks import BaseCallback

    specs = []
    for item in value if isinstance(value, list) else [value]:
        if isinstance(item, str):
            name, kwargs = item, {}
        elif isinstance(item, dict) and len(item) == 1 and isinstance(next(iter(item.values())), dict | None):
            name, kwargs = next(iter(item.items()))
            kwargs = dict(kwargs or {})
        else:
            raise ValueError(f"{path}: callback entries must be a class path or {{class path: keywords}}, "
                             f"got {item!r}")
        cls = _import_callback(path, name)
        if not (isinstance(cls, type) and issubclass(cls, BaseCallback)):
            raise ValueError(f"{path}: callback {name!r} is not a stable_baselines3 BaseCallback")
        try:
            cls(**kwargs)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{path}: callback {name}: {exc}") from None
        specs.append([name, kwargs])
    return specs


def make_callbacks(specs: list[list[Any]]) -> list[Any]:
    """The callbacks of :func:`callback_specs`' records (a run's ``config["callbacks"]``)."""
    return [_import_callback("config.json", name)(**kwargs) for name, kwargs in specs]


def _import_callback(path: Path | str, name: Any) -> Any:
    """The object named by the dotted path ``name`` (``module.Class``)."""
    import importlib

    module, _, attr = str(name).rpartition(".")
    try:
        return getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError, ValueError):
        raise ValueError(f"{path}: callback {name!r} cannot be imported (a dotted path module.Class)") \
            from None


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
        "deployment": dataclasses.asdict(physics["deployment"]) if "deployment" in physics else None,
        "hyper": {k: v for k, v in params.items() if k not in META_KEYS},
        "callbacks": params.get("callback", []),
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

    A run's ``env_kwargs`` name the randomization (``randomize``, ``random-reference``, ``deployment``),
    and :func:`~agents.env.residual_setup` builds ``Randomization()``, ``ReferenceRandomization()`` and
    ``DeploymentRandomization()``
    from today's defaults; ``config.json`` records the ranges they had when the run started
    (``randomization``, ``reference_randomization``; absent or ``None``: not drawn, or not recorded).

    Raises:
        ValueError: naming ``where``, the field and both ranges if the defaults have changed since (a
            resumed run would silently train on another distribution than its record says).
    """
    defaults = {"randomization": Randomization(), "reference_randomization": ReferenceRandomization(),
                "deployment": DeploymentRandomization()}
    for key, ranges in defaults.items():
        recorded = json.loads(json.dumps(config.get(key)))  # tuples as written: lists
        current = json.loads(json.dumps(dataclasses.asdict(ranges)))
        if recorded is not None and recorded != current:
            raise ValueError(f"{where}: config.json's {key} {recorded} is not {type(ranges).__name__}()'s "
                             f"defaults {current}, which this code would draw from; use the code the run "
                             f"was trained with")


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


def check_counts(config: dict[str, Any]) -> None:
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

