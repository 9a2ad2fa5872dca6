"""Gain tuning of a controller on the residual agent's training distribution, with Optuna.

``python evaluate.py --tune tdlnsmc --trials 200`` tunes TD-LnSMC's gains (the ranges of its gains
class's ``SEARCH``) on episodes drawn from ``Randomization()`` defaults, the distribution the residual
agents train on, with seeds from :data:`~ffsm_gym.randomization.TUNING_SEED` (disjoint from the training
seeds and from the held-out evaluation seeds). The chosen gains are then checked on a validation set
(seeds from :data:`~ffsm_gym.randomization.VALIDATION_SEED`) and can be written as the gains class's
``tuned`` preset with their provenance.

**The objective** (:func:`relative_score`, shared with the residual comparison): per episode, the mean
of the candidate's summed IAE and summed IATE, each relative to TD-LnSMC's (table 2 gains) on the same
episode; the objective is its mean over the episodes (1 = TD-LnSMC; lower is better). **Constraints**
(both must hold): the mean torque total variation (summed over the joints) at most
:data:`TV_RATIO` times TD-LnSMC's, and the mean summed ISE not above TD-LnSMC's. A trial with a
diverged episode is infeasible. The constraints are the trials' Optuna constraints
(``Trial.set_constraint``, which the TPE sampler takes into account); the best trial is the lowest
objective among the feasible ones. The first trial of a new study is the table 2 gains (objective 1,
feasible), so that the search starts from the reference and a feasible trial exists.

**Where trials run.** The study lives in an Optuna storage: a SQLite file by default, or any
``--storage URL`` (a PostgreSQL or MySQL server), so that workers on several machines share one
study (Optuna's own distributed mode: each worker runs trials against the same storage). Rerunning
the command resumes the study: ``--trials`` is the total number of finished trials wanted. A resumed
or shared study draws other candidates than an uninterrupted single worker (the sampler's random
state is not stored), but every finished trial's result is kept.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final, NamedTuple

import numpy as np

from baselines import CONTROLLERS
from baselines.gains import TUNED, Gains
from ffsm_gym.files import atomic_file
from ffsm_gym.metrics import MetricRow
from ffsm_gym.randomization import TUNING_SEED, VALIDATION_SEED, Randomization
from ffsm_lab.backends import Backend, run_units
from ffsm_lab.records import episode_ratios, mean_ratio, per_episode
from ffsm_lab.registry import make_policy
from ffsm_lab.rollout import run_episodes

#: The baseline every score is relative to, and its preset.
REFERENCE: Final = ("tdlnsmc", "paper-high")
#: Largest admissible ratio of the candidate's torque total variation to the reference's.
TV_RATIO: Final = 1.25
#: Episodes of the tuning set and of the validation set.
TUNING_EPISODES: Final = 32
VALIDATION_EPISODES: Final = 50
#: The objective of a trial with a diverged episode (it is infeasible anyway).
DIVERGED_SCORE: Final = 1e6


class Score(NamedTuple):
    """A candidate's score on a set of episodes, relative to the reference on the same episodes."""

    objective: float  #: mean over episodes of (IAE / IAE_ref + IATE / IATE_ref) / 2 (summed over joints)
    iae: float  #: mean relative summed IAE
    iate: float  #: mean relative summed IATE
    ise_ratio: float  #: mean summed ISE / the reference's
    tv_ratio: float  #: mean summed torque total variation / the reference's
    diverged: int  #: diverged episodes

    @property
    def feasible(self) -> bool:
        """Both constraints hold and nothing diverged."""
        return self.diverged == 0 and self.tv_ratio <= TV_RATIO and self.ise_ratio <= 1.0

    def constraints(self) -> tuple[float, float]:
        """Optuna's constraint values (feasible when every one is <= 0)."""
        if self.diverged:
            return (math.inf, math.inf)
        return (self.tv_ratio - TV_RATIO, self.ise_ratio - 1.0)


def relative_score(rows: Sequence[MetricRow], reference: Sequence[MetricRow]) -> Score:
    """Score one policy's episodes against the reference's episodes of the same seeds (module docstring).

    Both row sets hold one policy each, their episodes numbered alike (the same seeds).
    """
    diverged = len({r.episode for r in rows if r.diverged})
    if diverged or not per_episode(reference, "IAE"):
        return Score(DIVERGED_SCORE, math.nan, math.nan, math.nan, math.nan, max(diverged, 1))
    iae = float(np.mean(episode_ratios(rows, reference, "IAE")))
    iate = float(np.mean(episode_ratios(rows, reference, "IATE")))
    ise = mean_ratio(rows, reference, "ISE")
    tv = mean_ratio(rows, reference, "torque_tv")
    return Score(0.5 * (iae + iate), iae, iate, ise, tv, 0)


@dataclass(frozen=True)
class TuneSettings:
    """One tuning study (the options of ``evaluate.py --tune``)."""

    controller: str = "tdlnsmc"  #: the controller whose gains are tuned
    trials: int = 200  #: total finished trials wanted (a rerun resumes)
    storage: str | None = None  #: Optuna storage URL (default: a SQLite file in ``out``)
    study_name: str | None = None  #: default ``tune-<controller>``
    out: Path = Path("runs") / "tune"  #: directory of the default storage
    episodes: int = TUNING_EPISODES  #: episodes of the tuning set
    validation_episodes: int = VALIDATION_EPISODES  #: episodes of the validation set
    seed: int = 0  #: seed of the TPE sampler
    duration: float | None = None  #: episode length [s] (``None``: the env's 20 s; shorter for tests)
    progress: bool = True  #: Optuna's progress bar


def _gains_type(controller: str) -> type[Gains]:
    if controller not in CONTROLLERS:
        raise ValueError(f"unknown controller {controller!r}; valid: {list(CONTROLLERS)}")
    gains = CONTROLLERS[controller].cls.gains_type
    if not gains.SEARCH:
        raise ValueError(f"controller {controller!r} has no tuning ranges ({gains.__name__}.SEARCH); "
                         "tunable: "
                         f"{[n for n, s in CONTROLLERS.items() if s.cls.gains_type.SEARCH]}")
    return gains


def _env_kwargs(settings: TuneSettings) -> dict[str, Any]:
    kwargs: dict[str, Any] = {"randomization": Randomization()}
    if settings.duration is not None:
        kwargs["duration"] = settings.duration
    return kwargs


def evaluate_gains(controller: str, gains: Mapping[str, float] | None, episodes: int, seed: int,
                   env_kwargs: Mapping[str, Any], preset: str | None = "paper-high") -> list[MetricRow]:
    """The metric rows of ``controller`` with ``gains`` (overrides of ``preset``) on ``episodes`` episodes."""
    result = run_episodes(lambda venv: make_policy(controller, venv, preset, gains), env_kwargs, episodes,
                          seed, progress=False, keep_trajectories=())
    return result.rows


def objective_function(settings: TuneSettings) -> Callable[[Any], float]:
    """The Optuna objective of ``settings``: sample the gains, score them on the tuning set."""
    gains_type = _gains_type(settings.controller)
    env_kwargs = _env_kwargs(settings)
    reference = evaluate_gains(REFERENCE[0], None, settings.episodes, TUNING_SEED, env_kwargs, REFERENCE[1])

    def objective(trial: Any) -> float:
        gains = {name: trial.suggest_float(name, lo, hi, log=log)
                 for name, (lo, hi, log) in gains_type.SEARCH.items()}
        score = relative_score(evaluate_gains(settings.controller, gains, settings.episodes, TUNING_SEED,
                                              env_kwargs), reference)
        trial.set_user_attr("score", score._asdict())
        for key, value in zip(("tv_ratio", "ise_ratio"), score.constraints(), strict=True):
            trial.set_constraint(key, value)
        return score.objective

    return objective


def _optuna() -> Any:
    try:
        import optuna
    except ImportError as exc:
        raise ImportError("tuning needs Optuna: pip install 'ffsm-gym[tune]'") from exc
    return optuna


def storage_url(settings: TuneSettings) -> str:
    """The study's storage: ``settings.storage``, or a SQLite file ``<out>/<controller>.db``."""
    if settings.storage is not None:
        return settings.storage
    settings.out.mkdir(parents=True, exist_ok=True)
    return f"sqlite:///{(settings.out / f'{settings.controller}.db').resolve()}"


def open_study(settings: TuneSettings, sampler_seed: int | None = None) -> Any:
    """Create or load the study of ``settings`` (its storage and name), its sampler seeded."""
    optuna = _optuna()
    sampler = optuna.samplers.TPESampler(seed=settings.seed if sampler_seed is None else sampler_seed)
    return optuna.create_study(study_name=settings.study_name or f"tune-{settings.controller}",
                               storage=storage_url(settings), sampler=sampler, direction="minimize",
                               load_if_exists=True)


def _feasible(trial: Any) -> bool:
    score = trial.user_attrs.get("score")
    return score is not None and Score(**score).feasible


def best_feasible(study: Any) -> Any | None:
    """The finished trial with the lowest objective among the feasible ones (``None`` if none is)."""
    optuna = _optuna()
    done = [t for t in study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
            if _feasible(t)]
    return min(done, key=lambda t: t.value) if done else None


class TuneReport(NamedTuple):
    """What :func:`tune` found."""

    gains: dict[str, float]  #: the best feasible trial's gains
    trials: int  #: finished trials in the study
    feasible: int  #: of which feasible
    tuning: Score  #: the best trial's score on the tuning set
    validation: Score  #: its score on the validation set
    seconds: float  #: wall time of this run [s]
    storage: str  #: the study's storage URL


class TuneUnit(NamedTuple):
    """A share of a study's trials for one worker (a backend's unit, :func:`tune_worker`)."""

    settings: TuneSettings
    trials: int  #: trials this worker runs
    seed: int  #: its sampler's seed


def tune_worker(unit: TuneUnit) -> int:
    """Run ``unit.trials`` trials of the shared study (Optuna's distributed mode); return how many ran."""
    optuna = _optuna()
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = open_study(unit.settings, sampler_seed=unit.seed)
    study.optimize(objective_function(unit.settings), n_trials=unit.trials, show_progress_bar=False)
    return unit.trials


def tune(settings: TuneSettings, backend: Backend | None = None) -> TuneReport:
    """Run the study to ``settings.trials`` finished trials, then validate its best feasible gains.

    Args:
        settings: the study.
        backend: where the trials run (default: this process). With several workers (``local`` or
            ``ray``), each runs a share of the trials against the study's storage, its sampler seeded
            ``seed + worker``; on several machines the storage must be a shared database URL.

    Raises:
        ValueError: for a controller without tuning ranges, or if no trial is feasible.
        ImportError: without Optuna (or Ray for the ray backend).
    """
    optuna = _optuna()
    start = time.perf_counter()
    study = open_study(settings)

    def finished() -> int:
        return len(study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)))

    gains_type = _gains_type(settings.controller)
    if not study.trials:  # the first trial is the paper's gains: the search starts from the reference
        paper = gains_type.preset("paper-high").as_dict()
        study.enqueue_trial({k: v for k, v in paper.items() if k in gains_type.SEARCH})
    remaining = settings.trials - finished()
    workers = 1 if backend is None or backend.kind == "serial" else (backend.workers or os.cpu_count() or 1)
    if remaining > 0 and workers == 1:
        optuna.logging.set_verbosity(optuna.logging.WARNING)
        study.optimize(objective_function(settings), n_trials=remaining, show_progress_bar=settings.progress)
    elif remaining > 0:
        shares = [remaining // workers + (w < remaining % workers) for w in range(workers)]
        units = [TuneUnit(settings, k, settings.seed + w) for w, k in enumerate(shares) if k > 0]
        for _ in run_units(tune_worker, units, backend, label="tuning workers", progress=settings.progress):
            pass
    best = best_feasible(study)
    if best is None:
        raise ValueError(f"no feasible trial among {finished()} in study {study.study_name!r}")
    gains = dict(best.params)
    env_kwargs = _env_kwargs(settings)
    reference = evaluate_gains(REFERENCE[0], None, settings.validation_episodes, VALIDATION_SEED,
                               env_kwargs, REFERENCE[1])
    validation = relative_score(evaluate_gains(settings.controller, gains, settings.validation_episodes,
                                               VALIDATION_SEED, env_kwargs), reference)
    trials = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))
    feasible = sum(_feasible(t) for t in trials)
    return TuneReport(gains, len(trials), feasible, Score(**best.user_attrs["score"]), validation,
                      time.perf_counter() - start, storage_url(settings))


def write_preset(path: str | Path, settings: TuneSettings, report: TuneReport, command: str) -> Path:
    """Write the tuned gains with their provenance as a ``tuned`` preset file (atomically).

    Args:
        path: the file (``baselines/tuned/tuned-<GainsClass>.json`` in the repository).
        settings: the study's settings.
        report: its result.
        command: the command line that ran it.
    """
    gains_type = _gains_type(settings.controller)
    record = {
        "gains": gains_type(**report.gains).as_dict(),
        "preset": TUNED,
        "controller": settings.controller,
        "provenance": {
            "command": command,
            "trials": report.trials,
            "feasible_trials": report.feasible,
            "objective": ("mean over episodes of (summed IAE / TD-LnSMC's + summed IATE / TD-LnSMC's) / 2, "
                          "TD-LnSMC at table 2 gains on the same episodes"),
            "constraints": f"mean summed torque total variation <= {TV_RATIO} x TD-LnSMC's; mean summed ISE "
                           "<= TD-LnSMC's; no diverged episode",
            "distribution": "Randomization() defaults (the residual agents' training distribution)",
            "tuning_set": {"episodes": settings.episodes, "first_seed": TUNING_SEED,
                           "score": report.tuning._asdict()},
            "validation_set": {"episodes": settings.validation_episodes, "first_seed": VALIDATION_SEED,
                               "score": report.validation._asdict()},
            "sampler": f"Optuna TPE, seed {settings.seed}, with the trials' constraints",
            "seconds": round(report.seconds, 1),
        },
    }
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_file(path) as f:
        f.write(json.dumps(record, indent=2) + "\n")
    return path
