"""The one recorder: run any predictor on batched ``FFSMTrack-v0`` episodes and compute their metrics.

Every evaluation of the project (``evaluate.py``, the paper study, the sweeps, the reports, the tuning)
runs through :func:`run_episodes`: episodes are stepped together in
:class:`~ffsm_gym.vector.FFSMTrackVectorEnv` chunks, the *true* tracking error ``info["q"] - qr`` and
the applied torque are recorded, and the metrics come from the pure functions of
:mod:`ffsm_gym.metrics` (:func:`~ffsm_gym.metrics.metric_rows`). A predictor is anything with
Stable-Baselines3's batch-first ``predict`` (:class:`ffsm_gym.protocols.Predictor`).
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import math
import sys
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any, Final, NamedTuple

import numpy as np

from ffsm_gym.checks import check_positive_int
from ffsm_gym.metrics import MetricRow, metric_rows
from ffsm_gym.params import Disturbance
from ffsm_gym.protocols import Predictor
from ffsm_gym.scenarios import reference
from ffsm_gym.vector import FFSMTrackVectorEnv

_PROGRESS_EVERY: Final = 1000  # [steps] between progress updates
#: numba threads for the batched env during an evaluation: one (the measurement is in
#: ``docs/performance.md``: the predictors' numpy work dominates, and a busy second core makes the
#: parallel kernel much slower).
DEFAULT_THREADS: Final = 1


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


class EpisodeResult(NamedTuple):
    """What :func:`run_episodes` recorded."""

    rows: list[MetricRow]  #: metric rows of every episode (labelled with episode, seed, steps, diverged)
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
    policy: str = "",
    case: str = "",
    workers: int = 1,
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

    The error is ``info["q"] - qr(t)`` with the episode's reference (the scenario's, or its draw under
    ``reference_randomization``) at the same times ``k dt``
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
        policy: the ``policy`` label of the rows.
        case: the ``case`` label of the rows.
        workers: chunks run side by side in this many threads when every chunk's predictor is its own
            compiled law (``compiled_law``: its loop releases the GIL); the results are the same.
            Keep 1 inside a pool of worker processes (a sweep, a tuning study).

    Returns:
        The :class:`EpisodeResult`.

    Raises:
        ValueError: for a non-positive ``n_episodes`` or ``batch_size``, an invalid ``onset``, or a
            predictor whose actions have the wrong shape.
    """
    if isinstance(onset, str) and onset != "disturbance":
        raise ValueError(f"onset must be 'disturbance', a time in s or None, got {onset!r}")
    n_episodes = check_positive_int("n_episodes", n_episodes)
    batch_size = check_positive_int("batch_size", batch_size)
    keep = {int(j) for j in keep_trajectories if 0 <= int(j) < n_episodes}
    n_chunks = math.ceil(n_episodes / batch_size)
    base, extra = divmod(n_episodes, n_chunks)
    sizes = [base + (c < extra) for c in range(n_chunks)]
    show = sys.stderr.isatty() if progress is None else progress
    workers = check_positive_int("workers", workers)
    starts = [sum(sizes[:c]) for c in range(n_chunks)]
    with _progress_bar(show, label) as bar, _numba_threads(num_threads):
        venvs = [FFSMTrackVectorEnv(size, **env_kwargs) for size in sizes]
        if bar is not None:
            bar.total = n_chunks * venvs[0].max_steps
        predictors = [make_predictor(venv) for venv in venvs]
        # Chunks run side by side only for compiled laws (their loops release the GIL), each its own.
        side_by_side = workers > 1 and n_chunks > 1 and len({id(p) for p in predictors}) == n_chunks \
            and all(hasattr(p, "compiled_law") for p in predictors)

        def run(c: int) -> _ChunkResult:
            return _chunk_result(venvs[c], predictors[c], seed, starts[c], bar, keep, onset, policy, case)

        if side_by_side:
            with concurrent.futures.ThreadPoolExecutor(min(workers, n_chunks)) as pool:
                results = list(pool.map(run, range(n_chunks)))
        else:
            results = [run(c) for c in range(n_chunks)]
    rows = [row for r in results for row in r.rows]
    trajectories = {j: traj for r in results for j, traj in r.trajectories.items()}
    return EpisodeResult(rows, np.concatenate([r.steps for r in results]),
                         np.concatenate([r.diverged for r in results]), trajectories, float(venvs[0].dt),
                         results[0].onset)


class _ChunkResult(NamedTuple):
    """The metrics of one chunk's episodes (:func:`_chunk_result`)."""

    rows: list[MetricRow]
    steps: np.ndarray
    diverged: np.ndarray
    trajectories: dict[int, Trajectory]
    onset: float | None  #: [s] the chunk's first episode's disturbance onset


def _chunk_result(venv: FFSMTrackVectorEnv, predictor: Predictor, seed: int, j0: int, bar: Any,
                  keep: set[int], onset: float | str | None, policy: str, case: str) -> _ChunkResult:
    """Run the chunk of episodes ``j0 .. j0 + B - 1`` (seeds ``seed + j``) and compute their metrics."""
    chunk = _record_chunk(venv, predictor, seed + j0, bar)
    rows: list[MetricRow] = []
    trajectories: dict[int, Trajectory] = {}
    for i in range(venv.num_envs):
        j = j0 + i
        qr = reference(chunk.references[i], chunk.t)[:, 0]
        traj = _trajectory(chunk, qr, i, j)
        window_onset = chunk.onsets[i] if onset == "disturbance" else onset
        labels = {"policy": policy, "case": case, "episode": j, "seed": seed + j,
                  "steps": int(chunk.steps[i]), "diverged": bool(chunk.diverged[i])}
        rows += [r._replace(**labels) for r in _metric_rows_or_nan(traj, venv.dt, window_onset, qr.shape[1])]
        if j in keep:
            trajectories[j] = traj
    return _ChunkResult(rows, chunk.steps.copy(), chunk.diverged.copy(), trajectories, chunk.onsets[0])


class _Chunk(NamedTuple):
    """Raw arrays of one chunk, time-major: sample ``k`` of sub-environment ``i`` is ``[k, i]``."""

    t: np.ndarray  #: [s] ``(N + 1,)``
    q: np.ndarray  #: [rad] ``(N + 1, B, n)``
    tau: np.ndarray  #: [N m] ``(N, B, n)``
    saturated: np.ndarray  #: bool ``(N, B, n)``
    steps: np.ndarray  #: int ``(B,)``
    diverged: np.ndarray  #: bool ``(B,)``
    onsets: list[float | None]  #: [s] per sub-environment
    #: each sub-environment's reference rows ``(4, n)`` of its first episode
    #: (:meth:`~ffsm_gym.scenarios.SinusoidalReference.as_array`)
    references: list[np.ndarray]


def _record_chunk(venv: FFSMTrackVectorEnv, predictor: Predictor, seed: int, bar: Any) -> _Chunk:
    """Step ``venv`` with ``predictor`` until every sub-environment's first episode ended.

    A predictor with a compiled law (``compiled_law``, the controllers of :mod:`baselines`) runs in the
    env's compiled loop (:meth:`~ffsm_gym.vector.FFSMTrackVectorEnv.run_compiled`: the same episodes,
    no Python per step); any other is stepped through ``predict``.
    """
    b, n_steps = venv.num_envs, venv.max_steps
    obs, info = venv.reset(seed=seed)
    onsets = [disturbance_onset(venv.conditions[i][1]) for i in range(b)]
    # taken now: a sub-env that ends early is reset (and may draw a new reference) before the chunk ends
    references = [venv.episode_scenarios[i].reference.as_array() for i in range(b)]
    t = np.arange(n_steps + 1) * venv.dt
    if hasattr(predictor, "compiled_law"):
        rec = venv.run_compiled(predictor.compiled_law(b), _PROGRESS_EVERY,
                                None if bar is None else bar.update)
        return _Chunk(t, rec.q, rec.tau, rec.saturated, rec.steps, rec.diverged, onsets, references)
    return _step_chunk(venv, predictor, obs, info, t, onsets, references, bar)


def _step_chunk(venv: FFSMTrackVectorEnv, predictor: Predictor, obs: np.ndarray, info: dict[str, Any],
                t: np.ndarray, onsets: list[float | None], references: list[np.ndarray], bar: Any) -> _Chunk:
    """:func:`_record_chunk` through ``predictor.predict``, one Python step at a time."""
    b, n, n_steps = venv.num_envs, venv.single_action_space.shape[0], venv.max_steps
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
    return _Chunk(t, q, tau, saturated, steps, diverged, onsets, references)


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
    numba.set_num_threads(min(check_positive_int("num_threads", count), numba.config.NUMBA_NUM_THREADS))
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
