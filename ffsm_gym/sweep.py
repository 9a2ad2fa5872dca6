r"""Robustness sweeps: ``python evaluate.py --sweep default [--out reports/robustness] [--seeds N]``.

A sweep changes one condition of a *base case* at a time (an *axis*: disturbance amplitude or
frequency, model mismatch, measurement noise, payload, the residual agent's period) and evaluates
every policy at every value, with several seeds per point. The base case (:class:`BaseCase`) is the
paper's time-varying scenario with the table 2 gains: disturbance 15 N m at 10 rad/s from 10 s on,
plant masses and inertias +10 % with the default joint friction, no noise, no payload, 20 s episodes.

**Seeds.** Episode ``j`` of a point is seeded ``seed + j``. The seed draws the disturbance phase of
every coordinate uniformly in ``[0, 2 pi)`` (through a :class:`~ffsm_gym.randomization.Randomization`
whose other ranges are single values), so seeds differ even without noise; with noise, the seed
also draws the noise. The paper's fixed phases ``(pi/2, 0, 0)`` are one draw of this family
(``BaseCase(random_phase=False)`` uses them, and then the seeds differ only by their noise).

**Outputs** of :func:`run_sweep` in ``out``:

- ``points/<axis>=<value>__<policy>__<digest>.csv``: one file per finished point, written
  atomically (a temporary file renamed into place), so an interrupted run keeps every finished
  point and no half-written file. ``digest`` hashes what the point's result depends on (policy,
  its case, seeds, env overrides, the residual model's bytes); a rerun skips every point whose file
  exists and holds all its seeds, and a point whose conditions equal a finished one's (the base
  value, which every axis contains) is copied, not recomputed. After a code change, delete
  ``points/`` to recompute. ``points/seconds.json`` holds each evaluation's wall time.
- ``metrics.csv``: tidy long rows (:data:`METRICS_COLUMNS`), one per point, seed, joint and metric
  of :data:`KEPT_METRICS`, in the true-integral convention (:data:`KEPT_CONVENTIONS`) over the full
  episode (:data:`KEPT_WINDOWS`), values to 6 significant digits: that keeps the report small (the
  paper convention is about ``integral / dt``).
- ``summary.csv``: per axis, value, policy and metric ISE, IAE, IATE *summed over the joints*: the
  number of seeds, how many diverged, and mean, std (``ddof = 1``), min and max over the seeds that
  did not diverge (a diverged episode's metrics cover only the part that ran).
- ``iae_<axis>.png``: summed IAE against the swept value, one line per policy (mean), a band from
  min to max over the seeds, diverged points marked ``x``.
- ``README.md``: what ran, a table per axis, and a generated paragraph per policy on where it
  degrades (summed IAE above :data:`DEGRADE_FACTOR` times its base-case value) and diverges.

Every evaluation goes through :func:`evaluate_point`: one batched
:func:`~ffsm_gym.evaluation.evaluate_policy` (controllers) or
:func:`~ffsm_gym.evaluation.run_episodes` (the residual agent, whose period it may change) call
with all seeds of the point.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import math
import os
import sys
import tempfile
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final, NamedTuple, TextIO

import numpy as np

from ffsm_gym.evaluation import (
    CONTROLLER_NAMES,
    DEFAULT_MODEL,
    DEFAULT_THREADS,
    EVAL_SCENARIOS,
    POLICIES,
    EpisodeRow,
    atomic_directory,
    evaluate_policy,
    make_policy,
    residual_model_available,
    resolve_model,
    run_episodes,
)
from ffsm_gym.params import Disturbance, UnknownDynamics, check_nonnegative, check_positive
from ffsm_gym.randomization import Randomization

#: Where ``python evaluate.py --sweep default`` writes by default (the repository's reports/robustness).
DEFAULT_REPORT_DIR: Final = Path(__file__).resolve().parents[1] / "reports" / "robustness"
#: Conventions, windows and metrics of the rows that are kept (see the module docstring). The control
#: energy is left out: over the full window of an episode that ran it is ``rms_torque^2 * duration``.
KEPT_CONVENTIONS: Final = ("integral", "-")
KEPT_WINDOWS: Final = ("full",)
KEPT_METRICS: Final = ("ISE", "IAE", "IATE", "peak_torque", "rms_torque", "saturation_time", "torque_tv")
#: Tracking metrics summarized (summed over the joints) in ``summary.csv``.
SUMMARY_METRICS: Final = ("ISE", "IAE", "IATE")
#: The metric of the figures and of the degradation rule.
HEADLINE_METRIC: Final = "IAE"
#: A policy *degrades* at the first value (moving away from the base) where its mean summed IAE
#: exceeds this factor times its base-case value.
DEGRADE_FACTOR: Final = 2.0
#: Columns of the point files and of ``metrics.csv``.
METRICS_COLUMNS: Final = ("axis", "value", "unit", "policy", "seed", "steps", "diverged", "joint", "metric",
                          "convention", "window", "metric_value", "metric_unit")
SUMMARY_COLUMNS: Final = ("axis", "value", "unit", "policy", "metric", "metric_unit", "seeds", "diverged",
                          "mean", "std", "min", "max")
#: Evaluation wall times [s] of the points, by file name, in ``out/points/``.
TIMINGS_FILE: Final = "seconds.json"
_PHASE_RANGE: Final = (0.0, 2.0 * math.pi)  # [rad] per-seed disturbance phase
_PAPER_PHASE: Final = Disturbance().phase  # [rad] (pi/2, 0, 0)


# ------------------------------------------------------------------------------------------------
# Specification
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class BaseCase:
    """The conditions of one sweep point; the defaults are the base case (the paper's, table 2 gains).

    Every point of a sweep is the base case with the fields of one axis set to its value.

    Raises:
        ValueError: naming the field for an invalid value.
    """

    scenario: str = "time-varying"  #: a key of :data:`~ffsm_gym.evaluation.EVAL_SCENARIOS` (its gains)
    amplitude: float = 15.0  #: [N m] disturbance amplitude, every coordinate
    frequency: float = 10.0  #: [rad/s] disturbance frequency, every coordinate
    onset: float = 10.0  #: [s] disturbance onset
    #: Draw each coordinate's disturbance phase uniformly in [0, 2 pi) from the episode's seed;
    #: ``False``: the paper's phases (pi/2, 0, 0) for every seed.
    random_phase: bool = True
    mass_scale: float = 1.10  #: [-] plant / nominal mass, every body
    inertia_scale: float = 1.10  #: [-] plant / nominal inertia, every body
    #: [-] times the default joint friction (viscous 2 N m s/rad, Coulomb 1 N m, joints 1 and 2)
    friction_scale: float = 1.0
    noise_std: float = 0.0  #: [rad, rad/s] measurement noise std on angles and rates
    payload: bool = False  #: the Table 1 target grasped at the tip (unknown to the controllers)
    #: [physics steps] period of the residual agent (residual-ppo only; the shipped agent is trained
    #: at 10 = 10 ms, other periods are outside its training distribution)
    period: int = 10
    duration: float = 20.0  #: [s] episode length

    def __post_init__(self) -> None:
        if self.scenario not in EVAL_SCENARIOS:
            raise ValueError(f"scenario must be one of {list(EVAL_SCENARIOS)}, got {self.scenario!r}")
        for name in ("amplitude", "frequency", "onset", "friction_scale", "noise_std"):
            object.__setattr__(self, name, check_nonnegative(name, getattr(self, name)))
        for name in ("mass_scale", "inertia_scale", "duration"):
            object.__setattr__(self, name, check_positive(name, getattr(self, name)))
        for name in ("random_phase", "payload"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")
        if isinstance(self.period, bool) or not isinstance(self.period, int | np.integer) or self.period < 1:
            raise ValueError(f"period must be a positive whole number of physics steps, got {self.period!r}")
        object.__setattr__(self, "period", int(self.period))

    @property
    def gains(self) -> str:
        """The controllers' gain preset (the scenario's; ``"paper-high"`` = table 2)."""
        return EVAL_SCENARIOS[self.scenario].gains

    def env_kwargs(self) -> dict[str, Any]:
        """The keywords of :class:`~ffsm_gym.env.FFSMTrackEnv` for this case."""
        if self.random_phase:  # single-valued ranges but the phase: only the phase depends on the seed
            rnd = Randomization(mass_scale=(self.mass_scale,) * 2, inertia_scale=(self.inertia_scale,) * 2,
                                friction_scale=(self.friction_scale,) * 2, amplitude=(self.amplitude,) * 2,
                                frequency=(self.frequency,) * 2, phase=_PHASE_RANGE, onset=(self.onset,) * 2)
            conditions: dict[str, Any] = {"randomization": rnd}
        else:
            default, f = UnknownDynamics(), self.friction_scale
            conditions = {
                "unknown_dynamics": UnknownDynamics(
                    self.mass_scale, self.inertia_scale, tuple(f * v for v in default.viscous),
                    tuple(f * v for v in default.coulomb), default.coulomb_velocity),
                "disturbance": Disturbance(self.amplitude, self.frequency, _PAPER_PHASE, self.onset),
            }
        return {**EVAL_SCENARIOS[self.scenario].env_kwargs(), **conditions, "noise_std": self.noise_std,
                "payload": self.payload, "duration": self.duration}

    def key(self, policy: str) -> tuple[tuple[str, Any], ...]:
        """What a ``policy``'s result depends on (the agent period only for residual-ppo)."""
        items = dataclasses.asdict(self)
        if policy != "residual-ppo":
            items.pop("period")
        return tuple(items.items())


#: The base case of the default sweep.
DEFAULT_BASE: Final = BaseCase()
_CASE_FIELDS: Final = tuple(f.name for f in dataclasses.fields(BaseCase))


@dataclass(frozen=True)
class SweepAxis:
    """One swept condition: the :class:`BaseCase` fields a value sets, its values and unit.

    Raises:
        ValueError: naming the axis and the value for a malformed axis or an invalid value.
    """

    name: str  #: short name, used in file names and tables (letters, digits, ``_``)
    values: tuple[Any, ...]  #: the swept values, in plotting order
    fields: tuple[str, ...]  #: the :class:`BaseCase` fields set to each value
    unit: str  #: unit of the values
    label: str  #: human-readable description
    #: policies evaluated on this axis (``None``: every policy of the sweep)
    policies: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        if not self.name.replace("_", "").isalnum():
            raise ValueError(f"axis name must be letters, digits and '_', got {self.name!r}")
        values = tuple(self.values) if isinstance(self.values, list | tuple) else None
        if not values:
            raise ValueError(f"axis {self.name!r}: values must be a non-empty sequence, got {self.values!r}")
        object.__setattr__(self, "values", values)
        bad = [f for f in self.fields if f not in _CASE_FIELDS]
        if not self.fields or bad:
            raise ValueError(f"axis {self.name!r}: fields must be BaseCase fields {list(_CASE_FIELDS)}, "
                             f"got {list(self.fields)}")
        if self.policies is not None and (unknown := [p for p in self.policies if p not in POLICIES]):
            raise ValueError(f"axis {self.name!r}: unknown policies {unknown}; valid: {list(POLICIES)}")
        cases = [self.case(DEFAULT_BASE, v) for v in values]  # validates every value
        if len(set(cases)) != len(cases):
            raise ValueError(f"axis {self.name!r}: values must be distinct, got {list(values)}")

    def case(self, base: BaseCase, value: Any) -> BaseCase:
        """``base`` with this axis's fields set to ``value``.

        Raises:
            ValueError: naming the axis and the value if the case is invalid.
        """
        try:
            return dataclasses.replace(base, **dict.fromkeys(self.fields, value))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"axis {self.name!r}: invalid value {value!r}: {exc}") from None

    def base_index(self, base: BaseCase) -> int | None:
        """The index of the value that gives ``base`` itself, or ``None``."""
        for i, value in enumerate(self.values):
            if self.case(base, value) == base:
                return i
        return None

    def with_values(self, values: Sequence[Any]) -> SweepAxis:
        """A copy sweeping ``values`` instead."""
        return dataclasses.replace(self, values=tuple(values))


#: The standard axes with their default values (base values: 15 N m, 10 rad/s, 1.1, 0, off, 10). The
#: ranges reach past the first guesses (120 N m, 0.2 noise, 1.6 mismatch) because no policy diverged
#: there: 480 N m is near the 500 N m saturation, 700 and 1000 N m beyond it (where the closed loops
#: diverge), 0.5 the noise std of a poor sensor.
AXES: Final[dict[str, SweepAxis]] = {a.name: a for a in (
    SweepAxis("amplitude", (0.0, 15.0, 30.0, 60.0, 120.0, 240.0, 480.0, 700.0, 1000.0), ("amplitude",), "N m",
              "disturbance amplitude (10 rad/s, every coordinate)"),
    SweepAxis("frequency", (1.0, 2.0, 5.0, 10.0, 20.0, 40.0), ("frequency",), "rad/s",
              "disturbance frequency (15 N m)"),
    SweepAxis("mismatch", (0.5, 0.8, 1.0, 1.1, 1.3, 1.6, 2.0, 3.0), ("mass_scale", "inertia_scale"), "-",
              "plant / nominal mass and inertia (default friction)"),
    SweepAxis("noise", (0.0, 0.01, 0.02, 0.05, 0.1, 0.2, 0.5), ("noise_std",), "rad (rad/s)",
              "measurement noise std (angles and rates)"),
    SweepAxis("payload", (False, True), ("payload",), "off/on", "grasped payload (Table 1 target)"),
    SweepAxis("period", (5, 10, 20, 50), ("period",), "steps", "residual agent period (1 step = 1 ms)",
              policies=("residual-ppo",)),
)}


@dataclass(frozen=True)
class Sweep:
    """A named set of axes around one base case, with ``seeds`` episodes per point.

    Raises:
        ValueError: for no or duplicate axes, a non-positive ``seeds``, or an axis without the
            base-case value (the reference of "degrades").
    """

    name: str  #: e.g. ``"default"``
    axes: tuple[SweepAxis, ...]
    seeds: int = 3  #: episodes per point, seeded ``seed .. seed + seeds - 1``
    seed: int = 0  #: seed of episode 0 of every point
    base: BaseCase = DEFAULT_BASE

    def __post_init__(self) -> None:
        axes = tuple(self.axes)
        object.__setattr__(self, "axes", axes)
        names = [a.name for a in axes]
        if not axes or len(set(names)) != len(names):
            raise ValueError(f"a sweep needs distinct axes, got {names}")
        if isinstance(self.seeds, bool) or not isinstance(self.seeds, int) or self.seeds < 1:
            raise ValueError(f"seeds must be a positive integer, got {self.seeds!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {self.seed!r}")
        for a in axes:
            if a.base_index(self.base) is None:
                raise ValueError(f"axis {a.name!r} must include the base-case value "
                                 f"{getattr(self.base, a.fields[0])!r}, got {list(a.values)}")


def make_sweep(name: str, axes: Mapping[str, Sequence[Any] | None] | Sequence[str], seeds: int = 3,
               seed: int = 0, base: BaseCase = DEFAULT_BASE) -> Sweep:
    """Build a sweep from standard axis names (:data:`AXES`), each optionally with its own values.

    Args:
        name: the sweep's name.
        axes: axis names (default values), or a mapping name -> values (``None``: the defaults).
        seeds: episodes per point.
        seed: seed of episode 0.
        base: the base case.

    Raises:
        ValueError: naming an unknown axis (and listing the valid ones) or an invalid value.
    """
    items = axes.items() if isinstance(axes, Mapping) else ((a, None) for a in axes)
    chosen = []
    for axis_name, values in items:
        if axis_name not in AXES:
            raise ValueError(f"unknown sweep axis {axis_name!r}; valid axes: {list(AXES)}")
        chosen.append(AXES[axis_name] if values is None else AXES[axis_name].with_values(values))
    return Sweep(name, tuple(chosen), seeds, seed, base)


#: Named sweeps of ``evaluate.py --sweep``: the report's, and a 2-value, 1-seed smoke test.
SWEEPS: Final[dict[str, Sweep]] = {
    "default": make_sweep("default", list(AXES)),
    "quick": make_sweep("quick", {"amplitude": (15.0, 60.0), "frequency": (10.0, 40.0),
                                  "mismatch": (1.1, 1.6), "noise": (0.0, 0.1), "payload": (False, True),
                                  "period": (10, 50)}, seeds=1),
}


def get_sweep(name: str, seeds: int | None = None, axes: Sequence[str] | None = None,
              seed: int = 0) -> Sweep:
    """A sweep of :data:`SWEEPS` by name, optionally with other ``seeds``, a subset of ``axes``, ``seed``.

    Raises:
        ValueError: naming an unknown sweep or axis.
    """
    if name not in SWEEPS:
        raise ValueError(f"unknown sweep {name!r}; valid sweeps: {list(SWEEPS)}")
    sweep = SWEEPS[name]
    chosen = sweep.axes
    if axes is not None:
        known = {a.name: a for a in sweep.axes}
        unknown = [a for a in axes if a not in known]
        if unknown:
            raise ValueError(f"unknown axes {unknown} for sweep {name!r}; valid axes: {list(known)}")
        chosen = tuple(known[a] for a in dict.fromkeys(axes))
    return dataclasses.replace(sweep, axes=chosen, seeds=sweep.seeds if seeds is None else seeds, seed=seed)


# ------------------------------------------------------------------------------------------------
# Points and their evaluation
# ------------------------------------------------------------------------------------------------
class Point(NamedTuple):
    """One point of a sweep: a policy at one value of one axis."""

    axis: SweepAxis
    value: Any
    policy: str
    case: BaseCase

    @property
    def label(self) -> str:
        """E.g. ``"amplitude=60 tdlnsmc"``."""
        return f"{self.axis.name}={format_value(self.value)} {self.policy}"


class SweepRow(NamedTuple):
    """One row of a point file and of ``metrics.csv`` (:data:`METRICS_COLUMNS`)."""

    axis: str
    value: str  #: the swept value as written (:func:`format_value`; payload 0 = off, 1 = on)
    unit: str  #: unit of the swept value
    policy: str
    seed: int
    steps: int  #: physics steps the episode ran
    diverged: bool
    joint: str
    metric: str
    convention: str
    window: str
    metric_value: float
    metric_unit: str


def format_value(value: Any) -> str:
    """A swept value as written in files and tables: ``60``, ``0.05``; a bool as ``1`` / ``0``."""
    if isinstance(value, bool | np.bool_):
        return "1" if value else "0"
    return f"{float(value):g}"


def sweep_points(sweep: Sweep, policies: Sequence[str]) -> list[Point]:
    """Every point of ``sweep`` for ``policies``: axis by axis, value by value, policy by policy."""
    return [Point(axis, value, p, axis.case(sweep.base, value))
            for axis in sweep.axes for value in axis.values
            for p in policies if axis.policies is None or p in axis.policies]


def evaluate_point(policy: str, case: BaseCase, seeds: int, seed: int = 0, *,
                   model_path: str | Path | None = None, env_overrides: Mapping[str, Any] | None = None,
                   num_threads: int | None = DEFAULT_THREADS) -> list[EpisodeRow]:
    """Run the ``seeds`` episodes of one point in one batched call and return their metric rows.

    Controllers get the case's gain preset; residual-ppo is loaded from ``model_path`` and, if
    ``case.period`` differs from its trained period, rebuilt with that period
    (:func:`with_period`). Diverged episodes are rows with ``diverged=True``, never an exception.

    Args:
        policy: a name of :data:`~ffsm_gym.evaluation.POLICIES`.
        case: the conditions.
        seeds: episodes, seeded ``seed + j``.
        seed: seed of episode 0.
        model_path: the residual model (default: the shipped one).
        env_overrides: env keywords on top of the case's (e.g. tighter divergence bounds).
        num_threads: numba threads of the batched env.

    Returns:
        The rows of :data:`KEPT_METRICS` in :data:`KEPT_CONVENTIONS` and :data:`KEPT_WINDOWS`.
    """
    env_kwargs = {**case.env_kwargs(), **dict(env_overrides or {})}
    run = {"progress": False, "keep_trajectories": (), "num_threads": num_threads}
    if policy == "residual-ppo":
        def factory(venv: Any) -> Any:
            agent = make_policy("residual-ppo", venv, model_path=model_path)
            return agent if agent.config.period == case.period else with_period(agent, case.period)

        rows = run_episodes(factory, env_kwargs, seeds, seed, label=policy, **run).rows
    else:
        scenario = EVAL_SCENARIOS[case.scenario]
        rows = evaluate_policy(policy, scenario, seeds, seed, gains_preset=case.gains,
                               env_overrides=env_kwargs, **run).result.rows
    return [r for r in rows
            if r.convention in KEPT_CONVENTIONS and r.window in KEPT_WINDOWS and r.metric in KEPT_METRICS]


def with_period(agent: Any, period: int) -> Any:
    """A copy of a loaded residual agent acting every ``period`` physics steps.

    The shipped agent was trained at period 10: at other periods it sees observations and holds its
    residual in ways it never met in training (out of distribution).
    """
    from agents.policy import ResidualPolicy

    config = dataclasses.replace(agent.config, period=period)
    return ResidualPolicy(agent.model, agent.normalize, agent.core.controller, config)


def point_digest(point: Point, sweep: Sweep, env_overrides: Mapping[str, Any], model_digest: str) -> str:
    """A short hash of what the point's result depends on (for its file name)."""
    key = (point.policy, point.case.key(point.policy), sweep.seeds, sweep.seed,
           (KEPT_CONVENTIONS, KEPT_WINDOWS, KEPT_METRICS),
           sorted((k, repr(v)) for k, v in env_overrides.items()),
           model_digest if point.policy == "residual-ppo" else "")
    return hashlib.sha256(repr(key).encode()).hexdigest()[:12]


def model_digest(model_path: str | Path | None) -> str:
    """A hash of the residual model's files (``""`` if there is none)."""
    if not residual_model_available(model_path):
        return ""
    path = resolve_model(model_path)
    path = path if path.exists() else path.with_name(path.name + ".zip")
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    h = hashlib.sha256()
    for f in files:
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:12]


# ------------------------------------------------------------------------------------------------
# Point files
# ------------------------------------------------------------------------------------------------
def write_rows_atomic(path: Path, rows: Iterable[SweepRow]) -> None:
    """Write rows as CSV with :data:`METRICS_COLUMNS` through a temporary file renamed into place."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp's 0600 would become the file's mode
        with os.fdopen(fd, "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(METRICS_COLUMNS)
            writer.writerows((*r[:6], int(r.diverged), *r[7:11], f"{r.metric_value:.6g}", r.metric_unit)
                             for r in rows)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def read_rows(path: Path) -> list[SweepRow]:
    """Read a file written by :func:`write_rows_atomic`.

    Raises:
        ValueError: if it is not such a file.
    """
    with open(path, newline="") as f:
        reader = csv.reader(f)
        if next(reader, None) != list(METRICS_COLUMNS):
            raise ValueError(f"{path}: not a sweep point file (header)")
        try:
            return [SweepRow(r[0], r[1], r[2], r[3], int(r[4]), int(r[5]), r[6] == "1", *r[7:11],
                             float(r[11]), r[12]) for r in reader]
        except (IndexError, ValueError) as exc:
            raise ValueError(f"{path}: malformed row: {exc}") from None


def read_point(path: Path, seeds: Sequence[int]) -> list[SweepRow] | None:
    """The rows of a finished point file, or ``None`` if it is missing, unreadable or incomplete.

    Complete: it holds the same number of rows (at least one) for each of ``seeds`` and no others.
    """
    if not path.is_file():
        return None
    try:
        rows = read_rows(path)
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    counts = {s: 0 for s in seeds}
    for r in rows:
        if r.seed not in counts:
            return None
        counts[r.seed] += 1
    return rows if min(counts.values()) > 0 and len(set(counts.values())) == 1 else None


def _point_rows(point: Point, episodes: Iterable[Any]) -> list[SweepRow]:
    """Label episode rows (or other points' rows) with ``point``'s axis, value, unit and policy."""
    head = (point.axis.name, format_value(point.value), point.axis.unit, point.policy)
    return [SweepRow(*head, r.seed, r.steps, r.diverged, r.joint, r.metric, r.convention, r.window,
                     r.metric_value if isinstance(r, SweepRow) else r.value,
                     r.metric_unit if isinstance(r, SweepRow) else r.unit) for r in episodes]


# ------------------------------------------------------------------------------------------------
# Running
# ------------------------------------------------------------------------------------------------
class SweepReport(NamedTuple):
    """What :func:`run_sweep` did."""

    out_dir: Path
    points: int  #: points of the sweep
    computed: int  #: evaluated in this run
    reused: int  #: finished earlier (file found) or copied from a point with the same conditions
    seconds: float  #: [s] wall time of this run
    policies: tuple[str, ...]
    notes: tuple[str, ...]  #: e.g. why residual-ppo was left out
    timed: int = 0  #: points with a recorded evaluation time (this run or before; copies have none)
    evaluation_seconds: float = 0.0  #: [s] sum of those times: the sweep's cost from scratch


def select_sweep_policies(policies: Sequence[str] | None,
                          model_path: str | Path | None) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The four controllers, plus residual-ppo if its model exists (``policies=None``), or ``policies``.

    Returns:
        ``(policies, notes)``.

    Raises:
        ValueError: for an unknown policy.
        FileNotFoundError: if residual-ppo is asked for and its model is missing.
    """
    if policies is None:
        if residual_model_available(model_path):
            return POLICIES, ()
        return CONTROLLER_NAMES, (f"residual-ppo left out: no model at {resolve_model_name(model_path)}",)
    unknown = [p for p in policies if p not in POLICIES]
    if unknown:
        raise ValueError(f"unknown policies {unknown}; valid policies: {list(POLICIES)}")
    if "residual-ppo" in policies:
        resolve_model(model_path)
    return tuple(dict.fromkeys(policies)), ()


def resolve_model_name(model_path: str | Path | None) -> str:
    """The residual model path as shown in messages."""
    return f"{DEFAULT_MODEL if model_path is None else model_path}[.zip]"


def run_sweep(sweep: Sweep, out: str | Path, *, policies: Sequence[str] | None = None,
              model_path: str | Path | None = None, env_overrides: Mapping[str, Any] | None = None,
              num_threads: int | None = DEFAULT_THREADS, log: TextIO | None = sys.stderr, plots: bool = True,
              command: str = "") -> SweepReport:
    """Evaluate every point of ``sweep`` not finished yet, then write the report into ``out``.

    Points are written to ``out/points/`` as they finish (resume: see the module docstring); one
    line per point goes to ``log``. A ``KeyboardInterrupt`` propagates, leaving the finished points.

    Args:
        sweep: the sweep.
        out: the report directory.
        policies: policies to evaluate (``None``: the controllers, plus residual-ppo if its model
            exists).
        model_path: the residual model (default: the shipped one).
        env_overrides: env keywords on top of every case's (a test hook: e.g. divergence bounds).
        num_threads: numba threads of the batched env.
        log: where progress lines go (``None``: nowhere).
        plots: write the figures.
        command: the command line shown in the README.

    Returns:
        The :class:`SweepReport`.
    """
    start = time.perf_counter()
    policies, notes = select_sweep_policies(policies, model_path)
    if "residual-ppo" in policies:
        notes += _agent_notes(model_path, sweep.base.period)
    overrides = dict(env_overrides or {})
    points = sweep_points(sweep, policies)
    if not points:
        raise ValueError(f"sweep {sweep.name!r} has no point for policies {list(policies)}")
    out = Path(out)
    points_dir = out / "points"
    points_dir.mkdir(parents=True, exist_ok=True)
    digest_model = model_digest(model_path) if "residual-ppo" in policies else ""
    seeds = [sweep.seed + j for j in range(sweep.seeds)]
    for note in notes:
        _log(log, f"note: {note}")
    finished: dict[str, list[SweepRow]] = {}  # digest -> rows of a finished point (this run or before)
    timings = _read_timings(points_dir)
    computed, files = 0, []
    for i, point in enumerate(points, 1):
        digest = point_digest(point, sweep, overrides, digest_model)
        path = points_dir / f"{point.axis.name}={format_value(point.value)}__{point.policy}__{digest}.csv"
        files.append(path)
        head = f"[{i}/{len(points)}] {point.label}"
        if (done := _reuse(point, path, digest, seeds, finished)) is not None:
            _log(log, f"{head}: {done}")
            continue
        t0 = time.perf_counter()
        rows = _point_rows(point, evaluate_point(point.policy, point.case, sweep.seeds, sweep.seed,
                                                 model_path=model_path, env_overrides=overrides,
                                                 num_threads=num_threads))
        write_rows_atomic(path, rows)
        timings[path.name] = round(time.perf_counter() - t0, 3)
        _write_timings(points_dir, timings)
        finished[digest], computed = rows, computed + 1
        n_div = len({r.seed for r in rows if r.diverged})
        _log(log, f"{head} ... {timings[path.name]:.1f} s" + (f" ({n_div} diverged)" if n_div else ""))
    stale = len(set(points_dir.glob("*.csv")) - set(files))
    if stale:
        _log(log, f"note: {stale} file(s) in {points_dir} belong to other settings; left in place")
    rows = [r for path in files for r in read_rows(path)]
    timed = [timings[f.name] for f in files if f.name in timings]
    report = SweepReport(out, len(points), computed, len(points) - computed, time.perf_counter() - start,
                         policies, notes, len(timed), float(sum(timed)))
    write_report(out, sweep, rows, report, plots=plots, command=command)
    return report._replace(seconds=time.perf_counter() - start)


def _reuse(point: Point, path: Path, digest: str, seeds: Sequence[int],
           finished: dict[str, list[SweepRow]]) -> str | None:
    """Skip a finished point or copy one with the same conditions; return what was done, or ``None``."""
    if (rows := read_point(path, seeds)) is not None:
        finished.setdefault(digest, rows)
        return "finished earlier"
    same = finished.get(digest) or _find_same(path.parent, digest, path, seeds)
    if same is None:
        return None
    write_rows_atomic(path, _point_rows(point, same))
    finished.setdefault(digest, same)
    return f"same conditions as {same[0].axis}={same[0].value}, copied"


def _read_timings(points_dir: Path) -> dict[str, float]:
    """The recorded evaluation times [s] by point file name (``{}`` if none or unreadable)."""
    try:
        data = json.loads((points_dir / TIMINGS_FILE).read_text())
    except (OSError, ValueError):
        return {}
    if not isinstance(data, dict):
        return {}
    return {str(k): float(v) for k, v in data.items() if isinstance(v, int | float)}


def _write_timings(points_dir: Path, timings: Mapping[str, float]) -> None:
    """Write the timings atomically (a temporary file renamed into place)."""
    path = points_dir / TIMINGS_FILE
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=points_dir)
    try:
        os.chmod(tmp, 0o666 & ~_umask())
        with os.fdopen(fd, "w") as f:
            json.dump(dict(sorted(timings.items())), f, indent=0)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _agent_notes(model_path: str | Path | None, period: int) -> tuple[str, ...]:
    """Notes on the residual agent's training conditions, from its ``config.json``.

    They tell which points lie outside its training distribution; ``()`` for a stand-in or an
    unreadable model.
    """
    try:
        from agents.policy import read_config

        config = read_config(resolve_model(model_path))
        trained = int(config["residual"]["period"])
        ranges = dict(config.get("randomization") or {})
    except (ImportError, OSError, KeyError, TypeError, ValueError):
        return ()
    units = {"amplitude": " N m", "frequency": " rad/s", "phase": " rad", "onset": " s"}
    drawn = ", ".join(f"{k} {float(v[0]):g}..{float(v[1]):g}{units.get(k, '')}" for k, v in ranges.items()
                      if isinstance(v, list | tuple) and len(v) == 2 and k != "phase")
    steps = config.get("num_timesteps", "?")
    notes = [f"the residual agent was trained at period {trained} for {steps} steps"
             + (f", on episodes drawn with {drawn}" if drawn else "")]
    if trained != period:
        notes.append(f"the base case runs the agent at period {period}, not its training period {trained}")
    return tuple(notes)


def _find_same(points_dir: Path, digest: str, path: Path, seeds: Sequence[int]) -> list[SweepRow] | None:
    """The rows of another finished point file with the same digest, if any."""
    for other in sorted(points_dir.glob(f"*__{digest}.csv")):
        if other != path and (rows := read_point(other, seeds)) is not None:
            return rows
    return None


def _log(log: TextIO | None, line: str) -> None:
    if log is not None:
        print(line, file=log, flush=True)


# ------------------------------------------------------------------------------------------------
# Aggregation
# ------------------------------------------------------------------------------------------------
class Stat(NamedTuple):
    """One row of ``summary.csv``: a metric summed over joints, over the seeds of one point."""

    axis: str
    value: str
    unit: str
    policy: str
    metric: str
    metric_unit: str
    seeds: int  #: episodes of the point
    diverged: int  #: of which diverged
    mean: float  #: over the episodes that did not diverge (NaN if all did)
    std: float  #: ``ddof = 1`` (NaN for fewer than two)
    min: float
    max: float


def summarize(rows: Sequence[SweepRow]) -> list[Stat]:
    """The :class:`Stat` of every point (in row order) and metric of :data:`SUMMARY_METRICS`."""
    sums: dict[tuple[str, str, str, str], dict[int, float]] = {}
    meta: dict[tuple[str, str, str, str], tuple[str, str]] = {}
    diverged: dict[tuple[str, str, str], dict[int, bool]] = {}
    for r in rows:
        point = (r.axis, r.value, r.policy)
        diverged.setdefault(point, {})[r.seed] = r.diverged
        if r.metric in SUMMARY_METRICS and r.convention == "integral" and r.window == "full":
            key = (*point, r.metric)
            per_seed = sums.setdefault(key, {})
            per_seed[r.seed] = per_seed.get(r.seed, 0.0) + r.metric_value
            meta[key] = (r.unit, r.metric_unit)
    stats = []
    for key, per_seed in sums.items():
        axis, value, policy, metric = key
        flags = diverged[(axis, value, policy)]
        ok = np.array([v for s, v in per_seed.items() if not flags[s]])
        std = float(np.std(ok, ddof=1)) if ok.size > 1 else math.nan
        mean, lo, hi = (float(f(ok)) for f in (np.mean, np.min, np.max)) if ok.size else (math.nan,) * 3
        stats.append(Stat(axis, value, meta[key][0], policy, metric, meta[key][1], len(per_seed),
                          sum(flags.values()), mean, std, lo, hi))
    return stats


def write_report(out: Path, sweep: Sweep, rows: Sequence[SweepRow], report: SweepReport, plots: bool = True,
                 command: str = "") -> None:
    """Write ``metrics.csv``, ``summary.csv``, the figures and ``README.md`` into ``out`` atomically.

    Each file is written in a temporary sibling directory and moved into ``out`` only when all
    are written (:func:`~ffsm_gym.evaluation.atomic_directory`); ``out/points`` is kept.
    """
    from ffsm_gym.sweep_report import plot_axis, readme  # figures and text (import this module's names)

    stats = summarize(rows)
    with atomic_directory(out) as tmp:
        write_rows_atomic(tmp / "metrics.csv", rows)
        with open(tmp / "summary.csv", "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(SUMMARY_COLUMNS)
            writer.writerows((*s[:8], *(f"{v:.6g}" for v in s[8:])) for s in stats)
        figures = [plot_axis(stats, sweep, a, tmp / f"iae_{a.name}.png") for a in sweep.axes
                   if plots and any(s.axis == a.name for s in stats)]
        (tmp / "README.md").write_text(readme(sweep, stats, report, command,
                                                           [p.name for p in figures]))
