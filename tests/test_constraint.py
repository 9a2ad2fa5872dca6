"""The torque-variation limit as a constraint: the env's excess, its weight, the multiplier's dual step.

The oracles: a zero action is the base itself, so its torque variation is the base's (ratio 1); the
score reward's penalty telescopes over an episode to ``w * max(TV / TV_b - tv_limit, 0)``, so two runs
of the same episode at two weights differ by exactly ``(w2 - w1)`` times the reported excess; the
dual step is the projected update written out.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import agents  # noqa: E402, F401
from agents.env import residual_setup  # noqa: E402
from agents.training import DEFAULT_HYPERPARAMS, load_hyperparams  # noqa: E402
from agents.training.config import callback_specs, make_callbacks  # noqa: E402
from agents.training.constraint import TorqueMultiplier  # noqa: E402
from agents.vec_env import ResidualVecEnv  # noqa: E402

ENV_ID = "FFSMAdaptiveLagrange-v0"
DURATION = 0.3  # [s] 30 agent periods


def lagrange_vec(seeds=(31,), **overrides):
    """The Lagrange recipe's training env (ppo.yml's section) on short episodes of fixed ``seeds``."""
    params = load_hyperparams(DEFAULT_HYPERPARAMS, ENV_ID)
    kwargs = {**gym.spec(ENV_ID).kwargs, **params["env_kwargs"], "scenarios": ["random-reference"],
              **overrides}
    config, physics, scenarios = residual_setup(**kwargs)
    vec = ResidualVecEnv(len(seeds), config, scenarios=scenarios, fixed_seeds=list(seeds), duration=DURATION,
                         **physics)
    return vec, config


def episode(vec, action, weight=None):
    """Run one episode of every plant under the constant ``action``: (summed rewards, last infos)."""
    vec.reset()
    if weight is not None:
        vec.set_variation_weight(weight)
    total = np.zeros(vec.num_envs)
    while True:
        _, reward, done, infos = vec.step(np.tile(action, (vec.num_envs, 1)))
        total += reward
        if done.all():
            return total, infos


def test_a_zero_action_has_the_torque_variation_of_the_base():
    """The agent with zero action is the base law bit for bit, so its variation is the base's: ratio 1."""
    vec, config = lagrange_vec(seeds=(31, 32))
    _, infos = episode(vec, np.zeros(config.action_size(3), np.float32))
    for info in infos:
        assert info["tv_ratio"] == pytest.approx(1.0, rel=1e-9)
        assert info["tv_excess"] < 1e-12  # (summation order: the two totals add in different orders)


def test_the_penalty_of_an_episode_is_its_weight_times_the_reported_excess():
    """Same episode, same actions, two weights: the returns differ by ``(w2 - w1) * tv_excess``.

    The penalty is charged as the excess grows (a hinge over the running variation), so its sum over
    the episode telescopes to the weight times the final excess the env reports.
    """
    vec, config = lagrange_vec()
    action = np.r_[0.6, 0.4, -0.3, 0.5, 0.7, -0.4, 0.5, -0.6, 0.4].astype(np.float32)
    low, infos_low = episode(vec, action, weight=0.5)
    high, infos_high = episode(vec, action, weight=3.0)
    excess = infos_low[0]["tv_excess"]
    assert excess > 0.05  # the action raises the variation beyond the base's: the check can fail
    assert infos_high[0]["tv_excess"] == excess  # the weight changes the reward only
    assert low[0] - high[0] == pytest.approx(2.5 * excess, rel=1e-5)  # float32 rewards


def test_the_variation_weight_is_set_through_the_sb3_wrappers_for_the_whole_batch():
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    vec, config = lagrange_vec(seeds=(1, 2))
    env = VecNormalize(VecMonitor(vec))
    assert env.env_method("variation_weight") == [config.w_variation] * 2
    env.env_method("set_variation_weight", 4.5)
    assert env.env_method("variation_weight") == [4.5, 4.5]
    assert vec.core.constants.w_variation == 4.5
    with pytest.raises(ValueError, match="indices must select all 2"):
        env.env_method("set_variation_weight", 1.0, indices=[0])
    with pytest.raises(ValueError, match="variation_weight must be non-negative"):
        vec.set_variation_weight(-1.0)


def test_the_multiplier_takes_the_projected_dual_step():
    m = TorqueMultiplier(rate=2.0, target=0.05, maximum=3.0)
    assert m.update(1.0, 0.30) == pytest.approx(1.0 + 2.0 * 0.25)
    assert m.update(1.0, 0.0) == pytest.approx(0.9)  # within the limit: the penalty falls back
    assert m.update(0.05, 0.0) == 0.0  # never negative
    assert m.update(2.9, 1.0) == 3.0  # never above the maximum


class _Model:
    """What ``BaseCallback.init_callback`` reads of a model: its env and logger."""

    def __init__(self, env):
        from stable_baselines3.common.logger import configure

        self.env, self.logger, self.num_timesteps = env, configure(None, []), 0

    def get_env(self):
        return self.env


def test_the_multiplier_sets_the_env_weight_from_the_finished_episodes():
    vec, _ = lagrange_vec(seeds=(1, 2))
    callback = TorqueMultiplier(initial=1.0, rate=2.0, target=0.02)
    callback.init_callback(_Model(vec))
    callback.on_training_start({}, {})
    assert vec.variation_weight() == 1.0  # the fresh run's initial value, not the env's w_variation 10
    callback.on_rollout_start()
    callback.update_locals({"infos": [{}, {"tv_ratio": 1.3, "tv_excess": 0.3}]})
    callback.on_step()
    callback.update_locals({"infos": [{"tv_ratio": 1.1, "tv_excess": 0.1}, {}]})
    callback.on_step()
    callback.on_rollout_end()
    assert vec.variation_weight() == pytest.approx(1.0 + 2.0 * (0.2 - 0.02))
    callback.on_rollout_start()
    callback.on_rollout_end()  # no episode ended: no step
    assert vec.variation_weight() == pytest.approx(1.36)


def test_the_multiplier_refuses_an_env_without_the_score_reward():
    from stable_baselines3.common.vec_env import DummyVecEnv

    callback = TorqueMultiplier()
    callback.init_callback(_Model(DummyVecEnv([lambda: gym.make("Pendulum-v1")])))
    with pytest.raises(ValueError, match="needs a score-reward env"):
        callback.on_training_start({}, {})


def test_the_recipe_names_its_callback_in_rl_zoo3s_syntax():
    params = load_hyperparams(DEFAULT_HYPERPARAMS, ENV_ID)
    [callback] = make_callbacks(params["callback"])
    assert isinstance(callback, TorqueMultiplier) and callback.initial == 1.0


@pytest.mark.parametrize(("entry", "message"), [
    ("agents.training.constraint.NoSuch", "cannot be imported"),
    ("json.dumps", "is not a stable_baselines3 BaseCallback"),
    ({"agents.training.constraint.TorqueMultiplier": {"rate": -1.0}}, "rate must be positive"),
    ({"agents.training.constraint.TorqueMultiplier": {"speed": 1.0}}, "speed"),
    ({"a.B": 1, "c.D": 2}, "a class path or"),
])
def test_a_bad_callback_entry_is_refused_by_name(entry, message):
    with pytest.raises(ValueError, match=f"hp.yml: .*{message}"):
        callback_specs("hp.yml", entry)
