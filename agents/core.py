"""The residual loop: the base controller every physics step, the agent's held residual every period.

One implementation for a batch of ``B`` plants, shared by the Gymnasium wrapper
(:class:`agents.env.ResidualTrackEnv`), the batched training env (:mod:`agents.vec_env`) and the
1 ms evaluation policy (:class:`agents.policy.ResidualPolicy`). The observation and reward are
specified in :mod:`agents.interface`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Final

import numpy as np

from agents.interface import ResidualConfig
from baselines.controllers import SlidingModeController
from baselines.registry import make_controller
from ffsm_gym.checks import as_vector
from ffsm_gym.dynamics import jit
from ffsm_gym.task import split_observation

#: Reward term names in ``info`` and :attr:`PeriodResult.terms`.
REWARD_TERMS: Final = ("reward_tracking_sq", "reward_tracking_abs", "reward_residual")

#: ``step(total_action)`` of the plants: returns ``(obs, terminated, truncated, info)`` batch arrays,
#: ``info["q"]`` the true angles ``(B, n)``.
PhysicsStep = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]]


def base_controller(config: ResidualConfig, env: Any) -> SlidingModeController[Any]:
    """The controller under the residual: ``config.base`` with ``config.gains_preset`` for ``env``."""
    return make_controller(config.base, env, config.gains_preset)


@dataclass
class _Memory:
    """Per-batch-element state of the residual loop."""

    base: np.ndarray  #: the base controller's action about to be applied, normalized ``(B, n)``
    residual: np.ndarray  #: the agent's action held over the current period ``(B, n)``
    previous_error: np.ndarray  #: ``e`` at the previous agent step ``(B, n)``


@dataclass
class PeriodResult:
    """Outcome of :meth:`ResidualCore.period` for ``B`` elements."""

    obs: np.ndarray  #: physical observations at the end (or at each element's episode end)
    reward: np.ndarray  #: agent rewards ``(B,)``
    terminated: np.ndarray  #: diverged during the period ``(B,)``
    truncated: np.ndarray  #: reached the time limit during the period ``(B,)``
    terms: dict[str, np.ndarray]  #: the reward terms ``(B,)`` each
    base_torque: np.ndarray  #: the base controller's last torque command [N m] ``(B, n)``
    residual_torque: np.ndarray  #: the residual torque held over the period [N m] ``(B, n)``


class ResidualCore:
    """The residual loop for a batch of ``B`` plants.

    Args:
        controller: the base controller (its memory is per batch element; it must expose
            ``last_surface``, the sliding variable of its last ``predict``).
        config: the interface settings.
        torque_limit: the plant's saturation [N m], ``(n,)``.
    """

    def __init__(self, controller: SlidingModeController[Any], config: ResidualConfig,
                 torque_limit: np.ndarray) -> None:
        self.controller = controller
        self.config = config
        self.n = controller.n_dof
        self.torque_limit = np.asarray(torque_limit, dtype=np.float64)
        #: normalized torque per unit of agent action, ``residual_limit / torque_limit`` ``(n,)``
        self.residual_scale = config.residual_limit / self.torque_limit
        self._inv_sq = 1.0 / np.array(as_vector("sq_scale", config.sq_scale, self.n)) ** 2
        self._inv_abs = 1.0 / np.array(as_vector("abs_scale", config.abs_scale, self.n))
        self.memory: _Memory | None = None

    def begin(self, obs: np.ndarray, start: np.ndarray) -> None:
        """Compute the base controller's torque for the physics step starting at ``obs`` ``(B, 16)``.

        ``start`` (bool ``(B,)``) flags elements whose episode starts at ``obs``: their controller
        memory, previous action and previous error are cleared.
        """
        b = obs.shape[0]
        if self.memory is None or self.memory.base.shape[0] != b:
            self.controller.reset()
            zeros = np.zeros((b, self.n))
            self.memory = _Memory(zeros.copy(), zeros.copy(), zeros.copy())
            start = np.ones(b, dtype=bool)
        o = split_observation(obs, self.n)
        self.memory.residual[start] = 0.0
        self.memory.previous_error[start] = (o.q - o.qr)[start]
        self.memory.base = self.controller.predict(obs, episode_start=start)[0]

    def observe(self, obs: np.ndarray) -> np.ndarray:
        """Agent observations ``(B, D)`` at the physical observations ``obs`` (after :meth:`begin`)."""
        cfg, mem = self.config, self.memory
        o = split_observation(obs, self.n)
        e = o.q - o.qr
        surface = self.controller.last_surface
        parts = [e / cfg.error_scale, (o.qdot - o.qr_dot) / cfg.rate_scale, surface / cfg.surface_scale,
                 mem.base, mem.residual, mem.previous_error / cfg.error_scale, o.qr_ddot,
                 np.cos(o.q[:, 1:]), np.sin(o.q[:, 1:])]
        return np.concatenate(parts, axis=1).astype(np.float32)

    def decide(self, obs: np.ndarray, action: np.ndarray, mask: np.ndarray | None = None) -> None:
        """Hold the agent's new ``action`` ``(B, n)`` (clipped to ``[-1, 1]``) from ``obs`` on.

        Only the elements flagged in ``mask`` (bool ``(B,)``; ``None``: all) take the new action.
        """
        mem = self.memory
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(-1, self.n), -1.0, 1.0)
        o = split_observation(obs, self.n)
        if mask is None:
            mem.residual, mem.previous_error = a, o.q - o.qr
        else:
            mem.residual[mask] = a[mask]
            mem.previous_error[mask] = (o.q - o.qr)[mask]

    def command(self) -> np.ndarray:
        """The normalized torque of the current physics step: base plus held residual, float64 ``(B, n)``."""
        return self.memory.base + self.memory.residual * self.residual_scale

    def period(self, step: PhysicsStep, obs: np.ndarray, action: np.ndarray) -> PeriodResult:
        """Run one agent period: ``period`` physics steps of the base controller plus the held residual.

        Args:
            step: advances every plant one physics step (:data:`PhysicsStep`).
            obs: physical observations at the start ``(B, 16)`` (after :meth:`begin`).
            action: the agent's actions ``(B, n)`` in ``[-1, 1]`` (clipped here).

        Returns:
            A :class:`PeriodResult`. Elements that end mid-period stop accumulating; their
            ``obs`` is the last one of their episode. The caller resets them and calls :meth:`begin`.
        """
        cfg, n = self.config, self.n
        self.decide(obs, action)
        a = self.memory.residual
        b = a.shape[0]
        sq, ab = np.zeros(b), np.zeros(b)
        finished = np.zeros(b, dtype=bool)
        terminated = np.zeros(b, dtype=bool)
        truncated = np.zeros(b, dtype=bool)
        last_obs = obs.copy()
        for k in range(cfg.period):
            if k > 0:
                self.memory.base = self.controller.predict(last_obs)[0]
            new_obs, term, trunc, info = step(self.command())
            # the true error against the reference, accumulated while each episode lasts
            qr = split_observation(new_obs, n).qr
            _accumulate(info["q"], qr, new_obs, finished, self._inv_sq, self._inv_abs, sq, ab, last_obs)
            ended = (term | trunc) & ~finished
            if ended.any():
                terminated |= term & ended
                truncated |= trunc & ended & ~term
                finished |= ended
                if finished.all():
                    break
        base_tau = np.asarray(self.memory.base, dtype=np.float64) * self.torque_limit
        terms = {REWARD_TERMS[0]: -cfg.w_sq * sq / cfg.period, REWARD_TERMS[1]: -cfg.w_abs * ab / cfg.period,
                 REWARD_TERMS[2]: -cfg.w_residual * (a * a).sum(axis=1)}
        reward = terms[REWARD_TERMS[0]] + terms[REWARD_TERMS[1]] + terms[REWARD_TERMS[2]]
        return PeriodResult(last_obs, reward, terminated, truncated, terms, base_tau,
                            a * self.residual_scale * self.torque_limit)


@jit
def _accumulate(q, qr, obs, finished, inv_sq, inv_abs, sq, ab, last_obs):
    """For unfinished rows: add the weighted ``e^2`` and ``|e|`` (``e = q - qr``) and copy ``obs``."""
    n = q.shape[1]
    for i in range(q.shape[0]):
        if finished[i]:
            continue
        for j in range(n):
            e = q[i, j] - qr[i, j]
            sq[i] += e * e * inv_sq[j]
            ab[i] += abs(e) * inv_abs[j]
        for j in range(obs.shape[1]):
            last_obs[i, j] = obs[i, j]
