"""Does a learned residual earn its place? ``python evaluate.py --report residual --runs DIR [DIR ...]``.

Every training run directory given (``train.py``'s output; ``--runs`` also takes parents of run
directories) is one seed of one agent: its ``config.json`` names the env id and the algorithm, so
runs group into agents (``residual-ppo`` on TD-LnSMC, ``residual-ppo-tde`` on TD-LnSMC + TDE,
``residual-ppo-tuned`` on the tuned gains; other algorithms ``residual-<algo>``,
``residual-<algo>-tde``, ...). Each seed's ``best/`` model (selected on validation episodes, seeds
from 700000) is evaluated beside the peers (TD-LnSMC, ``tdlnsmc-tuned``, ``tdlnsmc-tde``) on the
cases of :data:`CASES`, whose seeds are disjoint from training, tuning and validation.

**Statistics.** A *score* is a summed-over-joints metric of one episode divided by TD-LnSMC's on the
same episode (lower is better). Across the training seeds of an agent the report gives the
interquartile mean (IQM) of the scores with a stratified bootstrap 95 % interval (rliable, strata =
episodes), and the probability of improvement over each peer (rliable's, per episode, averaged).
The goals of the comparison (:func:`goal_rows`) are checked seed by seed. Every claim of the
README is generated from these numbers.
"""

from __future__ import annotations

import filecmp
import json
import math
import os
import shutil
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final, NamedTuple

import numpy as np

from ffsm_gym.files import atomic_directory, atomic_file
from ffsm_gym.params import Disturbance
from ffsm_gym.randomization import HELD_OUT_SEED, RANDOM_REFERENCE, scenario_kwargs
from ffsm_gym.scenarios import Scenario, SinusoidalReference
from ffsm_lab.backends import Backend, run_units
from ffsm_lab.evaluate import Evaluation, evaluate_policy
from ffsm_lab.peers_report import Peer, peers
from ffsm_lab.records import episode_ratios, mean_ratio, per_episode, write_metrics_csv
from ffsm_lab.registry import CASES, EvalCase, get_policy
from ffsm_lab.stats import Interval, improvement_probability, mean_ci, seed_aggregate
from ffsm_lab.sweep.spec import BaseCase
from ffsm_lab.tables import markdown_table

#: The label of the reference of every score (TD-LnSMC, table 2 gains).
REFERENCE: Final = "tdlnsmc"


def _with_phases(name: str, label: str, base: BaseCase) -> EvalCase:
    """A sweep's base case as an evaluation case, its disturbance phases drawn per episode.

    ``base`` is the paper's time-varying case with one condition changed; each coordinate's phase is
    drawn uniformly in ``[0, 2 pi)`` from the episode's seed, held out (from :data:`HELD_OUT_SEED`).
    """
    phases = f"; disturbance phases drawn per episode (held-out seeds from {HELD_OUT_SEED})"
    return EvalCase(name, label + phases,
                    env_items=tuple(base.env_kwargs().items()), default_seed=HELD_OUT_SEED)


def _sine(name: str, offset: tuple[float, ...], amplitude: tuple[float, ...], frequency: tuple[float, ...],
          phase: tuple[float, ...]) -> Scenario:
    """A sinusoidal reference [rad, rad/s, rad], from rest at its offsets (as the time-varying case)."""
    return Scenario(name, SinusoidalReference(offset, amplitude, frequency, phase), q0=offset)


#: References no agent is trained on (**choice**), case name -> scenario: other offsets, amplitudes,
#: frequencies and phases, each from rest at its offsets. The first starts ``q0`` and ``q2`` 0.43 rad
#: off, the second ``q1`` 0.9 rad off; both are possible draws of ``ReferenceRandomization()`` (the
#: ``random-reference`` training scenario). The third is not: ``q0``'s frequency, ``q1``'s offset and
#: ``q2``'s amplitude lie beyond its ranges (it starts ``q1`` 0.5 rad off).
UNSEEN_REFERENCES: Final = {
    "reference-unseen": _sine("unseen-sine", (math.pi / 6, math.pi / 3, -math.pi / 6), (0.5, 0.6, 0.6),
                              (1.2, 1.5, 1.0), (math.pi / 3, 0.0, math.pi / 4)),
    "reference-unseen-2": _sine("unseen-sine-2", (math.pi / 3, 0.0, math.pi / 4), (0.3, 0.9, 0.4),
                                (0.5, 0.6, 2.0), (0.0, math.pi / 2, math.pi)),
    "reference-unseen-3": _sine("unseen-sine-3", (-math.pi / 4, math.pi / 2, -math.pi / 3), (0.4, 0.5, 1.1),
                                (2.6, 0.9, 0.7), (math.pi / 6, 3 * math.pi / 2, 0.0)),
}


def _reference_label(scenario: Scenario) -> str:
    """The case label of an unseen reference, its terms printed from the scenario (radians)."""
    ref = scenario.reference
    terms = ", ".join(f"{c:.3g} + {a:.3g} sin({w:.3g} t + {p:.3g})" for c, a, w, p in
                      zip(ref.offset, ref.amplitude, ref.frequency, ref.phase, strict=True))
    # the ranges the random-reference training scenario draws from, taken where it is defined
    ranges = scenario_kwargs(RANDOM_REFERENCE)["reference_randomization"]
    family = "inside" if ranges.contains(scenario) else "outside"
    return (f"a reference no agent was trained on ([{terms}] rad; {family} the random-reference training "
            "ranges), table 2 gains, disturbance and model mismatch drawn per episode as in training "
            f"(held-out seeds from {HELD_OUT_SEED})")


#: Cases outside the training distribution (payload, disturbances beyond its ranges): each once at the
#: paper's disturbance phases (one episode, as the paper's case), and over drawn phases; and the
#: :data:`UNSEEN_REFERENCES`, under the training distribution's disturbance and mismatch.
OOD_CASES: Final = {c.name: c for c in (
    EvalCase("payload", "time-varying, table 2 gains, the Table 1 target grasped (unknown to every policy)",
             env_items=(("payload", True),)),
    EvalCase("disturbance-40Nm", "time-varying, table 2 gains, disturbance 40 N m at 10 rad/s (training: "
             "0-25 N m)", env_items=(("disturbance", Disturbance(amplitude=40.0)),)),
    EvalCase("disturbance-25rad/s", "time-varying, table 2 gains, disturbance 15 N m at 25 rad/s (training: "
             "2-15 rad/s)", env_items=(("disturbance", Disturbance(frequency=25.0)),)),
    _with_phases("payload-phases", "time-varying, table 2 gains, the Table 1 target grasped",
                 BaseCase(payload=True)),
    _with_phases("disturbance-40Nm-phases", "time-varying, table 2 gains, disturbance 40 N m at 10 rad/s",
                 BaseCase(amplitude=40.0)),
    _with_phases("disturbance-25rad/s-phases", "time-varying, table 2 gains, disturbance 15 N m at 25 rad/s",
                 BaseCase(frequency=25.0)),
    # the randomized case's plants, disturbances and held-out seeds, on another reference
    *(EvalCase(name, _reference_label(scenario),
               env_items=(("scenario", scenario), *CASES["randomized"].env_items),
               default_seed=CASES["randomized"].default_seed)
      for name, scenario in UNSEEN_REFERENCES.items()),
)}
#: The cases and their episode counts.
EPISODES: Final = {"time-varying": 1, "constant": 1, "randomized": 50, "noise-0.01": 10, "noise-0.05": 10,
                   "payload": 1, "disturbance-40Nm": 1, "disturbance-25rad/s": 1, "payload-phases": 20,
                   "disturbance-40Nm-phases": 20, "disturbance-25rad/s-phases": 20,
                   **{name: 20 for name in UNSEEN_REFERENCES}}
#: The three cases of the goals against TD-LnSMC.
GOAL_CASES: Final = ("time-varying", "constant", "randomized")
HEADLINE: Final = ("IAE", "IATE")
#: The metrics of the per-case tables.
CASE_METRICS: Final = ("IAE", "IATE", "ISE", "torque_tv")
#: The agent of goal 1 (checked against TD-LnSMC joint by joint and against ``tdlnsmc-tuned``); every
#: other learned policy is held to goal 2's checks against its own base (:func:`own_base`).
GOAL1_AGENT: Final = "residual-ppo"
#: What the issue's goals are for its two agents, in the README (the others': :func:`goal_text`).
GOAL_TEXT: Final = {
    GOAL1_AGENT: "goal 1: below TD-LnSMC on every joint in the three goal cases, and below "
                 "`tdlnsmc-tuned` on the randomized case",
    "residual-ppo-tde": "goal 2: below `tdlnsmc-tde` on the randomized and noisy cases, not above it "
                        "out of distribution",
}
#: Goal thresholds: ISE at most this factor of TD-LnSMC's; torque total variation at most this.
ISE_SLACK: Final = 1.005
TV_LIMIT: Final = 1.25


def case(name: str) -> EvalCase:
    """An evaluation case of the registry or of :data:`OOD_CASES`."""
    return OOD_CASES[name] if name in OOD_CASES else CASES[name]


@dataclass(frozen=True)
class Run:
    """One training seed of one agent."""

    agent: str  #: e.g. ``"residual-ppo"``
    seed: int
    path: Path  #: the run directory
    config: Mapping[str, Any]

    @property
    def model(self) -> Path:
        """The evaluated model: the run's ``best/`` (validation), else ``final/``."""
        return self.path / "best" if (self.path / "best").is_dir() else self.path / "final"

    @property
    def label(self) -> str:
        """The rows' policy label, e.g. ``"residual-ppo s3"``."""
        return f"{self.agent} s{self.seed}"


def find_runs(paths: Sequence[str | Path]) -> list[Run]:
    """The run directories among ``paths`` and their children (a run holds ``final/config.json``).

    Raises:
        ValueError: if no run is found, two runs are the same agent and seed, or a run trained on
            another base controller than its env id's (``env_kwargs`` ``base``): the report's agents
            and goals are those of the registered ids, so such a run would pass for one of them.
    """
    from agents.env import RESIDUAL_IDS

    dirs: list[Path] = []
    for p in map(Path, paths):
        dirs += [p] if (p / "final" / "config.json").is_file() else sorted(
            d for d in p.iterdir() if (d / "final" / "config.json").is_file()) if p.is_dir() else []
    runs = []
    for d in dirs:
        config = json.loads((d / "final" / "config.json").read_text())
        key = (config.get("env_id", "FFSMResidual-v0"), config.get("algo", "ppo"))
        base, expected = config.get("residual", {}).get("base"), RESIDUAL_IDS.get(key[0])
        if base is not None and expected is not None and base != expected:
            raise ValueError(f"{d}: trained on base {base!r}, not {key[0]}'s {expected!r}; the report "
                             f"compares the registered agents {list(RESIDUAL_IDS)} only")
        agent = _agent_names().get(key) or _other_algorithm(*key)
        runs.append(Run(agent, int(config["seed"]), d, config))
    if not runs:
        raise ValueError(f"no training run (a directory with final/config.json) in {[str(p) for p in paths]}")
    seen = [(r.agent, r.seed) for r in runs]
    if len(set(seen)) != len(seen):
        raise ValueError(f"two runs of the same agent and seed among {[str(r.path) for r in runs]}")
    return sorted(runs, key=lambda r: (r.agent, r.seed))


#: What the report reads of a run besides its evaluated model directory (``best/`` or ``final/``).
RUN_FILES: Final = ("final/config.json", "eval/evaluations.npz", "train_time.json")


def archive_runs(paths: Sequence[str | Path], dest: str | Path) -> list[Path]:
    """Copy what the report reads of each run into ``dest/<agent>_s<seed>/`` (about 0.2 MB a run).

    The copy is itself a run for :func:`find_runs` and :func:`run_report`: the evaluated model
    directory, the run's config, its validation curve and its training time. Checkpoints, the final
    model (when a validation-selected one exists) and logs are left out. Each run is written
    atomically.

    A seed already in ``dest`` with the same files, byte for byte (the same run archived again, or
    an archive archived into itself), is left in place, so a whole output directory can be archived
    again after more seeds finished.

    Raises:
        ValueError: from :func:`find_runs`, or naming the archived run if ``dest`` already holds that
            agent and seed with other files (an archived seed is never overwritten: delete it to
            replace it).
        FileNotFoundError: naming a file the report needs that a run lacks.
    """
    runs = find_runs(paths)
    plan = [(run, Path(dest) / f"{run.agent}_s{run.seed}", _report_files(run)) for run in runs]
    for run, target, files in plan:
        missing = [f for f in files if not (run.path / f).is_file()]
        if missing:
            raise FileNotFoundError(f"{run.path} lacks {missing}, which the report reads")
        if target.exists() and not _same_files(run.path, target, files):
            raise ValueError(f"{target} already holds {run.label} with other files; delete it to archive "
                             f"{run.path} instead")
    for run, target, files in plan:
        if target.exists():
            continue  # already archived, byte for byte
        with atomic_directory(target, replace=True) as tmp:
            for name in files:
                (tmp / name).parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(run.path / name, tmp / name)
    return [target for _, target, _ in plan]


def _same_files(source: Path, target: Path, files: Sequence[str]) -> bool:
    """Whether ``target`` holds exactly ``files`` of ``source``, with the same bytes."""
    held = sorted(str(f.relative_to(target)) for f in target.rglob("*") if f.is_file())
    return held == sorted(files) and all(filecmp.cmp(source / f, target / f, shallow=False) for f in files)


def _report_files(run: Run) -> list[str]:
    """The paths, relative to the run, of the files the report reads."""
    model = [f"{run.model.name}/{f.name}" for f in run.model.iterdir() if f.is_file()]
    return sorted({*RUN_FILES, *model})


def _agent_names() -> dict[tuple[str, str], str]:
    """The learned policies of :data:`agents.registry.LEARNED` by (env id, algorithm)."""
    from agents.registry import LEARNED

    return {(spec.env_id, spec.algo): name for name, spec in LEARNED.items()}


def _env_policy(env_id: str) -> str | None:
    """The learned policy trained on ``env_id`` (the first of :data:`agents.registry.LEARNED`), if any."""
    from agents.registry import LEARNED

    return next((name for name, spec in LEARNED.items() if spec.env_id == env_id), None)


def _other_algorithm(env_id: str, algo: str) -> str:
    """The agent name of a run of ``algo`` on a policy's env id (``residual-sac-tde``: SAC on TDE's)."""
    policy = _env_policy(env_id) or GOAL1_AGENT
    return policy.replace("residual-ppo", f"residual-{algo}", 1)


def _agent_policy(run: Run) -> str:
    """The learned policy that loads a run's model: the first of its env id, whatever the algorithm.

    The model's ``config.json`` names its base controller; the policy adds its deployment settings
    (:attr:`agents.registry.LearnedPolicySpec.deployment`), e.g. ``residual-ppo-tde``'s noise gate.

    Raises:
        ValueError: if no learned policy is trained on the run's env id.
    """
    env_id = run.config.get("env_id", "FFSMResidual-v0")
    if (name := _env_policy(env_id)) is None:
        raise ValueError(f"{run.path}: no learned policy is trained on {env_id!r}")
    return name


def own_base(agent: str) -> str | None:
    """The base controller a learned policy is held to goal 2's checks against, or ``None``.

    The base of its env id (:data:`agents.env.RESIDUAL_IDS`) for every learned policy of
    :data:`agents.registry.LEARNED` but :data:`GOAL1_AGENT`; ``None`` for that one and for the runs
    of other algorithms (``residual-sac``), which have no goal rows.
    """
    from agents.env import RESIDUAL_IDS
    from agents.registry import LEARNED

    spec = LEARNED.get(agent)
    return None if spec is None or agent == GOAL1_AGENT else RESIDUAL_IDS[spec.env_id]


def goal_text(agent: str) -> str | None:
    """What ``agent``'s goal rows check, for the README (``None``: it has none)."""
    if agent in GOAL_TEXT:
        return GOAL_TEXT[agent]
    base = own_base(agent)
    if base is None:
        return None
    return f"not a goal of the issue; goal 2's checks against its own base, `{base}`"


class _Unit(NamedTuple):
    """One evaluation of the report: a policy (a peer or a run's model) on one case."""

    case: str
    episodes: int
    policy: str
    label: str
    gains: Mapping[str, float] | None
    model: Path | None
    duration: float | None


def _evaluate_unit(unit: _Unit) -> Evaluation:
    """Evaluate one unit (module level: it runs in the backend's workers)."""
    env = {} if unit.duration is None else {"duration": unit.duration}
    return evaluate_policy(unit.policy, case(unit.case), unit.episodes, gains=unit.gains,
                           model_path=unit.model, label=unit.label, env_overrides=env,
                           keep_trajectories=(0,), progress=False)


def evaluate_all(runs: Sequence[Run], episodes: Mapping[str, int], peer_list: Sequence[Peer],
                 progress: bool | None = None, duration: float | None = None,
                 backend: Backend | None = None) -> dict[str, dict[str, Evaluation]]:
    """Case -> label -> evaluation, for the peers and every run (peers first, then runs, in order).

    Every (policy, case) pair is one unit of ``backend`` (default ``serial``); its episodes are seeded
    by the case, so the results are the same on every backend.
    """
    units = [_Unit(name, n, p.policy, p.label, p.gains, None, duration)
             for name, n in episodes.items() for p in peer_list]
    units += [_Unit(name, n, _agent_policy(run), run.label, None, run.model, duration)
              for name, n in episodes.items() for run in runs]
    done = dict(run_units(_evaluate_unit, units, Backend("serial") if backend is None else backend,
                          label="evaluations", progress=progress))
    out: dict[str, dict[str, Evaluation]] = {name: {} for name in episodes}
    for i, unit in enumerate(units):
        out[unit.case][unit.label] = done[i]
    return out


def scores(ev: Evaluation, reference: Evaluation, metric: str, joint: str | None = None) -> np.ndarray:
    """Per-episode ``metric`` (summed over the joints, or of ``joint``) relative to ``reference``'s."""
    return episode_ratios(ev.rows, reference.rows, metric, None if joint is None else (joint,))


class AgentStat(NamedTuple):
    """An agent's (or a peer's) score on one case and metric across seeds."""

    iqm: Interval  #: IQM over seeds and episodes with its stratified bootstrap interval
    improvement: dict[str, Interval]  #: peer -> probability that the agent scores lower


def seeds_text(n: int) -> str:
    """``"1 seed"``, ``"5 seeds"``."""
    return f"{n} seed" if n == 1 else f"{n} seeds"


def agent_stat(results: Mapping[str, Evaluation], labels: Sequence[str], metric: str,
               peer_labels: Sequence[str]) -> AgentStat:
    """The IQM of the runs ``labels`` on one case, and their probabilities of improvement over each peer.

    ``peer_labels`` are the labels of the peers in ``results``. The intervals come from the stratified
    bootstrap over seeds: with a single seed there is nothing to resample, and their ends are NaN
    ("no interval") rather than a zero-width interval that would read as certainty.
    """
    ref = results[REFERENCE]
    matrix = np.array([scores(results[label], ref, metric) for label in labels])  # (seeds, episodes)
    iqm = seed_aggregate({"agent": matrix})["agent"]
    improvement = {peer: improvement_probability(-matrix, -scores(results[peer], ref, metric)[None])
                   for peer in peer_labels}
    if len(labels) < 2:
        iqm = Interval(iqm.value, math.nan, math.nan)
        improvement = {peer: Interval(iv.value, math.nan, math.nan) for peer, iv in improvement.items()}
    return AgentStat(iqm, improvement)


def peer_interval(results: Mapping[str, Evaluation], peer: str, metric: str) -> Interval:
    """A peer's mean score over the episodes with its bootstrap interval (deterministic: no seeds)."""
    return mean_ci(scores(results[peer], results[REFERENCE], metric))


class GoalRow(NamedTuple):
    """One seed against the goals of the comparison."""

    label: str
    passed: bool
    misses: list[str]


#: The metric windows of :func:`window_means`: the whole episode, before and after the disturbance onset.
WINDOWS: Final = ("full", "pre", "post")


def window_means(evs: Mapping[str, Evaluation], labels: Sequence[str],
                 metric: str = "IAE") -> dict[str, float]:
    """Window -> the summed-over-joints ``metric`` of the runs ``labels`` (or one peer), in its unit.

    The mean over the runs of each run's mean over its non-diverged episodes, for each of
    :data:`WINDOWS` ("pre": from 0 s to the episode's onset, the initial transient included). NaN for
    a window some run has no rows of (episodes that end before the onset).
    """
    out = {}
    for window in WINDOWS:
        per_run = [list(per_episode(evs[label].rows, metric, window=window).values()) for label in labels]
        out[window] = float(np.mean([np.mean(v) for v in per_run])) if all(per_run) else math.nan
    return out


def window_text(evs: Mapping[str, Evaluation], agents: Mapping[str, Sequence[str]],
                others: Sequence[str]) -> str:
    """Where one case's summed IAE lies, before and after the onset: a table and a generated sentence.

    The sentence splits the gap between :data:`GOAL1_AGENT` and ``tdlnsmc-tuned`` (goal 1's summed IAE)
    into the two windows, when both are in ``evs``.
    """
    groups = {REFERENCE: [REFERENCE], **{p: [p] for p in others}, **agents}
    table = {name: window_means(evs, labels) for name, labels in groups.items()}
    header = ["policy", "summed IAE [rad s]", "before the onset [rad s]", "after the onset [rad s]",
              "share before"]
    body = [[name, f"{w['full']:.4f}", f"{w['pre']:.4f}", f"{w['post']:.4f}", f"{w['pre'] / w['full']:.0%}"]
            for name, w in table.items()]
    lines = [markdown_table(header, body, numeric=False), "",
             "Agents: the mean over seeds of each seed's mean over the episodes. Before the onset holds the "
             "initial transient from the start's error."]
    if GOAL1_AGENT in table and "tdlnsmc-tuned" in table:
        mine, tuned = table[GOAL1_AGENT], table["tdlnsmc-tuned"]
        pre, post = mine["pre"] - tuned["pre"], mine["post"] - tuned["post"]
        lines += ["", f"{GOAL1_AGENT} minus `tdlnsmc-tuned`: {mine['full'] - tuned['full']:+.4f} rad s of "
                      f"summed IAE, {pre:+.4f} before the onset and {post:+.4f} after it."]
    return "\n".join(lines)


def goal_rows(results: Mapping[str, Mapping[str, Evaluation]], runs: Sequence[Run]) -> list[GoalRow]:
    """Per seed: the goals of issue 11, with the margin of every miss.

    ``residual-ppo``: in each of :data:`GOAL_CASES`, IAE and IATE below TD-LnSMC's on every joint, ISE at
    most :data:`ISE_SLACK` of it, torque total variation at most :data:`TV_LIMIT` of it; and summed IAE
    and IATE below ``tdlnsmc-tuned``'s on the randomized case. ``residual-ppo-tde``: summed IAE and
    IATE below ``tdlnsmc-tde``'s on the randomized and the noisy cases, and not above it on the
    out-of-distribution cases. ``residual-ppo-tuned`` (not a goal of the issue), as every other learned
    policy, is held to the same checks against its own base, ``tdlnsmc-tuned`` (:func:`own_base`).
    Every comparison is the ratio of the means over the case's episodes
    (:func:`ffsm_lab.records.mean_ratio`), as the tuning's constraints.
    """
    out = []
    for run in runs:
        misses: list[str] = []
        if run.agent == GOAL1_AGENT:
            for name in GOAL_CASES:
                evs = results[name]
                for metric, limit in (("IAE", 1.0), ("IATE", 1.0), ("ISE", ISE_SLACK)):
                    for joint in ("q0", "q1", "q2"):
                        r = mean_ratio(evs[run.label].rows, evs[REFERENCE].rows, metric, (joint,))
                        if not (r < limit if metric != "ISE" else r <= limit):
                            misses.append(f"{name} {metric} {joint} {r:.3f}x TD-LnSMC")
                tv = mean_ratio(evs[run.label].rows, evs[REFERENCE].rows, "torque_tv")
                if tv > TV_LIMIT:
                    misses.append(f"{name} torque TV {tv:.2f}x TD-LnSMC")
            misses += _peer_misses(results["randomized"], run, "tdlnsmc-tuned", strict=True)
        elif (peer := own_base(run.agent)) is not None:
            for name in ("randomized", "noise-0.01", "noise-0.05"):
                misses += [f"{name}: {m}" for m in _peer_misses(results[name], run, peer, strict=True)]
            for name in OOD_CASES:
                misses += [f"{name}: {m}" for m in _peer_misses(results[name], run, peer, strict=False)]
        else:
            continue
        out.append(GoalRow(run.label, not misses, misses))
    return out


def _peer_misses(evs: Mapping[str, Evaluation], run: Run, peer: str, strict: bool) -> list[str]:
    if peer not in evs:
        return [f"{peer} not evaluated (not registered)"]
    misses = []
    for metric in HEADLINE:
        ratio = mean_ratio(evs[run.label].rows, evs[peer].rows, metric)
        if (ratio >= 1.0) if strict else (ratio > 1.0):
            misses.append(f"summed {metric} {ratio:.3f}x {peer}")
    return misses


def curve_data(runs: Sequence[Run]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Agent -> (agent steps, validation return per seed on those steps), from ``eval/evaluations.npz``.

    Seeds may be validated on different grids (``train.py --eval-freq``) or for different lengths: the
    common grid is the coarsest seed's, within the steps every seed covers, and each seed's mean
    validation return is interpolated linearly onto it.

    Raises:
        ValueError: naming the runs if an agent's seeds share no validated range.
    """
    out = {}
    for agent in dict.fromkeys(r.agent for r in runs):
        mine = [r for r in runs if r.agent == agent]
        curves = []
        for run in mine:
            data = np.load(run.path / "eval" / "evaluations.npz")
            curves.append((np.asarray(data["timesteps"]), np.asarray(data["results"]).mean(axis=1)))
        steps = np.array([])
        if all(len(t) for t, _ in curves):
            first, last = max(t[0] for t, _ in curves), min(t[-1] for t, _ in curves)
            coarsest = min((t for t, _ in curves), key=len)
            steps = coarsest[(coarsest >= first) & (coarsest <= last)]
        if not len(steps):
            raise ValueError(f"the validation curves of {[str(r.path) for r in mine]} share no range of "
                             "agent steps (eval/evaluations.npz)")
        out[agent] = (steps, np.array([np.interp(steps, t, v) for t, v in curves]))
    return out


def learning_curves(curves: Mapping[str, tuple[np.ndarray, np.ndarray]], path: Path) -> dict[str, Any]:
    """Plot :func:`curve_data`: the mean over seeds and a 95 % bootstrap band per agent."""
    from ffsm_lab import plots

    fig, axes = plots.new_figure(1, figsize=(8.0, 4.5))
    ax = axes[0, 0]
    info: dict[str, Any] = {}
    for k, (agent, (steps, values)) in enumerate(curves.items()):
        bands = [mean_ci(values[:, i], resamples=500) for i in range(len(steps))]
        mean = np.array([b.value for b in bands])
        lo = np.array([b.low if len(values) > 1 else b.value for b in bands])
        hi = np.array([b.high if len(values) > 1 else b.value for b in bands])
        ax.plot(steps / 1e6, mean, color=f"C{k}", label=f"{agent} ({seeds_text(len(values))})")
        ax.fill_between(steps / 1e6, lo, hi, color=f"C{k}", alpha=0.2, linewidth=0)
        info[agent] = {"steps": int(steps[-1]), "final": float(mean[-1]), "best": float(mean.max())}
    ax.axhline(0.0, color="black", linewidth=0.8, linestyle="--")
    ax.set_xlabel("agent steps [millions] (1 agent step = 10 ms)")
    ax.set_ylabel("validation return [-] (0 = the base controller)")
    ax.set_title("learning curves on 4 validation episodes: mean over seeds, 95 % bootstrap band",
                 fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=9)
    plots.save(fig, path)
    return info


def verdict_figure(stats: Mapping[str, Mapping[str, tuple[Interval, str]]], path: Path,
                   n_episodes: int) -> None:
    """IQM (agents) or mean (peers) of the randomized scores with their intervals, one panel per metric."""
    from ffsm_lab import plots

    fig, axes = plots.new_figure(1, len(HEADLINE), figsize=(10.0, 4.2), sharex=False)
    for ax, metric in zip(axes[0], HEADLINE, strict=True):
        entries = stats[metric]
        for k, (iv, kind) in enumerate(entries.values()):
            low, high = (iv.low, iv.high) if not math.isnan(iv.low) else (iv.value, iv.value)
            # a percentile interval need not hold its point estimate (the IQM of few seeds): the bar
            # then spans the interval and the estimate, never a negative length
            low, high = min(low, iv.value), max(high, iv.value)
            ax.errorbar([k], [iv.value], yerr=[[iv.value - low], [high - iv.value]], fmt="o" if kind == "peer"
                        else "s", capsize=5, color=f"C{k}")
        ax.axhline(1.0, color="black", linewidth=0.8, linestyle="--")
        ax.set_xticks(range(len(entries)), list(entries), rotation=20, fontsize=8)
        ax.set_ylabel(f"summed {metric} / TD-LnSMC's [-]")
        ax.set_yscale("log")
        ax.grid(alpha=0.3, which="both")
    fig.suptitle(f"{n_episodes} held-out randomized episodes: peers' mean (o) and agents' IQM over seeds "
                 "(s), "
                 "95 % intervals; dashed: TD-LnSMC", fontsize=10)
    plots.save(fig, path)


#: The training budget of one seed (issue 11): agent steps, and wall seconds alone on the 2-core machine.
BUDGET_STEPS: Final = 3_000_000
BUDGET_SECONDS: Final = 900.0


def budget_line(runs: Sequence[Run]) -> str:
    """How many seeds kept within :data:`BUDGET_STEPS` and :data:`BUDGET_SECONDS` (``train_time.json``)."""
    timings = [json.loads((run.path / "train_time.json").read_text()) for run in runs]
    steps = sum(t["timesteps"] <= BUDGET_STEPS for t in timings)
    seconds = sum(t["seconds"] <= BUDGET_SECONDS for t in timings)
    return (f"Budget per seed: at most {BUDGET_STEPS:,} agent steps ({steps} of {len(runs)} seeds) and "
            f"{BUDGET_SECONDS / 60:.0f} minutes alone on the 2-core machine ({seconds} of {len(runs)} seeds "
            f"within it as recorded; largest {max(t['seconds'] for t in timings):.0f} s). The wall times are "
            "as recorded, including whatever else ran on the machine (`train.py --seeds` trains "
            "`--workers` seeds at once).")


def deployment_text(runs: Sequence[Run]) -> str:
    """A sentence naming the deployment settings each agent's models are evaluated with ("" if none)."""
    settings = {}
    for run in runs:
        deployment = get_policy(_agent_policy(run)).deployment
        if deployment:
            settings[run.agent] = ", ".join(f"`{k}` {v}" for k, v in deployment.items())
    if not settings:
        return ""
    return (" Deployment settings, applied when a model is loaded over its training configuration "
            "(`agents/registry.py`): " + "; ".join(f"{agent}: {text}" for agent, text in settings.items())
            + ".")


def training_table(runs: Sequence[Run]) -> str:
    """Agent steps, wall time and throughput per seed, from each run's ``train_time.json``."""
    body = []
    for run in runs:
        timing = json.loads((run.path / "train_time.json").read_text())
        best = json.loads((run.model / "config.json").read_text()).get("num_timesteps", "?")
        body.append([run.label, f"{timing['timesteps']:,}", f"{timing['seconds']:.0f}",
                     f"{timing['steps_per_second']:,.0f}",
                     f"{best:,}" if isinstance(best, int) else str(best),
                     timing.get("note", "")])
    header = ["run", "agent steps", "wall time [s]", "agent steps/s", "best model at step", "note"]
    return markdown_table(header, body, numeric=False)


def run_report(paths: Sequence[str | Path], out_dir: str | Path, episodes: Mapping[str, int] | None = None,
               plots: bool = True, progress: bool | None = None, duration: float | None = None,
               command: str = "", backend: Backend | None = None) -> Path:
    """Evaluate every run and the peers; write ``README.md``, ``metrics.csv``, figures and ``verdict.md``.

    Args:
        paths: training run directories, or directories holding them.
        out_dir: the report directory (``reports/residual`` in the repository).
        episodes: episodes per case (default :data:`EPISODES`).
        plots: write the figures.
        progress: progress bars on stderr (``None``: if a tty).
        duration: episode length [s] (``None``: 20 s; shorter for tests).
        command: the command line shown in the README.
        backend: where the evaluations run, one (policy, case) pair per unit (default ``serial``; the
            results are the same on every backend).
    """
    runs = find_runs(paths)
    counts = {**EPISODES, **dict(episodes or {})}
    peer_list = peers()
    if peer_list[0].label != REFERENCE:
        raise AssertionError(f"the first peer must be the reference {REFERENCE!r}")
    others = [p.label for p in peer_list[1:]]
    curves = curve_data(runs) if plots else {}  # before the evaluations: a bad run fails in seconds
    results = evaluate_all(runs, counts, peer_list, progress, duration, backend)
    agents = {a: [r.label for r in runs if r.agent == a] for a in dict.fromkeys(r.agent for r in runs)}
    randomized = results["randomized"]
    verdict: dict[str, dict[str, tuple[Interval, str]]] = {m: {} for m in HEADLINE}
    for metric in HEADLINE:
        for peer in others:
            verdict[metric][peer] = (peer_interval(randomized, peer, metric), "peer")
        for agent, labels in agents.items():
            verdict[metric][agent] = (agent_stat(randomized, labels, metric, others).iqm, "agent")
    with atomic_directory(out_dir) as tmp:
        rows = [r for evs in results.values() for ev in evs.values() for r in ev.rows]
        write_metrics_csv(tmp / "metrics.csv", rows)
        figures = []
        if plots:
            (tmp / "figures").mkdir()
            curve_info = learning_curves(curves, tmp / "figures" / "learning_curves.png")
            verdict_figure(verdict, tmp / "figures" / "verdict.png", counts["randomized"])
            figures = ["figures/learning_curves.png", "figures/verdict.png"]
        else:
            curve_info = {}
        (tmp / "verdict.md").write_text(verdict_table(verdict, agents, counts["randomized"]) + "\n")
        (tmp / "README.md").write_text(_readme(results, runs, agents, others, verdict, curve_info, figures,
                                               counts, command))
    return Path(out_dir)


#: The markers of the generated verdict block in the repository's README.
VERDICT_MARKERS: Final = ("<!-- residual verdict: generated by evaluate.py --report residual -->",
                          "<!-- end of the residual verdict -->")


def splice_verdict(readme: str | Path, report_dir: str | Path) -> None:
    """Replace the text between the :data:`VERDICT_MARKERS` of ``readme`` with the report's verdict.

    The block is ``report_dir/verdict.md`` and its figure, linked relative to the README. The file is
    rewritten atomically.

    Raises:
        FileNotFoundError: if the README or the verdict is missing.
        ValueError: if the README does not hold both markers, in order.
    """
    readme, report_dir = Path(readme), Path(report_dir)
    text = readme.read_text()
    start, end = VERDICT_MARKERS
    i, j = text.find(start), text.find(end)
    if i < 0 or j < i:
        raise ValueError(f"{readme} has no verdict block: the lines {start!r} and {end!r}, in that order")
    figure = Path(os.path.relpath(report_dir / "figures" / "verdict.png", readme.parent)).as_posix()
    block = [start, (report_dir / "verdict.md").read_text().strip(), ""]
    if (report_dir / "figures" / "verdict.png").is_file():
        block += [f"![verdict]({figure})", ""]
    with atomic_file(readme) as f:
        f.write(text[:i] + "\n".join(block) + "\n" + text[j:])


def verdict_table(verdict: Mapping[str, Mapping[str, tuple[Interval, str]]],
                  agents: Mapping[str, Sequence[str]], n_episodes: int) -> str:
    """The verdict at a glance: every policy, IQM (agents) or mean (peers) with 95 % intervals."""
    body = [["tdlnsmc (the paper's TD-LnSMC)", "1", "1", "reference"]]
    for label in verdict[HEADLINE[0]]:
        kind = verdict[HEADLINE[0]][label][1]
        what = f"IQM over {seeds_text(len(agents[label]))}" if kind == "agent" else "mean over episodes"
        body.append([label, *(verdict[m][label][0].text(3) for m in HEADLINE), what])
    return (f"Summed IAE and IATE relative to TD-LnSMC on {n_episodes} held-out randomized episodes "
            "(lower is "
            "better; 95 % bootstrap intervals):\n\n"
            + markdown_table(["policy", "IAE / TD-LnSMC", "IATE / TD-LnSMC", "statistic"], body,
                             numeric=False))


def _readme(results: Mapping[str, Mapping[str, Evaluation]], runs: Sequence[Run],
            agents: Mapping[str, Sequence[str]], others: Sequence[str],
            verdict: Mapping[str, Mapping[str, tuple[Interval, str]]], curves: Mapping[str, Any],
            figures: Sequence[str], counts: Mapping[str, int], command: str) -> str:
    goals = goal_rows(results, runs)
    lines = ["# Does a learned residual earn its place?", "",
             f"Generated by `{command or 'python evaluate.py --report residual'}` "
             "(`ffsm_lab/residual_report.py`; do not edit by hand). Scores are summed-over-joints metrics "
             "of one episode divided by TD-LnSMC's on the same episode (true integrals of the true error; "
             "lower is better). Agents: each seed's model selected on 4 validation episodes (seeds from "
             "700000); every evaluation seed is disjoint from training (from 0), tuning (from 500000) and "
             "validation." + deployment_text(runs), "", "## The verdict", "",
             verdict_table(verdict, agents, counts["randomized"]), ""]
    lines += [f"![{Path(f).stem}]({f})" for f in figures if f.endswith("verdict.png")] + [""]
    lines += ["## Goals, seed by seed (generated)", ""]
    for agent in agents:
        mine = [g for g in goals if g.label.startswith(agent + " ")]
        if not mine:
            continue
        passed = sum(g.passed for g in mine)
        what = f" ({text})" if (text := goal_text(agent)) else ""
        lines.append(f"- **{agent}**{what}: {passed} of {len(mine)} seeds meet every goal.")
        lines += [f"  - {g.label}: " + ("meets every goal" if g.passed else "misses " + "; ".join(g.misses))
                  for g in mine]
    if "randomized" in results and not math.isnan(window_means(results["randomized"], [REFERENCE])["post"]):
        lines += ["", f"## Where the error lies: the randomized case ({counts['randomized']} episodes)", "",
                  window_text(results["randomized"], agents, others)]
    lines += ["", "## Statistics per case", ""]
    for name, evs in results.items():
        lines += [f"### {case(name).label} ({counts[name]} episode(s))", ""]
        header = ["policy", *(f"{m} (IQM or mean) [95 % CI]" for m in CASE_METRICS),
                  *(f"P(IATE better than {p})" for p in [REFERENCE, *others])]
        body = []
        for peer in others:
            body.append([peer, *(peer_interval(evs, peer, m).text(3) for m in CASE_METRICS),
                         *("-" for _ in range(len(others) + 1))])
        for agent, labels in agents.items():
            stats = {m: agent_stat(evs, labels, m, [REFERENCE, *others]) for m in CASE_METRICS}
            body.append([f"{agent} ({seeds_text(len(labels))})", *(stats[m].iqm.text(3) for m in stats),
                         *(stats["IATE"].improvement[p].text(2) for p in [REFERENCE, *others])])
        lines += [markdown_table(header, body, numeric=False), "",
                  "P(better than ...): rliable's probability that a seed's IATE score is lower than the "
                  "peer's, over the episodes, with its 95 % interval.", ""]
    lines += ["## Training", "", training_table(runs), "", budget_line(runs), ""]
    lines += [f"![{Path(f).stem}]({f})" for f in figures if f.endswith("learning_curves.png")] + [""]
    for agent, info in curves.items():
        lines.append(f"- {agent}: validation return {info['final']:.0f} at {info['steps']:,} steps "
                     "(best mean "
                     f"{info['best']:.0f}; 0 = the base controller alone).")
    lines += ["", "## Files", "", "- `metrics.csv`: every metric row of every evaluation above.",
              "- `verdict.md`: the verdict table (also in the repository's README).",
              "- `figures/`: the figures above.", ""]
    return "\n".join(lines)
