"""Statistics for the reports: bootstrap intervals over episodes, and rliable's aggregates over seeds.

Over **episodes** of one policy (:func:`mean_ci`): the mean with a percentile bootstrap interval
(resampling the episodes, ``resamples`` times, seeded). Over **training seeds** of a learned policy
(:func:`seed_aggregate`, :func:`improvement_probability`): the interquartile mean (IQM) with stratified
bootstrap intervals and the probability of improvement, from rliable (Agarwal et al., *Deep RL at the
Edge of the Statistical Precipice*, NeurIPS 2021), the ``stats`` extra.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Final, NamedTuple

import numpy as np

#: Confidence level of every interval.
CONFIDENCE: Final = 0.95
#: Bootstrap resamples of every interval.
RESAMPLES: Final = 2000


class Interval(NamedTuple):
    """An estimate with its confidence interval."""

    value: float
    low: float
    high: float

    def text(self, digits: int = 3) -> str:
        """E.g. ``0.512 [0.48, 0.55]``."""
        return f"{self.value:.{digits}g} [{self.low:.{digits}g}, {self.high:.{digits}g}]"


def mean_ci(values: Sequence[float], confidence: float = CONFIDENCE, resamples: int = RESAMPLES,
            seed: int = 0) -> Interval:
    """The mean of ``values`` with a percentile bootstrap interval (NaN interval for fewer than 2)."""
    x = np.asarray(values, dtype=float)
    if x.size == 0:
        return Interval(np.nan, np.nan, np.nan)
    if x.size == 1:
        return Interval(float(x[0]), np.nan, np.nan)
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, x.size, (resamples, x.size))].mean(axis=1)
    lo, hi = np.quantile(means, [(1 - confidence) / 2, (1 + confidence) / 2])
    return Interval(float(x.mean()), float(lo), float(hi))


def _rliable() -> tuple[object, object]:
    try:
        from rliable import library, metrics
    except ImportError as exc:
        raise ImportError("statistics across seeds need rliable: pip install 'ffsm-gym[stats]'") from exc
    return library, metrics


def seed_aggregate(scores: Mapping[str, np.ndarray], confidence: float = CONFIDENCE,
                   resamples: int = RESAMPLES, seed: int = 0) -> dict[str, Interval]:
    """The IQM over seeds of each policy's scores, with stratified bootstrap intervals (rliable).

    Args:
        scores: policy -> array ``(seeds, tasks)``: one score per training seed and task (a task is an
            evaluation case, or one episode); lower or higher is better, as the caller reads them.
        confidence: the intervals' level.
        resamples: bootstrap resamples.
        seed: seed of the bootstrap.
    """
    library, metrics = _rliable()
    np.random.seed(seed)  # rliable draws from numpy's global generator
    point, intervals = library.get_interval_estimates(  # type: ignore[attr-defined]
        {k: np.asarray(v, dtype=float) for k, v in scores.items()},
        lambda x: np.array([metrics.aggregate_iqm(x)]),  # type: ignore[attr-defined]
        reps=resamples, confidence_interval_size=confidence)
    return {k: Interval(float(point[k][0]), float(intervals[k][0, 0]), float(intervals[k][1, 0]))
            for k in scores}


def improvement_probability(better: np.ndarray, worse: np.ndarray, confidence: float = CONFIDENCE,
                            resamples: int = RESAMPLES, seed: int = 0) -> Interval:
    """P(a seed of ``better`` scores higher than a seed of ``worse``) with its interval (rliable).

    Both arrays are ``(seeds, tasks)`` with higher = better (negate errors before calling).
    """
    library, metrics = _rliable()
    np.random.seed(seed)
    point, intervals = library.get_interval_estimates(  # type: ignore[attr-defined]
        {"pair": [np.asarray(better, dtype=float), np.asarray(worse, dtype=float)]},
        metrics.probability_of_improvement,  # type: ignore[attr-defined]
        reps=resamples, confidence_interval_size=confidence)
    return Interval(float(point["pair"]), float(intervals["pair"][0]), float(intervals["pair"][1]))
