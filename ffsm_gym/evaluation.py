"""The one evaluation path: a batched recorder, policies and scenarios by name, writers and tables.

Every evaluation (the ``evaluate.py`` CLI, the paper study of :mod:`ffsm_gym.study`, the residual
agent's checks) runs through :func:`run_episodes`: episodes are stepped together in
:class:`~ffsm_gym.vector.FFSMTrackVectorEnv` chunks, the *true* tracking error ``info["q"] - qr``
and the applied torque are recorded, and the metrics come from the pure functions of
:mod:`ffsm_gym.metrics` (:func:`~ffsm_gym.metrics.metric_rows`). A predictor is anything with
Stable-Baselines3's batch-first ``predict(obs (B, 16), state, episode_start (B,), deterministic)``.

Typical use::

    from ffsm_gym.evaluation import EVAL_SCENARIOS, evaluate_policy, format_table
    ev = evaluate_policy("tdlnsmc", EVAL_SCENARIOS["time-varying"], n_episodes=8, seed=0)
    print(format_table(ev.rows, convention="integral"))
"""

from __future__ import annotations

import contextlib
import csv
import math
import os
import shutil
import sys
import tempfile
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final, NamedTuple, Protocol

import numpy as np

from ffsm_gym.metrics import CONVENTIONS, MetricRow, metric_rows
from ffsm_gym.params import Disturbance
from ffsm_gym.scenarios import reference
from ffsm_gym.vector import FFSMTrackVectorEnv

#: The four sliding-mode controllers (:mod:`baselines`), in table order.
CONTROLLER_NAMES: Final = ("tdlnsmc", "lnsmc", "lsmc", "fosmc")
#: Every policy :func:`make_policy` builds by name.
POLICIES: Final = (*CONTROLLER_NAMES, "residual-ppo")
#: The residual PPO model used when no path is given (Stable-Baselines3 adds ``.zip``).
DEFAULT_MODEL: Final = Path(__file__).resolve().parents[1] / "models" / "residual_ppo"
#: Gain presets of the controllers (paper tables 2 and 4).
GAIN_PRESETS: Final = ("paper-high", "paper-low")
#: Columns of ``metrics.csv``, in order (the fields of :class:`EvalRow`).
CSV_COLUMNS: Final = ("policy", "scenario", "episode", "seed", "steps", "diverged", "joint", "metric",
                      "convention", "window", "value", "unit")
#: Metrics of the default table: tracking metrics (in the chosen convention), then torque metrics.
TABLE_METRICS: Final = ("ISE", "IAE", "IATE", "peak_torque", "saturation_time", "torque_tv")
#: The torque metrics of :func:`ffsm_gym.metrics.metric_rows` (convention ``"-"``).
TORQUE_METRICS: Final = ("peak_torque", "rms_torque", "control_energy", "saturation_time", "torque_tv")
_CONVENTION_LABELS: Final = {
    "integral": "integral (rad^2 s, rad s, rad s^2): true integrals over time",
    "paper": "paper (sums over 1 ms samples): plain sums, about integral / dt",
}
_PROGRESS_EVERY: Final = 1000  # [steps] between progress updates
#: numba threads for the batched env during an evaluation. One, by measurement on the 2-core
#: machine: the predictors' numpy work is single-threaded and dominates, so a second thread gained
#: nothing measurable (1.6e6 vs 1.7e6 env-steps/s, 250 episodes of TD-LnSMC), while with the other
#: core busy (another process) the parallel kernel fell to 4.7e4 env-steps/s, 36 times slower.
DEFAULT_THREADS: Final = 1


class Predictor(Protocol):
    """Stable-Baselines3's predictor protocol, batch-first (controllers and PPO alike)."""

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """Return ``(actions (B, n), state)`` for observations ``(B, 5 n + 1)``."""
        ...


# ------------------------------------------------------------------------------------------------
# Recorder
# ------------------------------------------------------------------------------------------------
class Trajectory(NamedTuple):
    """One recorded episode (``N`` steps that ran), for plotting and checks."""

    episode: int  #: episode index ``j`` (seeded ``seed + j``)
    t: np.ndarray  #: sample times [s], ``(N + 1,)``
    q: np.ndarray  #: true angles [rad], ``(N + 1, n)``
    qr: np.ndarray  #: reference angles [rad], ``(N + 1, n)``
    error: np.ndarray  #: true tracking error ``q - qr`` [rad], ``(N + 1, n)``
    tau: np.ndarray  #: applied (saturated) torque [N m], held over each step, ``(N, n)``
    saturated: np.ndarray  #: whether each torque command was clipped, bool ``(N, n)``
    diverged: bool  #: the episode ended by divergence


class EpisodeRow(NamedTuple):
    """One tidy metric row of one episode (a :class:`~ffsm_gym.metrics.MetricRow` plus the episode)."""

    episode: int  #: episode index ``j``
    seed: int  #: the sub-environment's seed, ``seed + j``
    steps: int  #: steps the episode ran (the metrics cover the finite part of them)
    diverged: bool  #: ended by divergence (its metrics cover only the part that ran)
    joint: str
    metric: str
    convention: str
    window: str
    value: float
    unit: str


class EpisodeResult(NamedTuple):
    """What :func:`run_episodes` recorded."""

    rows: list[EpisodeRow]  #: metric rows of every episode
    steps: np.ndarray  #: steps each episode ran, int ``(n_episodes,)``
    diverged: np.ndarray  #: whether each episode diverged, bool ``(n_episodes,)``
    trajectories: dict[int, Trajectory]  #: the kept episodes, by index
    dt: float  #: [s] step
    onset: float | None  #: [s] disturbance onset of episode 0 (``None`` when off), for plots


def run_episodes(
    make_predictor: Callable[[FFSMTrackVectorEnv], Predictor],
    env_kwargs: Mapping[str, Any],
    n_episodes: int,
    seed: int,
    batch_size: int = 256,
    keep_trajectories: Sequence[int] = (0,),
    progress: bool | None = None,
    label: str = "",
    onset: float | str | None = "disturbance",
    num_threads: int | None = DEFAULT_THREADS,
) -> EpisodeResult:
    """Run ``n_episodes`` episodes in batched chunks and compute their metrics.

    Episodes are split into chunks of at most ``batch_size`` sub-environments (equal sizes); each
    chunk is one :class:`~ffsm_gym.vector.FFSMTrackVectorEnv` with a fresh predictor
    ``make_predictor(vector_env)`` (its ``reset()`` is called, ``episode_start`` is ``True`` on the
    first step). Episode ``j`` is sub-environment ``j - j0`` of the chunk starting at ``j0``, reset
    with ``seed + j``, so it equals a single env seeded ``seed + j``. A chunk runs until the *first*
    episode of every sub-environment ended (truncated, or terminated by divergence); after its end
    an episode is masked out (its action zeroed, its autoreset ignored). A non-finite action for a
    running episode ends it as diverged (a recorded failure, not a crash).

    The error is ``info["q"] - qr(t)`` with the scenario's reference at the same times ``k dt``
    (the true state, not the noisy measurement). Metrics: :func:`ffsm_gym.metrics.metric_rows` in
    both conventions with its ``onset`` (the pre/post windows) = the episode's disturbance onset
    (the earliest over joints; ``None`` when off), over the finite part of a diverged episode.

    Args:
        make_predictor: builds the predictor for a vector env.
        env_kwargs: keywords of :class:`~ffsm_gym.env.FFSMTrackEnv`.
        n_episodes: number of episodes (``>= 1``).
        seed: seed of episode 0.
        batch_size: most sub-environments per chunk (memory: about ``17 N n`` bytes per episode of
            ``N`` steps, 1 MB for a 20 s episode).
        keep_trajectories: indices of the episodes whose trajectories are returned.
        progress: show a progress bar on stderr (tqdm if importable); ``None``: if stderr is a tty.
        label: prefix of the progress bar.
        onset: the onset [s] of the pre/post metric windows: ``"disturbance"`` (default) for each
            episode's disturbance onset, a number for a fixed time (e.g. to compare with a run
            without disturbance), ``None`` for the full window only.
        num_threads: numba threads of the batched env's kernel during the run (restored after);
            ``None`` keeps numba's setting. See :data:`DEFAULT_THREADS`.

    Returns:
        The :class:`EpisodeResult`.

    Raises:
        ValueError: for a non-positive ``n_episodes`` or ``batch_size``, an invalid ``onset``, or a
            predictor whose actions have the wrong shape.
    """
    if isinstance(onset, str) and onset != "disturbance":
        raise ValueError(f"onset must be 'disturbance', a time in s or None, got {onset!r}")
    n_episodes, batch_size = _positive_int("n_episodes", n_episodes), _positive_int("batch_size", batch_size)
    keep = {int(j) for j in keep_trajectories if 0 <= int(j) < n_episodes}
    n_chunks = math.ceil(n_episodes / batch_size)
    base, extra = divmod(n_episodes, n_chunks)
    sizes = [base + (c < extra) for c in range(n_chunks)]
    show = sys.stderr.isatty() if progress is None else progress
    rows: list[EpisodeRow] = []
    steps, diverged = np.zeros(n_episodes, np.int64), np.zeros(n_episodes, bool)
    trajectories: dict[int, Trajectory] = {}
    onset0: float | None = None
    j0 = 0
    with _progress_bar(show, label) as bar, _numba_threads(num_threads):
        for size in sizes:
            venv = FFSMTrackVectorEnv(size, **env_kwargs)
            if bar is not None:
                bar.total = n_chunks * venv.max_steps
            chunk = _record_chunk(venv, make_predictor(venv), seed + j0, bar)
            if j0 == 0:
                onset0 = chunk.onsets[0]
            qr = reference(venv.template.scenario.reference.as_array(), chunk.t)[:, 0]
            for i in range(size):
                j = j0 + i
                steps[j], diverged[j] = chunk.steps[i], chunk.diverged[i]
                traj = _trajectory(chunk, qr, i, j)
                window_onset = chunk.onsets[i] if onset == "disturbance" else onset
                for r in _metric_rows_or_nan(traj, venv.dt, window_onset, qr.shape[1]):
                    rows.append(EpisodeRow(j, seed + j, int(chunk.steps[i]), bool(chunk.diverged[i]), *r))
                if j in keep:
                    trajectories[j] = traj
            j0 += size
    return EpisodeResult(rows, steps, diverged, trajectories, float(venv.dt), onset0)


class _Chunk(NamedTuple):
    """Raw arrays of one chunk, time-major: sample ``k`` of sub-environment ``i`` is ``[k, i]``."""

    t: np.ndarray  #: [s] ``(N + 1,)``
    q: np.ndarray  #: [rad] ``(N + 1, B, n)``
    tau: np.ndarray  #: [N m] ``(N, B, n)``
    saturated: np.ndarray  #: bool ``(N, B, n)``
    steps: np.ndarray  #: int ``(B,)``
    diverged: np.ndarray  #: bool ``(B,)``
    onsets: list[float | None]  #: [s] per sub-environment


def _record_chunk(venv: FFSMTrackVectorEnv, predictor: Predictor, seed: int, bar: Any) -> _Chunk:
    """Step ``venv`` with ``predictor`` until every sub-environment's first episode ended."""
    b, n, n_steps = venv.num_envs, venv.single_action_space.shape[0], venv.max_steps
    obs, info = venv.reset(seed=seed)
    onsets = [disturbance_onset(venv.conditions[i][1]) for i in range(b)]
    if hasattr(predictor, "reset"):
        predictor.reset()
    q = np.empty((n_steps + 1, b, n))
    tau = np.zeros((n_steps, b, n))
    saturated = np.zeros((n_steps, b, n), bool)
    q[0] = info["q"]
    steps, diverged, active = np.full(b, n_steps), np.zeros(b, bool), np.ones(b, bool)
    start, state = np.ones(b, bool), None
    done_steps = 0
    for k in range(n_steps):
        actions, state = predictor.predict(obs, state=state, episode_start=start, deterministic=True)
        start = np.zeros(b, bool)
        actions = np.asarray(actions, dtype=np.float64)
        if actions.shape != (b, n):
            raise ValueError(f"predictor returned actions of shape {actions.shape}, expected ({b}, {n})")
        failed = active & ~np.isfinite(actions).all(axis=1)
        if failed.any():  # a non-finite command is the policy's failure: end the episode before it
            steps[failed], diverged[failed], active[failed] = k, True, False
        actions[~active] = 0.0
        obs, _, terminated, truncated, infos = venv.step(actions)
        q[k + 1], tau[k], saturated[k] = infos["q"], infos["tau"], infos["saturated"]
        ended = active & (terminated | truncated)
        if ended.any():
            steps[ended], diverged[ended], active[ended] = k + 1, terminated[ended], False
        if bar is not None and (k + 1) % _PROGRESS_EVERY == 0:
            bar.update(_PROGRESS_EVERY)
            done_steps += _PROGRESS_EVERY
        if not active.any():
            break
    if bar is not None:
        bar.update(n_steps - done_steps)
    return _Chunk(np.arange(n_steps + 1) * venv.dt, q, tau, saturated, steps, diverged, onsets)


def _trajectory(chunk: _Chunk, qr: np.ndarray, i: int, episode: int) -> Trajectory:
    """Episode ``i`` of ``chunk`` over its finite part (samples ``0 .. last finite <= steps``)."""
    stop = int(chunk.steps[i])
    finite = np.isfinite(chunk.q[:stop + 1, i]).all(axis=1)
    if not finite.all():
        stop = int(np.argmin(finite)) - 1  # the last sample before the first non-finite one
    q = chunk.q[:stop + 1, i].copy()
    return Trajectory(episode, chunk.t[:stop + 1], q, qr[:stop + 1], q - qr[:stop + 1],
                      chunk.tau[:stop, i].copy(), chunk.saturated[:stop, i].copy(), bool(chunk.diverged[i]))


def _metric_rows_or_nan(traj: Trajectory, dt: float, onset: float | None, n: int) -> list[MetricRow]:
    """:func:`metric_rows` of ``traj`` (both conventions), or NaN rows if it has no complete step."""
    if traj.tau.shape[0] >= 1:
        return metric_rows(traj.t, traj.error, traj.tau, traj.saturated, dt, onset=onset)
    t, zeros = np.array([0.0, dt]), np.zeros((1, n))
    template = metric_rows(t, np.zeros((2, n)), zeros, zeros.astype(bool), dt)
    return [r._replace(value=math.nan) for r in template]


@contextlib.contextmanager
def _numba_threads(count: int | None) -> Iterator[None]:
    """Run the block with ``count`` numba threads (``None``: unchanged), then restore the setting."""
    if count is None:
        yield
        return
    import numba

    previous = numba.get_num_threads()
    numba.set_num_threads(min(_positive_int("num_threads", count), numba.config.NUMBA_NUM_THREADS))
    try:
        yield
    finally:
        numba.set_num_threads(previous)


def disturbance_onset(disturbance: Disturbance | None) -> float | None:
    """Return the disturbance's onset [s], the earliest over joints, or ``None`` when it is off."""
    if disturbance is None:
        return None
    return float(np.min(np.atleast_1d(np.asarray(disturbance.onset, dtype=np.float64))))


@contextlib.contextmanager
def _progress_bar(show: bool, label: str) -> Iterator[Any]:
    """A tqdm bar on stderr (a plain line printer if tqdm is missing), or ``None``."""
    if not show:
        yield None
        return
    try:
        from tqdm import tqdm
    except ImportError:
        bar: Any = _LineProgress(label)
    else:
        bar = tqdm(total=0, desc=label or "episodes", unit="step", unit_scale=True, file=sys.stderr,
                   leave=False)
    try:
        yield bar
    finally:
        bar.close()


class _LineProgress:
    """A minimal stand-in for tqdm: prints ``label: done / total steps`` on one stderr line."""

    def __init__(self, label: str) -> None:
        self.label, self.total, self.done = label or "episodes", 0, 0

    def update(self, steps: int) -> None:
        self.done += steps
        print(f"\r{self.label}: {self.done}/{self.total} steps", end="", file=sys.stderr, flush=True)

    def close(self) -> None:
        print(file=sys.stderr)


def _positive_int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


# ------------------------------------------------------------------------------------------------
# Policies and scenarios by name
# ------------------------------------------------------------------------------------------------
def make_policy(name: str, env: Any, gains_preset: str = GAIN_PRESETS[0],
                model_path: str | Path | None = None, gains: Mapping[str, float] | None = None) -> Predictor:
    """Build the policy ``name`` (one of :data:`POLICIES`) for ``env``.

    The controllers come from :func:`baselines.make_controller` with ``gains_preset`` and the
    ``gains`` overrides; ``"residual-ppo"`` from ``agents.policy.load_policy(model_path or
    DEFAULT_MODEL, env)`` (imported lazily; ``gains_preset`` and ``gains`` do not apply to it).
    A vector env is replaced by its template single env (same configuration, which is what the
    builders read); every policy is a batch-first predictor.

    Raises:
        ValueError: for an unknown name (the message lists the valid ones), gain preset or gain,
            or if ``agents.policy`` cannot be imported.
        FileNotFoundError: if the residual model file does not exist.
    """
    single = getattr(env, "template", env)
    if name in CONTROLLER_NAMES:
        from baselines import make_controller

        return make_controller(name, single, gains_preset, **dict(gains or {}))
    if name == "residual-ppo":
        path = resolve_model(model_path)
        try:
            from agents.policy import load_policy
        except ImportError as exc:
            raise ValueError(f"policy 'residual-ppo' needs agents.policy.load_policy, which cannot be "
                             f"imported: {exc}") from exc
        return load_policy(path, single)
    raise ValueError(f"unknown policy {name!r}; valid policies: {list(POLICIES)}")


def resolve_model(model_path: str | Path | None = None) -> Path:
    """Return the residual model path (``DEFAULT_MODEL`` if ``None``) as given to ``load_policy``.

    Raises:
        FileNotFoundError: naming the path if neither it nor ``<path>.zip`` exists.
    """
    path = Path(DEFAULT_MODEL if model_path is None else model_path)
    if not (path.exists() or path.with_name(path.name + ".zip").exists()):
        raise FileNotFoundError(f"residual-ppo model not found: neither {path} nor {path}.zip exists "
                                "(train it first, or pass --model PATH)")
    return path


def residual_model_available(model_path: str | Path | None = None) -> bool:
    """Whether the residual model file exists (see :func:`resolve_model`)."""
    try:
        resolve_model(model_path)
    except FileNotFoundError:
        return False
    return True


@dataclass(frozen=True)
class EvalScenario:
    """An evaluation case: env keywords, the controllers' gain preset and a label."""

    name: str  #: short name, e.g. ``"low-gain"``
    label: str  #: human-readable description for tables and figures
    gains: str = GAIN_PRESETS[0]  #: gain preset of the controllers
    env_items: tuple[tuple[str, Any], ...] = ()  #: keywords of :class:`~ffsm_gym.env.FFSMTrackEnv`

    def env_kwargs(self, **overrides: Any) -> dict[str, Any]:
        """Return the env keywords (with ``overrides`` applied)."""
        return {**dict(self.env_items), **overrides}


#: The cases of ``evaluate.py --scenario`` (MODEL.md section 4); the first is the default.
EVAL_SCENARIOS: Final[dict[str, EvalScenario]] = {s.name: s for s in (
    EvalScenario("time-varying", "time-varying reference, table 2 gains"),
    EvalScenario("constant", "constant set-point, table 2 gains", env_items=(("scenario", "constant"),)),
    EvalScenario("low-gain", "time-varying reference, table 4 (low) gains", gains="paper-low"),
    EvalScenario("noise", "time-varying, table 4 gains, measurement noise std 0.05", gains="paper-low",
                 env_items=(("noise_std", 0.05),)),
)}


class EvalRow(NamedTuple):
    """One row of ``metrics.csv``: an :class:`EpisodeRow` labelled with its policy and scenario."""

    policy: str
    scenario: str
    episode: int
    seed: int
    steps: int
    diverged: bool
    joint: str
    metric: str
    convention: str
    window: str
    value: float
    unit: str


@dataclass(frozen=True)
class Evaluation:
    """The episodes of one policy (label) on one scenario (label)."""

    policy: str
    scenario: str
    result: EpisodeResult = field(repr=False)

    @property
    def rows(self) -> list[EvalRow]:
        """The metric rows, labelled."""
        return [EvalRow(self.policy, self.scenario, *r) for r in self.result.rows]


def evaluate_policy(policy: str, scenario: EvalScenario, n_episodes: int = 1, seed: int = 0, *,
                    gains_preset: str | None = None, gains: Mapping[str, float] | None = None,
                    model_path: str | Path | None = None, label: str | None = None,
                    env_overrides: Mapping[str, Any] | None = None, **run_kwargs: Any) -> Evaluation:
    """Run :func:`run_episodes` for a policy by name on an :class:`EvalScenario`.

    Args:
        policy: a name of :data:`POLICIES`.
        scenario: the case.
        n_episodes: number of episodes.
        seed: seed of episode 0.
        gains_preset: overrides the scenario's preset.
        gains: gain overrides (controllers only).
        model_path: residual model (``"residual-ppo"`` only).
        label: the policy label of the rows (default: ``policy``).
        env_overrides: env keywords on top of the scenario's (e.g. ``duration``).
        **run_kwargs: ``batch_size``, ``keep_trajectories``, ``progress``, ``onset``,
            ``num_threads`` of :func:`run_episodes`.
    """
    preset = scenario.gains if gains_preset is None else gains_preset
    if policy not in POLICIES:  # fail before building any env
        raise ValueError(f"unknown policy {policy!r}; valid policies: {list(POLICIES)}")
    if policy == "residual-ppo":
        resolve_model(model_path)
    label = policy if label is None else label
    result = run_episodes(lambda venv: make_policy(policy, venv, preset, model_path, gains),
                          scenario.env_kwargs(**dict(env_overrides or {})), n_episodes, seed,
                          label=f"{label} / {scenario.name}", **run_kwargs)
    return Evaluation(label, scenario.name, result)


# ------------------------------------------------------------------------------------------------
# Writers
# ------------------------------------------------------------------------------------------------
@contextlib.contextmanager
def atomic_directory(out_dir: str | Path) -> Iterator[Path]:
    """Yield a temporary sibling directory of ``out_dir``; on success move its files into ``out_dir``.

    Everything is written into ``<parent>/.<name>.tmp-XXXX``. Only when the ``with`` block ends
    without an exception (``KeyboardInterrupt`` included) are its files moved into ``out_dir``
    (created if needed; each file replaced by ``os.replace``, other files of ``out_dir`` kept).
    On any exception the temporary directory is removed and ``out_dir`` is left untouched.
    """
    out = Path(out_dir)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent))
    try:
        os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp's 0700 would become out_dir's mode
        yield tmp
        if not out.exists():
            tmp.rename(out)
            return
        for src in sorted(tmp.rglob("*")):
            if src.is_file():
                dst = out / src.relative_to(tmp)
                dst.parent.mkdir(parents=True, exist_ok=True)
                os.replace(src, dst)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_metrics_csv(path: str | Path, rows: Sequence[EvalRow]) -> None:
    """Write ``rows`` as a tidy long CSV with the columns :data:`CSV_COLUMNS`."""
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(CSV_COLUMNS)
        writer.writerows((*r[:-2], repr(r.value), r.unit) for r in rows)


def write_trajectories(path: str | Path, evaluations: Sequence[Evaluation]) -> None:
    """Write the kept trajectories to ``.npz``: arrays ``<policy>|<scenario>|<episode>|<field>``.

    Fields: ``t`` [s], ``q``, ``qr``, ``error`` [rad], ``tau`` [N m], ``saturated``, ``diverged``.
    """
    arrays: dict[str, np.ndarray] = {}
    for ev in evaluations:
        for j, traj in ev.result.trajectories.items():
            for name in ("t", "q", "qr", "error", "tau", "saturated", "diverged"):
                arrays[f"{ev.policy}|{ev.scenario}|{j}|{name}"] = np.asarray(getattr(traj, name))
    np.savez_compressed(path, **arrays)


def write_outputs(out_dir: str | Path, evaluations: Sequence[Evaluation], plots: bool = True) -> Path:
    """Write ``metrics.csv``, ``trajectories.npz`` and (``plots``) the figures, atomically.

    Figures, per scenario: ``<scenario>_angles.png``, ``<scenario>_errors.png``,
    ``<scenario>_torques.png`` (episode 0 of every policy overlaid). See :func:`atomic_directory`.

    Returns:
        ``out_dir`` as a path.
    """
    with atomic_directory(out_dir) as tmp:
        write_metrics_csv(tmp / "metrics.csv", [r for ev in evaluations for r in ev.rows])
        write_trajectories(tmp / "trajectories.npz", evaluations)
        if plots:
            save_standard_figures(tmp, evaluations)
    return Path(out_dir)


def save_standard_figures(directory: Path, evaluations: Sequence[Evaluation], title: str = "") -> list[Path]:
    """Save angle, error and torque figures of episode 0 per scenario into ``directory``."""
    from ffsm_gym import plots

    paths = []
    for scenario in dict.fromkeys(ev.scenario for ev in evaluations):
        group = [ev for ev in evaluations if ev.scenario == scenario and 0 in ev.result.trajectories]
        if not group:
            continue
        trajs = {ev.policy: ev.result.trajectories[0] for ev in group}
        onset = group[0].result.onset
        head = title or (EVAL_SCENARIOS[scenario].label if scenario in EVAL_SCENARIOS else scenario)
        for kind in plots.STANDARD_KINDS:
            path = directory / f"{scenario}_{kind}.png"
            plots.plot_joints(trajs, kind, path, onset=onset, title=head)
            paths.append(path)
    return paths


# ------------------------------------------------------------------------------------------------
# Tables
# ------------------------------------------------------------------------------------------------
def convention_label(convention: str) -> str:
    """The heading of a table in ``convention`` (e.g. ``"integral (rad^2 s, rad s, rad s^2) ..."``)."""
    if convention not in CONVENTIONS:
        raise ValueError(f"convention must be one of {CONVENTIONS}, got {convention!r}")
    return _CONVENTION_LABELS[convention]


def format_table(rows: Sequence[EvalRow], convention: str = "integral", window: str = "full",
                 metrics: Sequence[str] = TABLE_METRICS, markdown: bool = False,
                 include_diverged: bool = False, transpose: bool = False) -> str:
    """Format per-joint metrics with one column per policy (label), one row per metric and joint.

    Tracking metrics (ISE, IAE, IATE) are taken in ``convention`` only (a table never mixes
    conventions); torque metrics have none. Values are means over the episodes that did not
    diverge (over all episodes if every one diverged, marked ``*``); the last row counts episodes.

    Args:
        rows: rows of one scenario (from :attr:`Evaluation.rows`).
        convention: ``"integral"`` or ``"paper"``.
        window: ``"full"``, ``"pre"`` or ``"post"`` (disturbance onset windows).
        metrics: metric names, in row order.
        markdown: a Markdown pipe table instead of aligned plain text.
        include_diverged: average over diverged episodes too.
        transpose: one row per policy and one column per metric and joint instead.

    Raises:
        ValueError: if ``rows`` hold several scenarios or ``convention`` is unknown.
    """
    convention_label(convention)
    if len({r.scenario for r in rows}) > 1:
        raise ValueError(f"rows hold several scenarios {sorted({r.scenario for r in rows})}; one per table")
    policies = list(dict.fromkeys(r.policy for r in rows))
    cells: dict[tuple[str, str, str], list[float]] = {}
    diverged: dict[tuple[str, str, str], list[bool]] = {}
    units: dict[str, str] = {}
    joints: list[str] = []
    for r in rows:
        if r.window != window or r.metric not in metrics or r.convention not in (convention, "-"):
            continue
        key = (r.metric, r.joint, r.policy)
        cells.setdefault(key, []).append(r.value)
        diverged.setdefault(key, []).append(r.diverged)
        units[r.metric] = r.unit
        if r.joint not in joints:
            joints.append(r.joint)
    header = ["metric [unit]", *policies]
    body = []
    for metric in metrics:
        for joint in joints:
            if not any((metric, joint, p) in cells for p in policies):
                continue
            keys = [(metric, joint, p) for p in policies]
            values = [_mean_cell(cells.get(k, []), diverged.get(k, []), include_diverged) for k in keys]
            body.append([f"{metric} {joint} [{units[metric]}]", *values])
    body.append(["episodes (diverged)", *(_count_cell(rows, p) for p in policies)])
    if transpose:
        header, *body = [list(col) for col in zip(header, *body, strict=True)]
        header[0] = "policy"
    return _render(header, body, markdown)


def _mean_cell(values: list[float], diverged: list[bool], include_diverged: bool) -> str:
    if not values:
        return "-"
    ok = [v for v, d in zip(values, diverged, strict=True) if include_diverged or not d]
    if ok:
        return f"{float(np.mean(ok)):.4g}"
    return f"{float(np.mean(values)):.4g}*"


def _count_cell(rows: Sequence[EvalRow], policy: str) -> str:
    episodes = {(r.episode, r.diverged) for r in rows if r.policy == policy}
    return f"{len(episodes)} ({sum(d for _, d in episodes)})"


def _render(header: list[str], body: list[list[str]], markdown: bool) -> str:
    if markdown:
        rule = "|" + "|".join(["---"] + ["---:"] * (len(header) - 1)) + "|"
        return "\n".join(["| " + " | ".join(line) + " |" for line in [header]] + [rule]
                         + ["| " + " | ".join(line) + " |" for line in body])
    widths = [max(len(line[c]) for line in [header, *body]) for c in range(len(header))]

    def fmt(line: list[str]) -> str:
        return "  ".join(cell.ljust(w) if c == 0 else cell.rjust(w)
                         for c, (cell, w) in enumerate(zip(line, widths, strict=True)))

    return "\n".join([fmt(header), "  ".join("-" * w for w in widths), *map(fmt, body)])


# ------------------------------------------------------------------------------------------------
# The work of evaluate.py
# ------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class EvaluateOptions:
    """Options of ``evaluate.py`` (one field per flag; defaults equal the env's)."""

    policy: str = "tdlnsmc"  #: a name of :data:`POLICIES`, or ``"all"``
    scenario: str = "time-varying"  #: a key of :data:`EVAL_SCENARIOS`
    gains: str | None = None  #: gain preset overriding the scenario's
    episodes: int = 1  #: episodes per policy, seeded ``seed + j``
    seed: int = 0  #: seed of episode 0
    convention: str = "integral"  #: convention of the printed table
    out: Path | None = None  #: output directory (``None``: write nothing)
    plots: bool = True  #: write figures into ``out``
    model: Path | None = None  #: residual model (default :data:`DEFAULT_MODEL`)
    batch_size: int = 256  #: most episodes stepped together
    num_threads: int | None = DEFAULT_THREADS  #: numba threads of the batched env
    env_overrides: tuple[tuple[str, Any], ...] = ()  #: extra env keywords, e.g. ``(("duration", 2.0),)``
    progress: bool | None = None  #: progress bar on stderr (``None``: if a tty)


class EvaluateReport(NamedTuple):
    """What :func:`run_evaluation` did."""

    evaluations: list[Evaluation]
    table: str  #: the printed table (with its heading)
    skipped: list[str]  #: policies of ``"all"`` left out, with the reason
    out_dir: Path | None


def select_policies(policy: str, model: str | Path | None = None) -> tuple[list[str], list[str]]:
    """Resolve ``"all"`` (the controllers, plus ``"residual-ppo"`` if its model exists).

    Returns:
        ``(policies, skipped)``, ``skipped`` holding a reason per policy left out.

    Raises:
        ValueError: for an unknown policy (listing the valid ones).
    """
    if policy == "all":
        if residual_model_available(model):
            return list(POLICIES), []
        path = Path(DEFAULT_MODEL if model is None else model)
        return list(CONTROLLER_NAMES), [f"residual-ppo (no model at {path}[.zip])"]
    if policy not in POLICIES:
        raise ValueError(f"unknown policy {policy!r}; valid policies: {[*POLICIES, 'all']}")
    return [policy], []


def run_evaluation(options: EvaluateOptions) -> EvaluateReport:
    """Evaluate the chosen policies on one scenario, write the outputs and format the table.

    Raises:
        ValueError: for an unknown policy, scenario, preset or convention.
    """
    if options.scenario not in EVAL_SCENARIOS:
        raise ValueError(f"unknown scenario {options.scenario!r}; valid scenarios: {list(EVAL_SCENARIOS)}")
    convention_label(options.convention)
    if options.gains is not None and options.gains not in GAIN_PRESETS:
        raise ValueError(f"unknown gain preset {options.gains!r}; valid presets: {list(GAIN_PRESETS)}")
    scenario = EVAL_SCENARIOS[options.scenario]
    policies, skipped = select_policies(options.policy, options.model)
    evaluations = [evaluate_policy(p, scenario, options.episodes, options.seed, gains_preset=options.gains,
                                   model_path=options.model, env_overrides=dict(options.env_overrides),
                                   batch_size=options.batch_size, progress=options.progress,
                                   num_threads=options.num_threads)
                   for p in policies]
    preset = options.gains or scenario.gains
    heading = (f"{scenario.name}: {scenario.label} (gains {preset}); {options.episodes} episode(s) from seed "
               f"{options.seed}; window full\nconvention: {convention_label(options.convention)}")
    table = heading + "\n" + format_table([r for ev in evaluations for r in ev.rows], options.convention)
    out = None
    if options.out is not None:
        out = write_outputs(options.out, evaluations, plots=options.plots)
    return EvaluateReport(evaluations, table, skipped, out)
