"""``FFSMTrack-v0`` seen by a residual agent, as a Gymnasium wrapper (one agent step per period)."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from agents.core import ResidualCore, base_controller
from agents.interface import ResidualConfig, observation_size
from ffsm_gym.env import FFSMTrackEnv


class ResidualTrackEnv(gym.Wrapper):
    """``FFSMTrack-v0`` seen by a residual agent: the base controller inside, one agent step per ``period``.

    Action ``Box(-1, 1, (n,))``: the residual torque ``residual_limit * a`` [N m], held for
    ``period`` physics steps and added to the base controller's. Observation and reward: see
    :mod:`agents.interface`. ``info`` carries the last physics step's info plus ``tau_base`` and
    ``tau_residual`` (N m) and the reward terms. An episode is ``duration / (period dt)`` agent steps.

    Args:
        env: an ``FFSMTrack-v0`` env (``gymnasium.make`` or the class).
        config: the interface settings (period, residual bound, base controller, scales, weights).

    Raises:
        ValueError: if ``env`` is not an FFSMTrack env, or for an action that is not finite or has
            the wrong shape.
    """

    def __init__(self, env: gym.Env, config: ResidualConfig | None = None) -> None:
        super().__init__(env)
        base = env.unwrapped
        if not isinstance(base, FFSMTrackEnv):
            raise ValueError(f"env must be an FFSMTrack-v0 env, got {type(base).__name__}")
        self.config = ResidualConfig() if config is None else config
        self.core = ResidualCore(base_controller(self.config, env), self.config, base.torque_limit)
        n = base.chain.n_dof
        self.action_space = spaces.Box(-1.0, 1.0, (n,), np.float32)
        self.observation_space = spaces.Box(-np.inf, np.inf, (observation_size(n),), np.float32)
        self._obs = np.zeros((1, base.observation_space.shape[0]), np.float32)

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset the plant and the base controller; return the first agent observation."""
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
