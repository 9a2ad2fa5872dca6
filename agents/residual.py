r"""A learned residual torque on top of TD-LnSMC: the agent's observation, reward and time stepping.

TD-LnSMC (:class:`baselines.TDLnSMC`) runs at every 1 ms physics step; the agent acts every
``period`` steps (default 10, i.e. 10 ms). Its action ``a`` in ``[-1, 1]^n`` becomes the residual
torque ``residual_limit * a``, held over the period and added to TD-LnSMC's torque; the plant
saturates the sum once (the controllers do not clip).

Everything here works on a batch ``B`` so that the single-env wrapper
(:class:`ResidualTrackEnv`), the batched training env (:mod:`agents.vec_env`) and the 1 ms evaluation
policy (:class:`ResidualPolicy`) share one implementation.

Agent observation (float32, ``7 n + 2 (n - 1)`` = 25 for the 2-link chain):

=========================  =====================================================  ====================
field                      meaning                                                scale
=========================  =====================================================  ====================
``e``                      measured tracking error ``q - qr``                     ``error_scale`` rad
``edot``                   measured rate error ``qdot - qr_dot``                  ``rate_scale`` rad/s
``S``                      TD-LnSMC's sliding variable                            ``surface_scale``
``tau_base``               TD-LnSMC's torque about to be applied                  torque limit
``a_prev``                 the agent's previous action                            1
``e_prev``                 ``e`` at the previous agent step (a trend)             ``error_scale`` rad
``qr_ddot``                reference acceleration                                 1 rad/s^2
``cos q_j, sin q_j``       joint angles ``j >= 1`` (the mass matrix depends on    1
                           them)
=========================  =====================================================  ====================

Reward of one agent step (``K = period`` physics steps; each term <= 0):

.. math::

    r = -\frac{1}{K} \sum_{k=1}^{K} \sum_j \Big( w_{sq} \frac{e_{k,j}^2}{s_{sq,j}^2}
                                          + w_{abs} \frac{|e_{k,j}|}{s_{abs,j}} \Big) - w_{res} |a|^2,

with per-joint scales ``s_sq = sq_scale`` ((0.014, 0.1, 0.1) rad) and ``s_abs = abs_scale``
((0.001, 0.01, 0.01) rad; the base attitude's errors are smaller: weighted more), so that the
initial transient (errors near 1 rad that the residual can hardly change) does not drown the
steady-state error the IAE and IATE measure; the true (noise-free) error after each physics step
(true ``q`` of ``info`` against the observation's reference, exact up to its float32 rounding). The
first term
summed over an episode is ``w_sq`` times a weighted sum of the joints' ISE divided by ``K dt``; the
second the IAE likewise: the reward is the tracking metrics' integrand plus a small
residual-effort term.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Final

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from baselines.controllers import TDLnSMC
from baselines.gains import DEFAULT_PRESET
from ffsm_gym.dynamics import jit
from ffsm_gym.env import FFSMTrackEnv
from ffsm_gym.params import as_vector, check_nonnegative, check_positive
from ffsm_gym.task import split_observation

#: Reward term names in ``info``.
REWARD_TERMS: Final = ("reward_tracking_sq", "reward_tracking_abs", "reward_residual")


@dataclass(frozen=True)
class ResidualConfig:
    """Settings of the residual agent's interface to the plant (not of PPO)."""

    period: int = 10  #: [physics steps] the agent acts every ``period * dt`` (10 ms at 1 ms)
    residual_limit: float = 50.0  #: [N m] residual torque at action +/-1, every joint
    gains_preset: str = DEFAULT_PRESET  #: TD-LnSMC gains underneath ("paper-high", "paper-low")
    error_scale: float = 0.02  #: [rad] scale of angle errors in the observation
    rate_scale: float = 0.2  #: [rad/s] scale of rate errors in the observation
    surface_scale: float = 0.2  #: [rad/s] scale of the sliding variable in the observation
    #: [rad] per-joint error scales of the squared-error reward term (a float: every joint)
    sq_scale: float | tuple[float, ...] = (0.014, 0.1, 0.1)
    #: [rad] per-joint error scales of the absolute-error reward term. The base attitude's is 10x
    #: smaller: its errors are smaller (TD-LnSMC: mean |e0| about 2 mrad against 6-10 mrad on the
    #: joints). Tried on seed 0, 1.5 M steps: 5x left the IATE of q0 5 % above TD-LnSMC's; 14x
    #: barely learned (the q0 term drowned the joints'); 10x beat TD-LnSMC on every joint.
    abs_scale: float | tuple[float, ...] = (0.001, 0.01, 0.01)
    w_sq: float = 1.0  #: [-] weight of the squared-error term
    w_abs: float = 1.0  #: [-] weight of the absolute-error term
    w_residual: float = 0.01  #: [-] weight of the residual effort ``|a|^2``

    def __post_init__(self) -> None:
        if isinstance(self.period, bool) or not isinstance(self.period, int | np.integer) or self.period < 1:
            raise ValueError(f"period must be a positive whole number of physics steps, got {self.period!r}")
        for name in ("residual_limit", "error_scale", "rate_scale", "surface_scale"):
            object.__setattr__(self, name, check_positive(name, getattr(self, name)))
        for name in ("sq_scale", "abs_scale"):
            value = getattr(self, name)
            if isinstance(value, list | tuple):
                value = tuple(check_positive(f"{name}[{i}]", v) for i, v in enumerate(value))
            else:
                value = check_positive(name, value)
            object.__setattr__(self, name, value)
        for name in ("w_sq", "w_abs", "w_residual"):
            object.__setattr__(self, name, check_nonnegative(name, getattr(self, name)))

    @classmethod
    def from_seconds(cls, agent_dt: float, dt: float, **kwargs: Any) -> ResidualConfig:
        """Build the config for an agent period of ``agent_dt`` seconds on a ``dt`` physics step.

        Raises:
            ValueError: if ``agent_dt`` is not a whole number of physics steps.
        """
        agent_dt, dt = check_positive("agent_dt", agent_dt), check_positive("dt", dt)
        period = round(agent_dt / dt)
        if period < 1 or abs(period * dt - agent_dt) > 1e-9 * agent_dt:
            raise ValueError(f"agent_dt={agent_dt} s must be a whole number of physics steps of dt={dt} s")
        return cls(period=period, **kwargs)


def observation_size(n: int) -> int:
    """Length of the agent observation for ``n`` coordinates."""
    return 7 * n + 2 * (n - 1)


@dataclass
class _Memory:
    """Per-batch-element state of the residual loop."""

    base: np.ndarray  #: TD-LnSMC action about to be applied, normalized ``(B, n)``
    residual: np.ndarray  #: the agent's action held over the current period ``(B, n)``
    previous_error: np.ndarray  #: ``e`` at the previous agent step ``(B, n)``


class ResidualCore:
    """The residual loop for a batch of ``B`` plants: TD-LnSMC underneath, the agent every period.

    Args:
        controller: TD-LnSMC for the plants (its memory is per batch element).
        config: the interface settings.
        torque_limit: the plant's saturation [N m], ``(n,)``.
    """

    def __init__(self, controller: TDLnSMC, config: ResidualConfig, torque_limit: np.ndarray) -> None:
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
        """Compute TD-LnSMC's torque for the physics step starting at ``obs`` ``(B, 16)``.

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

    def period(self, step: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]],
               obs: np.ndarray, action: np.ndarray) -> PeriodResult:
        """Run one agent period: ``period`` physics steps of TD-LnSMC plus the held residual.

        Args:
            step: advances every plant one physics step with a normalized torque ``(B, n)`` and
                returns ``(obs, terminated, truncated, info)`` as batch arrays (``info["q"]`` true
                angles ``(B, n)``, ``info["tau"]`` applied torque).
            obs: physical observations at the start ``(B, 16)``.
            action: the agent's actions ``(B, n)`` in ``[-1, 1]`` (clipped here).

        Returns:
            A :class:`PeriodResult`. Elements that end mid-period stop accumulating; their
            ``obs`` is the last one of their episode. The caller resets them and calls :meth:`begin`.
        """
        cfg, mem, n = self.config, self.memory, self.n
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(-1, n), -1.0, 1.0)
        residual = a * self.residual_scale
        b = a.shape[0]
        sq, ab = np.zeros(b), np.zeros(b)
        finished = np.zeros(b, dtype=bool)
        terminated = np.zeros(b, dtype=bool)
        truncated = np.zeros(b, dtype=bool)
        start = split_observation(obs, n)
        mem.previous_error = start.q - start.qr
        last_obs, base = obs.copy(), mem.base
        for k in range(cfg.period):
            if k > 0:
                base = self.controller.predict(last_obs)[0]
            new_obs, term, trunc, info = step(base + residual)
            # the true error against the reference, accumulated while each episode lasts
            _accumulate(info["q"], new_obs, finished, self._inv_sq, self._inv_abs, sq, ab, last_obs)
            ended = (term | trunc) & ~finished
            if ended.any():
                terminated |= term & ended
                truncated |= trunc & ended & ~term
                finished |= ended
                if finished.all():
                    break
        base_tau = np.asarray(base, dtype=np.float64) * self.torque_limit
        mem.residual = a
        terms = {REWARD_TERMS[0]: -cfg.w_sq * sq / cfg.period, REWARD_TERMS[1]: -cfg.w_abs * ab / cfg.period,
                 REWARD_TERMS[2]: -cfg.w_residual * (a * a).sum(axis=1)}
        reward = terms[REWARD_TERMS[0]] + terms[REWARD_TERMS[1]] + terms[REWARD_TERMS[2]]
        return PeriodResult(last_obs, reward, terminated, truncated, terms, base_tau,
                            residual * self.torque_limit)


@jit
def _accumulate(q, obs, finished, inv_sq, inv_abs, sq, ab, last_obs):
    """For unfinished rows: add the weighted ``e^2`` and ``|e|`` (``e = q - qr``) and copy ``obs``."""
    n = q.shape[1]
    for i in range(q.shape[0]):
        if finished[i]:
            continue
        for j in range(n):
            e = q[i, j] - obs[i, 2 * n + j]
            sq[i] += e * e * inv_sq[j]
            ab[i] += abs(e) * inv_abs[j]
        for j in range(obs.shape[1]):
            last_obs[i, j] = obs[i, j]


@dataclass
class PeriodResult:
    """Outcome of :meth:`ResidualCore.period` for ``B`` elements."""

    obs: np.ndarray  #: physical observations at the end (or at each element's episode end)
    reward: np.ndarray  #: agent rewards ``(B,)``
    terminated: np.ndarray  #: diverged during the period ``(B,)``
    truncated: np.ndarray  #: reached the time limit during the period ``(B,)``
    terms: dict[str, np.ndarray]  #: the reward terms ``(B,)`` each
    base_torque: np.ndarray  #: TD-LnSMC's last torque command [N m] ``(B, n)``
    residual_torque: np.ndarray  #: the residual torque held over the period [N m] ``(B, n)``


class ResidualTrackEnv(gym.Wrapper):
    """``FFSMTrack-v0`` seen by a residual agent: TD-LnSMC inside, one agent step per ``period``.

    Action ``Box(-1, 1, (n,))``: the residual torque ``residual_limit * a`` [N m], held for
    ``period`` physics steps and added to TD-LnSMC's. Observation and reward: see the module
    docstring. ``info`` carries the last physics step's info plus ``tau_base`` and ``tau_residual``
    (N m) and the reward terms. An episode is ``duration / (period dt)`` agent steps.

    Args:
        env: an ``FFSMTrack-v0`` env (``gymnasium.make`` or the class).
        config: the interface settings (period, residual bound, scales, reward weights).

    Raises:
        ValueError: if ``env`` is not an FFSMTrack env.
    """

    def __init__(self, env: gym.Env, config: ResidualConfig | None = None) -> None:
        super().__init__(env)
        base = env.unwrapped
        if not isinstance(base, FFSMTrackEnv):
            raise ValueError(f"env must be an FFSMTrack-v0 env, got {type(base).__name__}")
        self.config = ResidualConfig() if config is None else config
        controller = TDLnSMC.from_env(env, self.config.gains_preset)
        self.core = ResidualCore(controller, self.config, base.torque_limit)
        n = base.chain.n_dof
        self.action_space = spaces.Box(-1.0, 1.0, (n,), np.float32)
        self.observation_space = spaces.Box(-np.inf, np.inf, (observation_size(n),), np.float32)
        self._obs = np.zeros((1, base.observation_space.shape[0]), np.float32)

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset the plant and TD-LnSMC; return the first agent observation."""
        obs, info = self.env.reset(seed=seed, options=options)
        self._obs = obs[None]
        self.core.begin(self._obs, np.ones(1, dtype=bool))
        return self.core.observe(self._obs)[0], info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply the residual ``action`` for one agent period."""
        last_info: dict[str, Any] = {}

        def physics(total: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
            obs, _, term, trunc, info = self.env.step(total[0])
            last_info.update(info)
            return obs[None], np.array([term]), np.array([trunc]), {"q": info["q"][None]}

        a = np.asarray(action, dtype=np.float64)
        if a.shape != self.action_space.shape or not np.isfinite(a).all():
            raise ValueError(f"action must be finite with shape {self.action_space.shape}, got {a!r}")
        r = self.core.period(physics, self._obs, a[None])
        self._obs = r.obs
        terminated, truncated = bool(r.terminated[0]), bool(r.truncated[0])
        if not (terminated or truncated):
            self.core.begin(r.obs, np.zeros(1, dtype=bool))
        agent_obs = self.core.observe(r.obs)[0]
        info = {**last_info, "tau_base": r.base_torque[0], "tau_residual": r.residual_torque[0],
                **{k: float(v[0]) for k, v in r.terms.items()}}
        return agent_obs, float(r.reward[0]), terminated, truncated, info
