"""The residual agent's training env for Stable-Baselines3: ``N`` plants stepped as one batch.

:class:`ResidualVecEnv` is an SB3 ``VecEnv`` over :class:`ffsm_gym.vector.FFSMTrackVectorEnv` with
the loop of :class:`agents.core.ResidualCore`: one SB3 step is one agent period for every plant, in
one compiled call (:meth:`agents.core.ResidualCore.period_compiled`).
A plant whose episode ends during a period is reset at the end of that period (SB3's same-step
autoreset), with ``infos[i]["terminal_observation"]`` and ``infos[i]["TimeLimit.truncated"]``; with
the score reward also ``infos[i]["tv_ratio"]``, the episode's torque total variation over the base's
on the same episode, and ``infos[i]["tv_excess"]``, its excess over ``tv_limit`` (``max(ratio - tv_limit,
0)``: what :class:`agents.training.constraint.TorqueMultiplier` constrains).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Final

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvStepReturn

from agents.core import ResidualCore, base_controller
from agents.env import check_pairs, noise_levels
from agents.interface import ResidualConfig, observation_size
from ffsm_gym.metrics import tracking_metrics
from ffsm_gym.scenarios import reference
from ffsm_gym.vector import FFSMTrackVectorEnv


def default_groups(num_envs: int, n_scenarios: int, n_noise: int = 1) -> list[int]:
    """The group of each sub-env: sub-env ``i`` runs scenario ``i % S`` at noise level ``(i // S) % L``.

    Group ``g`` is scenario ``g % S`` at noise level ``g // S``; with one noise level the group is the
    scenario index.
    """
    return [i % n_scenarios + n_scenarios * ((i // n_scenarios) % n_noise) for i in range(num_envs)]


def training_plants(num_envs: int, scenarios: Sequence[str], group_of: Sequence[int] | None = None,
                    noise_std: float | Sequence[float] = 0.0, **env_kwargs: Any) -> FFSMTrackVectorEnv:
    """Batched plants of several scenarios and noise levels, stepped as one batch.

    Sub-env ``i`` is in group ``group_of[i]`` (default :func:`default_groups`): group ``g`` runs
    ``scenarios[g % S]`` with measurement noise std ``noise_std[g // S]``.

    Args:
        num_envs: number of plants.
        scenarios: the reference scenarios (names of :func:`~ffsm_gym.randomization.scenario_kwargs`).
        group_of: each sub-env's group (default :func:`default_groups`).
        noise_std: one noise std [rad, rad/s] or a sequence of levels (see :func:`noise_levels`).
        **env_kwargs: the other keywords of :class:`~ffsm_gym.vector.FFSMTrackVectorEnv`.

    Raises:
        ValueError: if a group has no sub-env, or naming a bad noise level.
    """
    if not scenarios:
        raise ValueError("scenarios must name at least one scenario")
    levels = noise_levels(noise_std)
    n_scenarios = len(scenarios)
    n_groups = n_scenarios * len(levels)
    of = np.array(default_groups(num_envs, n_scenarios, len(levels)) if group_of is None else group_of)
    if any(not (of == g).any() for g in range(n_groups)):
        raise ValueError(f"num_envs={num_envs} leaves a pair of scenarios {list(scenarios)} x "
                         f"noise_std {list(levels)} without a sub-env (needs at least {n_groups})")
    names = [scenarios[g % n_scenarios] for g in of]
    if len(levels) == 1:
        return FFSMTrackVectorEnv(num_envs, scenarios=names, noise_std=levels[0], **env_kwargs)
    return FFSMTrackVectorEnv(num_envs, scenarios=names, noise_stds=[levels[g // n_scenarios] for g in of],
                              **env_kwargs)


#: Methods of :class:`ResidualVecEnv` itself that ``env_method`` calls once for the whole batch: the
#: reward weight a training constraint adjusts (:mod:`agents.training.constraint`).
BATCH_METHODS: Final = ("set_variation_weight", "variation_weight")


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
        # Plants 0..N-1, then their shadows N..2N-1 in the same order.
        self.physics = training_plants(2 * num_envs if self.relative else num_envs, tuple(scenarios),
                                       of * 2 if self.relative else of, **env_kwargs)
        tpl = self.physics.template
        self.core = ResidualCore(base_controller(self.config, tpl), self.config, tpl.torque_limit)
        # The score reward's base episodes: the same plants under the base alone, run ahead of the agent's.
        self.base_physics = training_plants(num_envs, tuple(scenarios), of, **env_kwargs) \
            if self.config.score_reward else None
        self._base_law = base_controller(self.config, tpl) if self.config.score_reward else None
        n = tpl.chain.n_dof
        obs_space = spaces.Box(-np.inf, np.inf, (observation_size(n, self.config),), np.float32)
        super().__init__(num_envs, obs_space,
                         spaces.Box(-1.0, 1.0, (self.config.action_size(n),), np.float32))
        self._obs = np.zeros((num_envs, tpl.observation_space.shape[0]), np.float32)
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
        if seed is None and self.base_physics is not None:  # the base's episodes need the agents' seeds
            seed = [int(s) for s in np.random.default_rng().integers(2**31, size=self.num_envs)]
        self._episode_rng = np.random.default_rng(seed[0] if seed is not None else None)
        if self.relative and seed is not None:
            seed = seed * 2
        obs, _ = self.physics.reset(seed=seed)
        self._obs = obs[:self.num_envs].copy()
        self._reset_seeds()
        everyone = np.ones(self.num_envs, dtype=bool)
        self.core.begin(self._obs, everyone)
        self.core.shadow_reset(everyone)
        self._run_bases(seed[:self.num_envs] if seed is not None else [None] * self.num_envs, everyone)
        return self.core.observe(self._obs)

    def _run_bases(self, seeds: list[int | None], rows: np.ndarray) -> None:
        """The score reward's weights of the episodes starting in ``rows``: the base alone on each.

        Each such episode runs ahead under the base law from the same seed (same plant, reference,
        sensors, actuator and noise) to give ``1 / (2 IAE_b)``, ``1 / (2 IATE_b)`` (trapezoidal, summed
        over the joints, as the evaluation's metrics) and ``1 / TV_b`` (:func:`agents.loop.score_row`).
        """
        if self.base_physics is None:
            return
        self.base_physics.reset(seed=list(seeds), options={"reset_mask": rows})
        rec = self.base_physics.run_compiled(self._base_law.compiled_law(self.num_envs), rows=rows)
        dt = self.base_physics.dt
        weights = self.core.memory.score_weight
        for i in np.flatnonzero(rows):
            steps = max(int(rec.steps[i]), 1)
            t = np.arange(steps + 1) * dt
            qr = reference(self.base_physics.episode_scenarios[i].reference.as_array(), t)[:, 0]
            error = rec.q[:steps + 1, i] - qr
            finite = np.isfinite(error).all(axis=1)
            keep = int(np.argmin(finite)) if not finite.all() else steps + 1
            m = tracking_metrics(t[:max(keep, 2)], np.nan_to_num(error[:max(keep, 2)]))
            tv = np.abs(np.diff(rec.tau[:steps, i], axis=0)).sum()
            weights[i] = (0.5 / max(m.iae.sum(), 1e-12), 0.5 / max(m.iate.sum(), 1e-12), 1.0 / max(tv, 1e-9))

    def step_async(self, actions: np.ndarray) -> None:
        """Store the agents' actions ``(N, n)``."""
        self._actions = np.asarray(actions)

    def step_wait(self) -> VecEnvStepReturn:
        """Run one agent period on every plant; reset those whose episode ended."""
        r, agent_obs = self.core.period_compiled(self.physics, self._actions)
        done = r.terminated | r.truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        self._obs = r.obs
        if done.any():
            terminal = agent_obs
            agent_obs = agent_obs.copy()
            mem = self.core.memory
            for i in np.flatnonzero(done):
                infos[i]["terminal_observation"] = terminal[i]
                infos[i]["TimeLimit.truncated"] = bool(r.truncated[i] and not r.terminated[i])
                infos[i]["diverged"] = bool(r.terminated[i])
                if self.base_physics is not None:  # the episode's torque variation over the base's
                    ratio = float(mem.tv_total[i] * mem.score_weight[i, 2])
                    infos[i]["tv_ratio"] = ratio
                    infos[i]["tv_excess"] = max(ratio - self.config.tv_limit, 0.0)
            seeds: list[int | None] = [None] * self.num_envs
            for i in np.flatnonzero(done):
                seeds[i] = int(self._episode_rng.integers(2**31))
            mask = np.concatenate([done, done]) if self.relative else done
            reset_obs, _ = self.physics.reset(seed=seeds * 2 if self.relative else seeds,
                                              options={"reset_mask": mask})
            self._obs = reset_obs[:self.num_envs].copy()
            self.core.shadow_reset(done)
            self.core.begin(self._obs, done, done)
            self._run_bases(seeds, done)
            agent_obs[done] = self.core.observe(self._obs)[done]
        return agent_obs, r.reward.astype(np.float32), done, infos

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
        """Call a method of the template env once per index; one of :data:`BATCH_METHODS` once for all.

        A batch method acts on every plant (they share one configuration), so ``indices`` must select
        them all.
        """
        chosen = self._get_indices(indices)
        if method_name in BATCH_METHODS:
            if sorted(chosen) != list(range(self.num_envs)):
                raise ValueError(f"{method_name} sets every plant of the batch; indices must select all "
                                 f"{self.num_envs}, got {list(chosen)}")
            out = getattr(self, method_name)(*method_args, **method_kwargs)
            return [out for _ in chosen]
        method = getattr(self.physics.template, method_name)
        return [method(*method_args, **method_kwargs) for _ in chosen]

    def set_variation_weight(self, weight: float) -> None:
        """Set the reward's torque-variation weight from the next step on (``ResidualCore``'s)."""
        self.core.set_variation_weight(weight)

    def variation_weight(self) -> float:
        """The reward's torque-variation weight now (``config.w_variation`` until it is set)."""
        return self.core.variation_weight

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        """No per-env wrappers."""
        return [False for _ in self._get_indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        """No rendering in the batched env."""
        return [None for _ in range(self.num_envs)]
