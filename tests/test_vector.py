"""The batched FFSMTrack-v0: Gymnasium VectorEnv contract and equivalence with the single env."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import ffsm_gym  # noqa: F401
from ffsm_gym.deployment import DeploymentRandomization
from ffsm_gym.env import FFSMTrackEnv
from ffsm_gym.randomization import Randomization, ReferenceRandomization, scenario_kwargs
from ffsm_gym.vector import FFSMTrackVectorEnv

KWARGS = [
    {},
    {"noise_std": 0.05, "integrator": "rk4", "scenario": "constant"},
    {"randomization": Randomization(), "payload": True},
    # one reference per sub-env from the formula, against the single env's table
    {"reference_randomization": ReferenceRandomization(), "randomization": Randomization(),
     "noise_std": 0.01},
]


def make_vec(n, **kwargs):
    return gym.make_vec("FFSMTrack-v0", num_envs=n, vectorization_mode="vector_entry_point", **kwargs)


def test_make_vec_contract():
    env = make_vec(4)
    assert isinstance(env, FFSMTrackVectorEnv)
    assert env.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert env.single_observation_space == FFSMTrackEnv().observation_space
    assert env.single_action_space == FFSMTrackEnv().action_space
    assert env.observation_space.shape == (4, 16) and env.action_space.shape == (4, 3)
    assert env.max_steps == 20_000
    obs, info = env.reset(seed=0)
    assert obs.shape == (4, 16) and obs.dtype == np.float32 and obs in env.observation_space
    obs, rew, term, trunc, info = env.step(env.action_space.sample())
    assert rew.shape == term.shape == trunc.shape == (4,)
    assert info["q"].shape == (4, 3) and info["saturated"].dtype == bool


@pytest.mark.parametrize("kwargs", KWARGS)
@pytest.mark.parametrize("num_envs", [3, 70])  # 70 runs the multi-core kernel
def test_each_sub_env_matches_a_single_env(kwargs, num_envs):
    """Env i of the batch seeded with s gives the single env's trajectory seeded with s + i."""
    steps, seed = 60, 11
    vec = FFSMTrackVectorEnv(num_envs, **kwargs)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1.2, 1.2, (steps, num_envs, 3))
    obs_v, _ = vec.reset(seed=seed)
    trace_v = [obs_v]
    info_v = []
    for k in range(steps):
        obs, rew, term, trunc, info = vec.step(actions[k])
        trace_v.append(obs)
        info_v.append((rew, info["q"].copy(), info["tau"].copy(), info["disturbance"].copy()))
    for i in sorted({0, num_envs - 1}):
        env = FFSMTrackEnv(**kwargs)
        obs, _ = env.reset(seed=seed + i)
        np.testing.assert_array_equal(obs, trace_v[0][i])
        for k in range(steps):
            obs, rew, _, _, info = env.step(actions[k, i])
            np.testing.assert_array_equal(obs, trace_v[k + 1][i])
            assert rew == info_v[k][0][i]
            np.testing.assert_array_equal(info["q"], info_v[k][1][i])
            np.testing.assert_array_equal(info["tau"], info_v[k][2][i])
            np.testing.assert_array_equal(info["disturbance"], info_v[k][3][i])


@pytest.mark.parametrize("num_envs", [5, 140])  # 140 runs the multi-core kernel
def test_a_batch_of_several_scenarios_matches_single_envs_of_each(num_envs):
    """With ``scenarios``, env i seeded with s gives the trajectory of a single env of its scenario.

    The batch mixes paper references (read from the formula here, from the table in the single env)
    with drawn ones, across an autoreset.
    """
    names = (["constant", "random-reference", "time-varying", "random-reference", "constant"]
             * num_envs)[:num_envs]
    kwargs = {"randomization": Randomization(), "noise_std": 0.01, "duration": 0.03}
    steps, seed = 45, 5  # 30 steps an episode: one autoreset (NEXT_STEP)
    vec = FFSMTrackVectorEnv(num_envs, scenarios=names, **kwargs)
    actions = np.random.default_rng(1).uniform(-1.2, 1.2, (steps, num_envs, 3))
    trace = [vec.reset(seed=seed)[0]]
    rewards, drawn = [], [list(vec.episode_scenarios)]
    for k in range(steps):
        obs, rew, _, _, _ = vec.step(actions[k])
        trace.append(obs)
        rewards.append(rew)
        drawn.append(list(vec.episode_scenarios))
    for i in sorted({0, 1, 2, num_envs - 1}):
        env = FFSMTrackEnv(**scenario_kwargs(names[i]), **kwargs)
        obs, _ = env.reset(seed=seed + i)
        np.testing.assert_array_equal(obs, trace[0][i])
        assert env.episode_scenario == drawn[0][i]
        for k in range(steps):
            if k == 30:  # the batch reset this sub-env instead of stepping it
                obs, _ = env.reset()
                np.testing.assert_array_equal(obs, trace[k + 1][i])
                assert rewards[k][i] == 0.0 and env.episode_scenario == drawn[k + 1][i]
                continue
            obs, rew, *_ = env.step(actions[k, i])
            np.testing.assert_array_equal(obs, trace[k + 1][i])
            assert rew == rewards[k][i]
    assert drawn[-1][1] != drawn[0][1] and drawn[-1][0] == drawn[0][0]  # a new draw; a fixed reference


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_autoreset_after_truncation(mode):
    env = FFSMTrackVectorEnv(2, max_episode_steps=5, autoreset_mode=mode)
    single = FFSMTrackEnv()
    first, _ = env.reset(seed=0)
    reset_obs, _ = single.reset(seed=0)
    action = np.full((2, 3), 0.3)
    for _ in range(4):
        env.step(action)
    obs, rew, term, trunc, info = env.step(action)
    assert trunc.all() and not term.any()
    if mode == AutoresetMode.SAME_STEP:
        np.testing.assert_array_equal(obs[0], reset_obs)
        assert info["_final_obs"].all()
        assert info["final_obs"][0][15] == pytest.approx(0.005)
    else:
        assert obs[0][15] == pytest.approx(0.005)
        obs, rew, term, trunc, info = env.step(action)  # this step's action is ignored: reset
        np.testing.assert_array_equal(obs[0], reset_obs)
        np.testing.assert_array_equal(rew, 0.0)
        assert not trunc.any()
    obs, *_ = env.step(action)
    assert obs[0][15] == pytest.approx(0.001)


def test_divergence_terminates_only_that_sub_env():
    env = FFSMTrackVectorEnv(3)
    env.reset(seed=0, options={"q": [0.0, 0.0, 0.0], "qdot": [0.0, 0.0, 49.99]})
    actions = np.zeros((3, 3))
    actions[1, 2] = 1.0
    _, _, term, _, info = env.step(actions)
    np.testing.assert_array_equal(term, [False, True, False])
    np.testing.assert_array_equal(info["diverged"], term)


def test_reset_mask_resets_only_selected():
    env = FFSMTrackVectorEnv(3)
    env.reset(seed=0)
    for _ in range(3):
        obs, *_ = env.step(np.zeros((3, 3)))
    obs, _ = env.reset(options={"reset_mask": np.array([True, False, False])})
    assert obs[0, 15] == 0.0 and obs[1, 15] == pytest.approx(0.003)


def test_infos_of_a_past_step_stay_unchanged():
    env = FFSMTrackVectorEnv(2, max_episode_steps=2)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros((2, 3)))
    kept = info["q"].copy()
    for _ in range(3):
        env.step(np.ones((2, 3)))
    np.testing.assert_array_equal(info["q"], kept)


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: FFSMTrackVectorEnv(0), "num_envs"),
        (lambda: FFSMTrackVectorEnv(2, max_episode_steps=0), "max_episode_steps"),
        (lambda: FFSMTrackVectorEnv(2, autoreset_mode="Sometimes"), "autoreset_mode"),
        (lambda: FFSMTrackVectorEnv(2, dt=-1.0), "dt"),
        (lambda: FFSMTrackVectorEnv(2).step(np.zeros((3, 3))), "actions dimension"),
        (lambda: FFSMTrackVectorEnv(2).step(np.array([[0, 0, 0], [0, np.nan, 0]])), "sub-environment 1"),
        (lambda: FFSMTrackVectorEnv(2).reset(seed=[1, 2, 3]), "seed"),
        (lambda: FFSMTrackVectorEnv(2).reset(options={"speed": 1}), "unknown reset option"),
        (lambda: FFSMTrackVectorEnv(2, scenarios=["constant"]), "scenarios must be a sequence of 2"),
        (lambda: FFSMTrackVectorEnv(2, scenarios="constant"), "scenarios must be a sequence of 2"),
        (lambda: FFSMTrackVectorEnv(2, scenarios=["constant", "sine"]), r"scenarios\[1\]: .*got 'sine'"),
        (lambda: FFSMTrackVectorEnv(2, scenarios=["constant", ["x"]]), r"scenarios\[1\]: .*got \['x'\]"),
        (lambda: FFSMTrackVectorEnv(2, scenarios=["constant"] * 2, scenario="constant"),
         r"also pass \['scenario'\]"),
    ],
)
def test_bad_input(call, match):
    with pytest.raises(ValueError, match=match):
        call()


@pytest.mark.parametrize("block", [1, 7, 256])
def test_noise_drawn_ahead_in_blocks_is_the_single_env_s_across_autoresets(monkeypatch, block):
    """Noise drawn ``NOISE_BLOCK`` steps ahead is the single env's, and so are the RNG's later draws.

    The later draws: the next episode's plant, reference and sensors. Deployment mix (noise level
    drawn per episode), 50-step episodes, 130 steps: two autoresets, each in the middle of a block for
    ``block = 7`` (the RNG is put back and redrawn to where the block was used).
    """
    import ffsm_gym.vector as vector

    monkeypatch.setattr(vector, "NOISE_BLOCK", block)
    kwargs = {"randomization": Randomization(), "reference_randomization": ReferenceRandomization(),
              "deployment": DeploymentRandomization(), "duration": 0.05}
    steps, seed = 130, 21
    vec = FFSMTrackVectorEnv(3, **kwargs)
    actions = np.random.default_rng(1).uniform(-1, 1, (steps, 3, 3))
    trace = [vec.reset(seed=seed)[0]]
    trace += [vec.step(actions[k])[0] for k in range(steps)]
    for i in range(3):
        env = FFSMTrackEnv(**kwargs)
        obs, _ = env.reset(seed=seed + i)
        np.testing.assert_array_equal(obs, trace[0][i])
        resets, pending = 0, False
        for k in range(steps):
            if pending:  # the batch resets on the step after the end (NEXT_STEP), ignoring its action
                (obs, _), pending, resets = env.reset(), False, resets + 1
            else:
                obs, _, term, trunc, _ = env.step(actions[k, i])
                pending = term or trunc
            np.testing.assert_array_equal(obs, trace[k + 1][i])
        assert resets == 2
