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
from agents.env import check_pairs, noise_levels
from agents.interface import ResidualConfig, observation_size
from ffsm_gym.vector import FFSMTrackVectorEnv


def default_groups(num_envs: int, n_scenarios: int, n_noise: int = 1) -> list[int]:
    """The group of each sub-env: sub-env ``i`` runs scenario ``i % S`` at noise level ``(i // S) % L``.

    Group ``g`` is scenario ``g % S`` at noise level ``g // S``; with one noise level the group is the
    scenario index.
    """
    return [i % n_scenarios + n_scenarios * ((i // n_scenarios) % n_noise) for i in range(num_envs)]


class ScenarioMix:
    """Batched plants of several scenarios and noise levels behind one batch.

    Sub-env ``i`` is in group ``group_of[i]`` (default :func:`default_groups`): group ``g`` runs
    ``scenarios[g % S]`` with measurement noise std ``noise_std[g // S]``. It offers the part of
    :class:`~ffsm_gym.vector.FFSMTrackVectorEnv` the residual loop uses (``reset`` with per-sub-env
    seeds or a ``reset_mask``, ``step``, ``template``). The sub-environments of one noise level are
    stepped as one batch, whatever their scenarios (``FFSMTrackVectorEnv(scenarios=...)``): one
    kernel call per noise level and physics step.

    Args:
        num_envs: number of plants.
        scenarios: the reference scenarios (names of :func:`~ffsm_gym.randomization.scenario_kwargs`).
        group_of: each sub-env's group (default :func:`default_groups`).
        noise_std: one noise std [rad, rad/s] or a sequence of levels (see :func:`noise_levels`).
        **env_kwargs: the other keywords of :class:`~ffsm_gym.vector.FFSMTrackVectorEnv`.

    Raises:
        ValueError: if a group has no sub-env, or naming a bad noise level.
    """

    def __init__(self, num_envs: int, scenarios: Sequence[str], group_of: Sequence[int] | None = None,
                 noise_std: float | Sequence[float] = 0.0, **env_kwargs: Any) -> None:
        if not scenarios:
            raise ValueError("scenarios must name at least one scenario")
        levels = noise_levels(noise_std)
        n_scenarios = len(scenarios)
        n_groups = n_scenarios * len(levels)
        of = np.array(default_groups(num_envs, n_scenarios, len(levels)) if group_of is None else group_of)
        if any(not (of == g).any() for g in range(n_groups)):
            raise ValueError(f"num_envs={num_envs} leaves a pair of scenarios {list(scenarios)} x "
                             f"noise_std {list(levels)} without a sub-env (needs at least {n_groups})")
        self.num_envs = num_envs
        #: The sub-envs of each noise level, in order; ``envs[l]`` steps them as one batch.
        self.groups = [np.flatnonzero(of // n_scenarios == level) for level in range(len(levels))]
        self.envs = [FFSMTrackVectorEnv(len(idx), scenarios=[scenarios[g % n_scenarios] for g in of[idx]],
                                        noise_std=levels[level], **env_kwargs)
                     for level, idx in enumerate(self.groups)]
        #: Sub-env 0's template env (the configuration they share but the reference and noise).
        self.template = self.envs[0].template
        self._obs = np.zeros((num_envs, self.template.observation_space.shape[0]), np.float32)

    def reset(self, seed: list[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset all sub-environments or those of ``options["reset_mask"]``.

        Sub-env ``i`` is reset with ``seed[i]``.
        """
        mask = None if options is None else options.get("reset_mask")
        for env, idx in zip(self.envs, self.groups, strict=True):
            seeds = None if seed is None else [seed[i] for i in idx]
            if mask is not None:
                if mask[idx].any():
                    obs, _ = env.reset(seed=seeds, options={"reset_mask": mask[idx]})
                    self._obs[idx] = obs
                continue
            obs, _ = env.reset(seed=seeds)
            self._obs[idx] = obs
        return self._obs.copy(), {}

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                                 dict[str, Any]]:
        """Step every sub-environment.

        ``info`` holds the true angles ``q`` and the applied torques ``tau``.
        """
        b = self.num_envs
        obs, reward = np.empty_like(self._obs), np.empty(b)
        terminated, truncated = np.empty(b, bool), np.empty(b, bool)
        q, tau = np.empty((b, actions.shape[1])), np.empty((b, actions.shape[1]))
        for env, idx in zip(self.envs, self.groups, strict=True):
            o, r, te, tr, info = env.step(actions[idx])
            obs[idx], reward[idx], terminated[idx], truncated[idx] = o, r, te, tr
            q[idx], tau[idx] = info["q"], info["tau"]
        self._obs = obs
        return obs, reward, terminated, truncated, {"q": q, "tau": tau}


class ResidualVecEnv(VecEnv):
    """``num_envs`` residual-agent envs on the batched simulator.

    Args:
        num_envs: number of plants.
        config: the residual interface settings.
        scenarios: the reference scenarios; sub-env ``i`` runs ``scenarios[i % len(scenarios)]``
            (and, with several noise levels in ``noise_std``, the level of :func:`default_groups`).
        fixed_seeds: seed every :meth:`reset` with these (one per sub-env) instead of the seeds of
            :meth:`seed` (once) and the continuing streams after: a fixed validation set.
        **env_kwargs: keywords of :class:`ffsm_gym.env.FFSMTrackEnv` (e.g. ``randomization``).
    """

    def __init__(self, num_envs: int, config: ResidualConfig | None = None,
                 scenarios: Sequence[str] = ("time-varying",), fixed_seeds: Sequence[int] | None = None,
                 **env_kwargs: Any) -> None:
        self.config = ResidualConfig() if config is None else config
        if fixed_seeds is not None and len(fixed_seeds) != num_envs:
            raise ValueError(f"fixed_seeds must have {num_envs} seeds (one per sub-env), "
                             f"got {len(fixed_seeds)}")
        self.fixed_seeds = None if fixed_seeds is None else [int(s) for s in fixed_seeds]
        # With a relative reward, sub-env N + i is the shadow of sub-env i: the same scenario and seed
        # (so the same plant, disturbance and noise draws), under the base controller alone.
        self.relative = self.config.relative
        levels = noise_levels(env_kwargs.get("noise_std", 0.0))
        check_pairs("num_envs", num_envs, scenarios, levels)
        of = default_groups(num_envs, len(scenarios), len(levels))
        self.physics = ScenarioMix(2 * num_envs if self.relative else num_envs, tuple(scenarios),
                                   of * 2 if self.relative else of, **env_kwargs)
        tpl = self.physics.template
        self.core = ResidualCore(base_controller(self.config, tpl), self.config, tpl.torque_limit)
        self.shadow = base_controller(self.config, tpl) if self.relative else None
        n = tpl.chain.n_dof
        obs_space = spaces.Box(-np.inf, np.inf, (observation_size(n, self.config),), np.float32)
        super().__init__(num_envs, obs_space,
                         spaces.Box(-1.0, 1.0, (self.config.action_size(n),), np.float32))
        self._obs = np.zeros((num_envs, tpl.observation_space.shape[0]), np.float32)
        self._shadow_obs = np.zeros_like(self._obs)
        self._shadow_start = np.ones(num_envs, dtype=bool)
        self._actions = np.zeros((num_envs, self.config.action_size(n)), np.float32)
        self._episode_rng = np.random.default_rng()

    # ------------------------------------------------------------------------------------------
    def reset(self) -> np.ndarray:
        """Reset every plant (seeds from :meth:`seed`, consumed once, or ``fixed_seeds``)."""
        seeds = self._seeds
        seed = None if seeds[0] is None else [int(s) if s is not None else None for s in seeds]
        if self.fixed_seeds is not None:
            seed = list(self.fixed_seeds)
        # Later episodes are seeded from a generator of the first seed: a pair's agent and shadow get the
        # same seed, whatever the vector env's own autoresets drew in between.
        self._episode_rng = np.random.default_rng(seed[0] if seed is not None else None)
        if self.relative and seed is not None:
            seed = seed * 2
        obs, _ = self.physics.reset(seed=seed)
        self._split(obs, np.ones(self.num_envs, dtype=bool))
        self._reset_seeds()
        self.core.begin(self._obs, np.ones(self.num_envs, dtype=bool))
        return self.core.observe(self._obs)

    def _split(self, obs: np.ndarray, reset: np.ndarray) -> None:
        """Take the agents' and the shadows' observations from the physics batch."""
        b = self.num_envs
        self._obs = obs[:b]
        if self.relative:
            self._shadow_obs = obs[b:]
            self._shadow_start = self._shadow_start | reset

    def step_async(self, actions: np.ndarray) -> None:
        """Store the agents' actions ``(N, n)``."""
        self._actions = np.asarray(actions)

    def _physics_step(self, total: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if not self.relative:
            obs, _, terminated, truncated, info = self.physics.step(total)
            return obs, terminated, truncated, info
        b = self.num_envs
        shadow = self.shadow.predict(self._shadow_obs, episode_start=self._shadow_start)[0]
        self._shadow_start = np.zeros(b, dtype=bool)
        obs, _, terminated, truncated, info = self.physics.step(np.concatenate([total, shadow]))
        self._shadow_obs = obs[b:]
        # a pair ends together: the agent's episode is what counts, its shadow follows it
        ended = terminated[:b] | truncated[:b] | terminated[b:] | truncated[b:]
        return obs[:b], terminated[:b], truncated[:b] | (ended & ~terminated[:b]), {
            "q": info["q"][:b], "q_base": info["q"][b:], "tau": info["tau"][:b], "tau_base": info["tau"][b:]}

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
            seeds: list[int | None] = [None] * self.num_envs
            for i in np.flatnonzero(done):
                seeds[i] = int(self._episode_rng.integers(2**31))
            mask = np.concatenate([done, done]) if self.relative else done
            obs, _ = self.physics.reset(seed=seeds * 2 if self.relative else seeds,
                                        options={"reset_mask": mask})
            self._split(obs, done)
            obs = self._obs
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
