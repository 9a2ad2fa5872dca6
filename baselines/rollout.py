"""Run one episode of a predictor on an env and record what the metrics need."""

from __future__ import annotations

from typing import Any, NamedTuple, Protocol

import numpy as np


class Predictor(Protocol):
    """Anything with Stable-Baselines3's ``predict`` (the controllers of this package, SB3 models)."""

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """Return ``(action, state)`` for ``observation``."""
        ...


class Episode(NamedTuple):
    """One recorded episode (``N`` steps), in the layout of :mod:`ffsm_gym.metrics`."""

    t: np.ndarray  #: sample times [s], ``(N + 1,)``
    q: np.ndarray  #: true angles [rad], ``(N + 1, n)``
    qr: np.ndarray  #: reference angles [rad], ``(N + 1, n)``
    error: np.ndarray  #: true tracking error ``q - qr`` [rad], ``(N + 1, n)``
    torque: np.ndarray  #: applied (saturated) torque [N m], ``(N, n)``
    saturated: np.ndarray  #: whether each torque was clipped, bool ``(N, n)``
    diverged: bool  #: the episode ended by divergence


def rollout(predictor: Predictor, env: Any, seed: int | None = None) -> Episode:
    """Run ``predictor`` on ``env`` from ``env.reset(seed=seed)`` until the episode ends.

    The error is the *true* one, ``info["q"] - qr`` with ``qr`` the reference at the same time
    (``env.unwrapped.reference()``), not the measured one the controller sees.
    """
    base = env.unwrapped
    obs, info = env.reset(seed=seed)
    t, q, qr, tau, sat = [0.0], [info["q"].copy()], [base.reference()[0].copy()], [], []
    state, start = None, np.ones(1, dtype=bool)
    done, diverged = False, False
    while not done:
        action, state = predictor.predict(obs, state=state, episode_start=start, deterministic=True)
        start = np.zeros(1, dtype=bool)
        obs, _, terminated, truncated, info = env.step(action)
        t.append(info["t"])
        q.append(info["q"].copy())
        qr.append(base.reference()[0].copy())
        tau.append(info["tau"].copy())
        sat.append(info["saturated"].copy())
        diverged = bool(info["diverged"])
        done = terminated or truncated
    q_arr, qr_arr = np.array(q), np.array(qr)
    return Episode(np.array(t), q_arr, qr_arr, q_arr - qr_arr, np.array(tau), np.array(sat), diverged)
