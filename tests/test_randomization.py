"""Per-episode randomization: every draw inside its range, new at every reset, its own in every sub-env."""

import math

import numpy as np
import pytest

from ffsm_gym.dynamics import ChainModel
from ffsm_gym.env import FFSMTrackEnv
from ffsm_gym.params import ChainParams, Disturbance, UnknownDynamics
from ffsm_gym.randomization import Randomization
from ffsm_gym.vector import FFSMTrackVectorEnv

#: Ranges unlike the defaults, so that a field drawn from another field's range shows.
RANGES = Randomization(mass_scale=(0.7, 0.8), inertia_scale=(1.2, 1.5), friction_scale=(0.5, 3.0),
                       amplitude=(5.0, 6.0), frequency=(11.0, 13.0), phase=(-3.0, -2.0), onset=(4.0, 4.5))
DEFAULT_FRICTION = UnknownDynamics()  # viscous (0, 2, 2) N m s/rad, Coulomb (0, 1, 1) N m, v_c 0.01 rad/s


def draws(randomization, count, n=3, seed=0):
    rng = np.random.default_rng(seed)
    return [randomization.sample(rng, n) for _ in range(count)]


def columns(samples):
    """Each randomized quantity over the draws: scalars ``(count,)``, per coordinate ``(count, n)``."""
    unknown = [u for u, _ in samples]
    dist = [d for _, d in samples]
    friction = np.array([u.viscous[1] / DEFAULT_FRICTION.viscous[1] for u in unknown])
    return {
        "mass_scale": np.array([u.mass_scale for u in unknown]),
        "inertia_scale": np.array([u.inertia_scale for u in unknown]),
        "friction_scale": friction,
        "amplitude": np.array([d.amplitude for d in dist]),
        "frequency": np.array([d.frequency for d in dist]),
        "phase": np.array([d.phase for d in dist]),
        "onset": np.array([d.onset for d in dist]),
    }


@pytest.mark.parametrize("randomization", [Randomization(), RANGES], ids=["defaults", "custom"])
def test_every_draw_lies_in_its_range_and_the_ranges_are_covered(randomization):
    """300 draws: each value in its ``(low, high)``; the lowest and highest within 5 % of the ends.

    For a uniform draw, P(no value in the outer 5 % at one end) = 0.95^300 = 2e-7 per end and entry.
    """
    samples = draws(randomization, 300)
    for name, values in columns(samples).items():
        lo, hi = getattr(randomization, name)
        assert np.all((lo <= values) & (values <= hi)), name
        width = hi - lo
        assert np.all(values.min(axis=0) < lo + 0.05 * width), name
        assert np.all(values.max(axis=0) > hi - 0.05 * width), name
    for unknown, _ in samples:
        scale = unknown.viscous[1] / DEFAULT_FRICTION.viscous[1]  # one friction scale for the whole plant
        np.testing.assert_allclose(unknown.viscous, np.array(DEFAULT_FRICTION.viscous) * scale, rtol=1e-15)
        np.testing.assert_allclose(unknown.coulomb, np.array(DEFAULT_FRICTION.coulomb) * scale, rtol=1e-15)
        assert unknown.coulomb_velocity == DEFAULT_FRICTION.coulomb_velocity


def test_amplitude_frequency_and_phase_are_drawn_per_coordinate_and_the_onset_once():
    _, dist = draws(RANGES, 1)[0]
    assert len(set(dist.amplitude)) == len(set(dist.frequency)) == len(set(dist.phase)) == 3
    assert isinstance(dist.onset, float)  # one onset for all coordinates
    assert len(draws(RANGES, 1, n=5)[0][1].amplitude) == 5


def plant_of(conditions):
    """What the plant arrays must hold for drawn conditions (from the parameters, by hand)."""
    unknown, dist = conditions
    nominal = ChainModel.from_params(ChainParams())
    friction = np.array([unknown.viscous, unknown.coulomb, (unknown.coulomb_velocity,) * 3])
    rows = [np.broadcast_to(getattr(dist, f), 3) for f in ("amplitude", "frequency", "phase", "onset")]
    # the kernel's sign (the side of the plant equation) and time origin of the profile
    rows += [np.full(3, 1.0 if dist.side == "left" else -1.0),
             np.zeros(3) if dist.time_base == "absolute" else np.broadcast_to(dist.onset, 3)]
    # A = sum_i m_i c_ik c_il: scaling every mass scales A (the CoM coefficients depend on mass ratios only)
    coupling, inertia = unknown.mass_scale * nominal.coupling, unknown.inertia_scale * nominal.inertia
    return coupling, inertia, friction, np.array(rows)


def assert_plant_is(plant, i, conditions):
    coupling, inertia, friction, dist = plant_of(conditions)
    np.testing.assert_allclose(plant.coupling[i], coupling, rtol=1e-13)
    np.testing.assert_allclose(plant.inertia[i], inertia, rtol=1e-13)
    np.testing.assert_array_equal(plant.friction[i], friction)
    np.testing.assert_array_equal(plant.disturbance[i], dist)


def test_each_reset_draws_new_conditions_and_a_seed_repeats_them():
    env = FFSMTrackEnv(randomization=RANGES)
    env.reset(seed=3)
    first = env.episode_conditions
    assert_plant_is(env.plant, 0, first)
    seen = [first]
    for _ in range(4):  # no seed: the env's RNG carries on, every episode is new
        env.reset()
        assert env.episode_conditions not in seen
        assert_plant_is(env.plant, 0, env.episode_conditions)
        seen.append(env.episode_conditions)
    env.reset(seed=3)
    assert env.episode_conditions == first
    other = FFSMTrackEnv(randomization=RANGES)
    other.reset(seed=3)
    assert other.episode_conditions == first


def test_the_drawn_disturbance_is_the_one_applied():
    """The plant steps with the drawn disturbance: ``info["disturbance"]`` is ``d(t)`` of the draw."""
    env = FFSMTrackEnv(randomization=Randomization(onset=(0.0, 0.0)))
    env.reset(seed=8)
    dist = env.episode_conditions[1]
    assert isinstance(dist, Disturbance)
    for k in range(5):
        info = env.step(np.zeros(3, np.float32))[4]
        t = k * env.dt  # the disturbance at the start of the step
        np.testing.assert_allclose(info["disturbance"], disturbance_at(dist, t), rtol=1e-13, atol=1e-13)
    assert math.isfinite(dist.onset) and dist.onset == 0.0


def disturbance_at(dist, t):
    return np.array(dist.amplitude) * np.sin(np.array(dist.frequency) * t + np.array(dist.phase))


def test_each_sub_env_draws_its_own_conditions_and_redraws_at_its_reset():
    """Sub-env ``i`` of a batch seeded ``s`` draws what a single env seeded ``s + i`` draws, and they differ.

    Each sub-env steps with its own draw (its ``info["disturbance"]``); after an autoreset, a new one.
    """
    num, randomization = 4, Randomization(mass_scale=(0.7, 0.8), onset=(0.0, 0.0))
    vec = FFSMTrackVectorEnv(num, randomization=randomization, max_episode_steps=3)
    vec.reset(seed=20)
    first = list(vec.conditions)
    assert len(set(first)) == num
    for i in range(num):
        single = FFSMTrackEnv(randomization=randomization)
        single.reset(seed=20 + i)
        assert single.episode_conditions == first[i]
    info = vec.step(np.zeros((num, 3)))[4]
    for i in range(num):
        np.testing.assert_allclose(info["disturbance"][i], disturbance_at(first[i][1], 0.0), rtol=1e-13)
    for _ in range(3):  # 3 steps truncate every sub-env; the next step resets them (next-step autoreset)
        vec.step(np.zeros((num, 3)))
    second = list(vec.conditions)
    assert len(set(second)) == num and not set(first) & set(second)
    info = vec.step(np.zeros((num, 3)))[4]
    for i in range(num):
        np.testing.assert_allclose(info["disturbance"][i], disturbance_at(second[i][1], 0.0), rtol=1e-13)
