"""The residual agent's training env for Stable-Baselines3: ``N`` plants stepped as one batch.

:class:`ResidualVecEnv` is an SB3 ``VecEnv`` over :class:`ffsm_gym.vector.FFSMTrackVectorEnv` with
the loop of :class:`agents.core.ResidualCore`: one SB3 step is one agent period for every plant.
A plant whose episode ends during a period is reset at the end of that period (SB3's same-step
autoreset), with ``infos[i]["terminal_observation"]`` and ``infos[i]["TimeLimit.truncated"]``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn

from agents.core import ResidualCore, base_controller
from agents.interface import ResidualConfig, observation_size
from ffsm_gym.vector import FFSMTrackVectorEnv


class ResidualVecEnv(VecEnv):
    """``num_envs`` residual-agent envs on the batched simulator.

    Args:
        num_envs: number of plants.
        config: the residual interface settings.
        **env_kwargs: keywords of :class:`ffsm_gym.env.FFSMTrackEnv` (e.g. ``randomization``).
    """

    def __init__(self, num_envs: int, config: ResidualConfig | None = None, **env_kwargs: Any) -> None:
        self.config = ResidualConfig() if config is None else config
        self.physics = FFSMTrackVectorEnv(num_envs, **env_kwargs)
        tpl = self.physics.template
        self.core = ResidualCore(base_controller(self.config, tpl), self.config, tpl.torque_limit)
        n = tpl.chain.n_dof
        obs_space = spaces.Box(-np.inf, np.inf, (observation_size(n),), np.float32)
        super().__init__(num_envs, obs_space, spaces.Box(-1.0, 1.0, (n,), np.float32))
        self._obs = np.zeros((num_envs, tpl.observation_space.shape[0]), np.float32)
        self._actions = np.zeros((num_envs, n), np.float32)

    # ------------------------------------------------------------------------------------------
    def reset(self) -> np.ndarray:
        """Reset every plant (seeds from :meth:`seed`, consumed once); return agent observations."""
        seeds = self._seeds
        seed = None if seeds[0] is None else [int(s) if s is not None else None for s in seeds]
        self._obs, _ = self.physics.reset(seed=seed)
        self._reset_seeds()
        self.core.begin(self._obs, np.ones(self.num_envs, dtype=bool))
        return self.core.observe(self._obs)

    def step_async(self, actions: np.ndarray) -> None:
        """Store the agents' actions ``(N, n)``."""
        self._actions = np.asarray(actions)

    def _physics_step(self, total: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        obs, _, terminated, truncated, info = self.physics.step(total)
        return obs, terminated, truncated, info

    def step_wait(self) -> VecEnvStepReturn:
        """Run one agent period on every plant; reset those whose episode ended."""
        r = self.core.period(self._physics_step, self._obs, self._actions)
        done = r.terminated | r.truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if done.any():
            terminal = self.core.observe(r.obs)
            for i in np.flatnonzero(done):
                infos[i]["terminal_observation"] = terminal[i]
                infos[i]["TimeLimit.truncated"] = bool(r.truncated[i] and not r.terminated[i])
                infos[i]["diverged"] = bool(r.terminated[i])
            obs, _ = self.physics.reset(options={"reset_mask": done})
        else:
            obs = r.obs
        self._obs = obs
        self.core.begin(obs, done)
        return self.core.observe(obs), r.reward.astype(np.float32), done, infos

    def close(self) -> None:
        """Nothing to release."""

    # ---- the rest of SB3's VecEnv interface: there are no per-env Python objects ----------
    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """Return the attribute of the batched simulator's template env, once per index."""
        return [getattr(self.physics.template, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        """Not supported: the plants share one configuration."""
        raise AttributeError(f"ResidualVecEnv does not support set_attr({attr_name!r})")

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        """Call a method of the template env once per index."""
        method = getattr(self.physics.template, method_name)
        return [method(*method_args, **method_kwargs) for _ in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        """No per-env wrappers."""
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        """No rendering in the batched env."""
        return [None for _ in range(self.num_envs)]
