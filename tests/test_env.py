"""Gymnasium API and behaviour of FFSMTrack-v0."""

import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import ffsm_gym  # noqa: F401  (registers the id)
from ffsm_gym.env import FFSMTrackEnv
from ffsm_gym.params import Disturbance, UnknownDynamics
from ffsm_gym.task import REWARD_TERMS, split_observation


def rollout(env, seed, n_steps=200, action_seed=0):
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(action_seed)
    out = [obs]
    for _ in range(n_steps):
        obs, reward, term, trunc, info = env.step(rng.uniform(-1, 1, 3).astype(np.float32))
        out.append(np.concatenate([obs, [reward], info["q"]]))
    return out


@pytest.mark.parametrize("kwargs", [{}, {"scenario": "constant", "noise_std": 0.05, "integrator": "rk4"}])
def test_check_env_passes(kwargs):
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*infinity.*")
        check_env(FFSMTrackEnv(**kwargs), skip_render_check=True)


def test_registered_with_time_limit():
    env = gym.make("ffsm_gym:FFSMTrack-v0")
    assert env.spec.max_episode_steps == 20_000
    assert isinstance(env.unwrapped, FFSMTrackEnv)
    assert env.observation_space.shape == (16,) and env.observation_space.dtype == np.float32
    assert env.action_space == gym.spaces.Box(-1, 1, (3,), np.float32)


def test_same_seed_same_rollout_and_different_seed_differs_with_noise():
    a = rollout(FFSMTrackEnv(noise_std=0.05), seed=3)
    b = rollout(FFSMTrackEnv(noise_std=0.05), seed=3)
    c = rollout(FFSMTrackEnv(noise_std=0.05), seed=4)
    np.testing.assert_array_equal(np.concatenate(a[1:]), np.concatenate(b[1:]))
    assert not np.array_equal(np.concatenate(a[1:]), np.concatenate(c[1:]))


def test_pickled_env_continues_identically():
    env = FFSMTrackEnv(noise_std=0.01)
    env.reset(seed=1)
    for _ in range(50):
        env.step(np.array([0.1, -0.2, 0.3], np.float32))
    clone = pickle.loads(pickle.dumps(env))
    for _ in range(50):
        o1, r1, *_ = env.step(np.array([0.1, 0.2, 0.3], np.float32))
        o2, r2, *_ = clone.step(np.array([0.1, 0.2, 0.3], np.float32))
    np.testing.assert_array_equal(o1, o2)
    assert r1 == r2


def test_observation_layout_and_reset_options():
    env = FFSMTrackEnv()
    obs, info = env.reset(seed=0, options={"q": [0.1, 0.2, 0.3], "qdot": [0.0, -1.0, 0.5]})
    fields = split_observation(obs, 3)
    np.testing.assert_allclose(fields.q, [0.1, 0.2, 0.3], rtol=1e-6)
    np.testing.assert_allclose(fields.qdot, [0.0, -1.0, 0.5], rtol=1e-6)
    # time-varying reference at t = 0: [pi/4, pi/6 + 0.8, pi/6]
    np.testing.assert_allclose(fields.qr, [np.pi / 4, np.pi / 6 + 0.8, np.pi / 6], rtol=1e-6)
    np.testing.assert_allclose(fields.qr_dot, [0.64, 0.0, 0.64], atol=1e-6)
    assert fields.t == 0.0
    obs, *_ = env.step(np.zeros(3, np.float32))
    assert split_observation(obs, 3).t == pytest.approx(1e-3)
    obs, _ = env.reset()
    np.testing.assert_allclose(split_observation(obs, 3).q, [np.pi / 4, np.pi / 6, np.pi / 6], rtol=1e-6)


@pytest.mark.parametrize(
    ("options", "match"),
    [({"q": [0.0, 1.0]}, r"options\['q'\]"), ({"qdot": [0, np.nan, 0]}, r"options\['qdot'\]\[1\]"),
     ({"speed": 1}, "unknown reset option")],
)
def test_bad_reset_options(options, match):
    with pytest.raises(ValueError, match=match):
        FFSMTrackEnv().reset(options=options)


def test_reward_is_the_sum_of_its_terms_and_matches_tracking_error():
    env = FFSMTrackEnv()
    env.reset(seed=0)
    for _ in range(20):
        obs, reward, _, _, info = env.step(np.array([0.3, -0.1, 0.2], np.float32))
        assert reward == pytest.approx(sum(info[k] for k in REWARD_TERMS), rel=1e-12)
    qr = env.reference()[0]
    assert info["reward_tracking"] == pytest.approx(-np.sum((info["q"] - qr) ** 2) * env.dt, rel=1e-9)
    assert info["reward_torque"] == pytest.approx(-1e-3 * env.dt * (0.09 + 0.01 + 0.04), rel=1e-6)


def test_saturation_clips_once_and_is_flagged():
    env = FFSMTrackEnv()
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([2.0, -0.5, -3.0], np.float32))
    np.testing.assert_allclose(info["tau_command"], [1000.0, -250.0, -1500.0])
    np.testing.assert_allclose(info["tau"], [500.0, -250.0, -500.0])
    np.testing.assert_array_equal(info["saturated"], [True, False, True])
    # the clipped action and the in-range action give the same plant
    other = FFSMTrackEnv()
    other.reset(seed=0)
    _, _, _, _, info2 = other.step(np.array([1.0, -0.5, -1.0], np.float32))
    np.testing.assert_array_equal(info["q"], info2["q"])


def test_disturbance_switches_on_at_ten_seconds():
    env = FFSMTrackEnv(dt=0.01)
    env.reset(seed=0)
    seen = []
    for _ in range(1100):
        _, _, _, _, info = env.step(np.zeros(3, np.float32))
        seen.append((info["t"] - env.dt, np.abs(info["disturbance"]).max()))
    seen = np.array(seen)
    assert seen[seen[:, 0] < 9.999, 1].max() == 0.0
    assert seen[seen[:, 0] > 10.0, 1].max() > 14.0
    env = FFSMTrackEnv(disturbance=None, dt=0.01)
    env.reset(seed=0)
    env.unwrapped._k = 1050
    _, _, _, _, info = env.step(np.zeros(3, np.float32))
    np.testing.assert_array_equal(info["disturbance"], 0.0)


def test_episode_truncates_at_duration():
    env = gym.make("FFSMTrack-v0", duration=0.05)
    env.reset(seed=0)
    flags = [env.step(np.zeros(3, np.float32))[3] for _ in range(50)]
    assert flags[-1] and not any(flags[:-1])


def test_divergence_terminates_with_flag():
    env = FFSMTrackEnv()
    env.reset(options={"q": [0.0, 0.0, 0.0], "qdot": [0.0, 0.0, 49.99]})
    _, _, terminated, truncated, info = env.step(np.array([0.0, 0.0, 1.0], np.float32))
    assert terminated and info["diverged"] and not truncated
    _, _, terminated, _, info = FFSMTrackEnv().step(np.zeros(3, np.float32))
    assert not terminated and not info["diverged"]


@pytest.mark.parametrize("action", [np.zeros(2), np.zeros((1, 3)), np.array([0.0, np.nan, 0.0]),
                                    np.array([np.inf, 0.0, 0.0])])
def test_bad_action_raises(action):
    env = FFSMTrackEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(action)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"scenario": "circle"}, "scenario"),
        ({"integrator": "leapfrog"}, "integrator"),
        ({"dt": 0.0}, "dt"),
        ({"dt": -1e-3}, "dt"),
        ({"duration": float("nan")}, "duration"),
        ({"duration": 0.0105}, "duration"),
        ({"noise_std": -0.1}, "noise_std"),
        ({"payload": "yes"}, "payload"),
        ({"torque_limit": (500.0, 500.0)}, "torque_limit"),
        ({"torque_limit": -1.0}, "torque_limit"),
        ({"disturbance": "strong"}, "disturbance"),
        ({"disturbance": Disturbance(amplitude=(1.0, 2.0))}, "disturbance.amplitude"),
        ({"unknown_dynamics": UnknownDynamics(viscous=(1.0, 1.0))}, "unknown_dynamics.viscous"),
        ({"unknown_dynamics": 1.1}, "unknown_dynamics"),
        ({"render_mode": "ascii"}, "render_mode"),
    ],
)
def test_bad_constructor_values_name_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        FFSMTrackEnv(**kwargs)


def test_nominal_model_is_table1_without_payload_even_when_plant_carries_one():
    env = FFSMTrackEnv(payload=True)
    np.testing.assert_allclose(env.nominal_model.masses, [65.0, 7.0, 5.0])
    assert env.nominal_model.mass_matrix(np.zeros(3)).shape == (3, 3)
    plain = FFSMTrackEnv(payload=False)
    for e in (env, plain):
        e.reset(seed=0)
    a = np.array([0.0, 0.2, 0.2], np.float32)
    for _ in range(100):
        q1 = env.step(a)[4]["q"]
        q2 = plain.step(a)[4]["q"]
    assert np.abs(q1 - q2).max() > 1e-4  # the payload changes the plant


def test_ideal_plant_matches_nominal_model():
    env = FFSMTrackEnv(unknown_dynamics=None, disturbance=None, integrator="rk4")
    env.reset(seed=0)
    q = env.unwrapped._q[0].copy()
    _, _, _, _, info = env.step(np.array([0.1, 0.2, -0.1], np.float32))
    qddot = env.nominal_model.forward_dynamics(q, np.zeros(3), np.array([50.0, 100.0, -50.0]))
    np.testing.assert_allclose(info["qdot"], qddot * env.dt, rtol=1e-3)


def test_render_rgb_array():
    pytest.importorskip("matplotlib")
    env = gym.make("FFSMTrack-v0", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert frame.std() > 0  # something is drawn
    env.close()
