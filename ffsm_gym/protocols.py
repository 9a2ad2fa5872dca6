"""The one interface of everything that acts on ``FFSMTrack-v0``: Stable-Baselines3's predictor protocol.

Sliding-mode controllers (:mod:`baselines`) and learned policies (:mod:`agents`) both implement it, so
one evaluation loop serves them all.
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Predictor(Protocol):
    """SB3's ``PolicyPredictor``, batch-first.

    ``predict`` maps observations ``(B, 5 n + 1)`` (or one ``(5 n + 1,)``) to normalized torques
    ``tau / tau_max`` ``(B, n)`` (or ``(n,)``); ``episode_start`` (bool ``(B,)``) flags the elements
    whose episode starts at this observation, so a predictor with memory clears theirs first. Each
    call is one control sample of the env's ``dt``. Predictors with memory also have ``reset()``,
    which forgets every element's.
    """

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """Return ``(actions, state)`` for ``observation``."""
        ...
