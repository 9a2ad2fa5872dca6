"""Tests for the sliding-mode controllers of baselines (shared/MODEL.md section 5).

Layers: each control law against a torque computed by hand (numpy, in the test) from the nominal
model's ``M(q)`` and ``C(q, qdot) qdot``; the memories (TD surface recursion, GL history) and their
resets; gains, presets and validation; the batch contract of ``predict``; closed-loop stability on
the ideal plant.

Closed-loop bounds were set from measurements (20 s, ideal plant, paper-high gains, explicit Euler
at 1 ms, final max_j |e_j|): time-varying TD-LnSMC 2.4e-5, LnSMC 4.3e-5, LSMC 6.8e-5 rad (a residual
of the 1 ms zero-order hold); constant set-point <= 4e-8 rad. FOSMC with the full GL memory
converges slowly (power-law tail of the fractional surface): 9.4e-3 rad (time-varying) and
1.4e-2 rad (constant); with a 2 s window, 7.9e-5 and 1.0e-7 rad. Bounds carry a margin of >= 3x.
"""

import math

import gymnasium as gym
import numpy as np
import pytest

import ffsm_gym  # noqa: F401 - registers FFSMTrack-v0
from baselines import CONTROLLERS, make_controller
from baselines.controllers import FOSMC, FOSMC_DEFAULT_MEMORY, LSMC, LnSMC, TDLnSMC
from baselines.gains import PRESETS, FOSMCGains, LnSMCGains, LSMCGains, TDLnSMCGains
from baselines.surfaces import LogarithmicSurface, TimeDelaySurface
from ffsm_lab.rollout import run_episodes

N = 3
DT = 1e-3
LIMIT = 500.0


@pytest.fixture(scope="module")
def env():
    e = gym.make("FFSMTrack-v0", unknown_dynamics=None, disturbance=None)
    yield e
    e.close()


@pytest.fixture(scope="module")
def model(env):
    return env.unwrapped.nominal_model


def make_obs(q, qdot, qr, qr_dot, qr_ddot, t=0.0):
    return np.concatenate([q, qdot, qr, qr_dot, qr_ddot, [t]]).astype(np.float64)


# A state near the reference, so that no torque saturates with the paper-high gains.
Q = np.array([0.71, 0.55, 0.47])
QDOT = np.array([0.12, -0.31, 0.22])
QR = np.array([0.75, 0.52, 0.5])
QR_DOT = np.array([0.1, -0.25, 0.3])
QR_DDOT = np.array([-0.2, 0.4, 0.15])
OBS = make_obs(Q, QDOT, QR, QR_DOT, QR_DDOT)
E, EDOT = Q - QR, QDOT - QR_DOT


def law(model, v, q=Q, qdot=QDOT):
    """Return tau = M(q) v + C(q, qdot) qdot and its action tau / limit (unclipped: the env saturates)."""
    tau = model.mass_matrix(q) @ v + model.bias(q, qdot)
    return tau, tau / LIMIT


def log_surface(e, edot, g):
    return g.beta * np.log(g.k1 * np.abs(e) + 1) * np.sign(e) + g.k2 * e + edot


def log_equivalent(e, edot, g):
    return g.beta * g.k1 * edot / (g.k1 * np.abs(e) + 1) + g.k2 * edot


# ---------------------------------------------------------------------------------------------
# Control laws against hand-computed torques.


def test_lsmc_torque_by_hand(env, model):
    g = LSMCGains.preset()
    s = EDOT + g.k1 * E
    tau, expected = law(model, QR_DDOT - g.k1 * EDOT - g.k2 * s)
    assert np.abs(tau).max() < LIMIT
    action, state = LSMC.from_env(env).predict(OBS)
    assert state is None and action.dtype == np.float32 and action.shape == (N,)
    np.testing.assert_allclose(action, expected, rtol=1e-6, atol=1e-7)


def test_lnsmc_torque_by_hand(env, model):
    g = LnSMCGains.preset()
    s = log_surface(E, EDOT, g)
    tau, expected = law(model, QR_DDOT - g.beta * g.k1 * EDOT / (g.k1 * np.abs(E) + 1) - g.k2 * EDOT
                        - g.k3 * s)
    assert np.abs(tau).max() < LIMIT
    action, _ = LnSMC.from_env(env).predict(OBS)
    np.testing.assert_allclose(action, expected, rtol=1e-6, atol=1e-7)


def test_tdlnsmc_torque_by_hand_over_steps(env, model):
    """S_k = S0_k + k4 S_{k-1} with S_{-1} = 0, then the LnSMC law with S_k."""
    g = TDLnSMCGains.preset()
    ctrl = TDLnSMC.from_env(env)
    rng = np.random.default_rng(0)
    s_prev = np.zeros(N)
    for k in range(4):
        q = Q + 0.01 * rng.normal(size=N)
        qdot = QDOT + 0.01 * rng.normal(size=N)
        e, edot = q - QR, qdot - QR_DOT
        s = log_surface(e, edot, g) + g.k4 * s_prev
        _, expected = law(model, QR_DDOT - log_equivalent(e, edot, g) - g.k3 * s, q, qdot)
        action, _ = ctrl.predict(make_obs(q, qdot, QR, QR_DOT, QR_DDOT, k * DT))
        np.testing.assert_allclose(action, expected, rtol=1e-6, atol=1e-7, err_msg=f"step {k}")
        s_prev = s


def test_fosmc_torque_by_hand_over_two_steps(env, model):
    """GL sums at dt: I^a e_k = h^a sum w^(-a)_j e_{k-j}, D^(1-a) e_k = h^(a-1) sum w^(1-a)_j e_{k-j}."""
    g = FOSMCGains.preset()
    a, h = g.alpha, DT
    ctrl = FOSMC.from_env(env)
    q1 = Q + np.array([0.002, -0.001, 0.003])
    qdot1 = QDOT + np.array([0.01, 0.02, -0.01])
    e0, e1 = E, q1 - QR
    # first sample: only w_0 = 1 enters
    integral, derivative = h**a * e0, h ** (a - 1) * e0
    s = EDOT + g.k2 * integral + g.k1 * e0
    tau, expected = law(model, QR_DDOT - g.k2 * derivative - g.k1 * EDOT - g.k3 * s)
    np.testing.assert_allclose(ctrl.predict(OBS)[0], expected, rtol=1e-6, atol=1e-7)
    # second sample: w_1 = 1 - (order + 1) = -order, i.e. a for I^a and a - 1 for D^(1-a)
    edot1 = qdot1 - QR_DOT
    integral = h**a * (e1 + a * e0)
    derivative = h ** (a - 1) * (e1 + (a - 1) * e0)
    s = edot1 + g.k2 * integral + g.k1 * e1
    _, expected = law(model, QR_DDOT - g.k2 * derivative - g.k1 * edot1 - g.k3 * s, q1, qdot1)
    action, _ = ctrl.predict(make_obs(q1, qdot1, QR, QR_DOT, QR_DDOT, DT))
    np.testing.assert_allclose(action, expected, rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_large_error_commands_beyond_the_limit_and_the_env_saturates(env, model, name):
    q = Q + np.array([3.0, -3.0, 3.0])
    action, _ = make_controller(name, env).predict(make_obs(q, QDOT, QR, QR_DOT, QR_DDOT))
    assert np.abs(action).max() > 1.0  # the controller does not clip ...
    env.reset(options={"q": q, "qdot": QDOT})
    info = env.step(action)[4]  # ... the plant does, once, and says so
    assert info["saturated"].any()
    np.testing.assert_array_equal(info["tau"], np.clip(info["tau_command"], -LIMIT, LIMIT))
    if name == "lsmc":  # by hand: tau / limit, joint by joint
        g = LSMCGains.preset()
        e = q - QR
        tau, expected = law(model, QR_DDOT - g.k1 * EDOT - g.k2 * (EDOT + g.k1 * e), q)
        assert np.abs(tau).max() > LIMIT
        np.testing.assert_allclose(action, expected, rtol=1e-6, atol=1e-7)


def test_controller_uses_the_nominal_model_and_env_constants():
    env = gym.make("FFSMTrack-v0", payload=True, torque_limit=300.0)
    ctrl = make_controller("lnsmc", env)
    assert ctrl.nominal_model is env.unwrapped.nominal_model
    assert ctrl.nominal_model.params.payload is None
    np.testing.assert_array_equal(ctrl.torque_limit, [300.0] * N)
    assert ctrl.dt == env.unwrapped.dt


# ---------------------------------------------------------------------------------------------
# Memories and their resets.


def test_time_delay_surface_recursion():
    g = TDLnSMCGains.preset()
    surface = TimeDelaySurface(LogarithmicSurface(g.beta, g.k1, g.k2), g.k4)
    rng = np.random.default_rng(4)
    errors = rng.normal(scale=0.1, size=(5, 2, 2, N))  # steps, (e, edot), B, n
    s_prev = np.zeros((2, N))
    for e, edot in errors:
        s, a_eq = surface.evaluate(e, edot)
        s0 = log_surface(e, edot, g)
        np.testing.assert_allclose(s, s0 + g.k4 * s_prev, rtol=1e-13)
        np.testing.assert_allclose(a_eq, log_equivalent(e, edot, g), rtol=1e-13)
        s_prev = s
    # episode start of element 1 only: its S_{k-1} is zero again, element 0 keeps its memory
    surface.reset(np.array([False, True]))
    e, edot = errors[0]
    s, _ = surface.evaluate(e, edot)
    s0 = log_surface(e, edot, g)
    np.testing.assert_allclose(s[0], s0[0] + g.k4 * s_prev[0], rtol=1e-13)
    np.testing.assert_allclose(s[1], s0[1], rtol=1e-13)
    surface.reset()
    np.testing.assert_allclose(surface.evaluate(e, edot).s, s0, rtol=1e-13)


@pytest.mark.parametrize("name", ["tdlnsmc", "fosmc"])
def test_reset_and_episode_start_clear_the_memory(env, name):
    obs2 = make_obs(Q + 0.01, QDOT, QR, QR_DOT, QR_DDOT, DT)
    fresh = make_controller(name, env)
    first, _ = fresh.predict(OBS)
    ctrl = make_controller(name, env)
    ctrl.predict(obs2)
    with_memory, _ = ctrl.predict(OBS)
    assert not np.allclose(with_memory, first)  # the memory matters
    ctrl.reset()
    np.testing.assert_array_equal(ctrl.predict(OBS)[0], first)
    ctrl.predict(obs2)
    np.testing.assert_array_equal(ctrl.predict(OBS, episode_start=np.array([True]))[0], first)
    # a batch: only the flagged element restarts
    ctrl = make_controller(name, env)
    ctrl.predict(np.stack([obs2, obs2]))
    both, _ = ctrl.predict(np.stack([OBS, OBS]), episode_start=np.array([False, True]))
    np.testing.assert_array_equal(both[0], with_memory)
    np.testing.assert_array_equal(both[1], first)


def test_memoryless_controllers_ignore_history(env):
    for name in ("lnsmc", "lsmc"):
        ctrl = make_controller(name, env)
        first, _ = ctrl.predict(OBS)
        ctrl.predict(make_obs(Q + 0.3, QDOT, QR, QR_DOT, QR_DDOT))
        np.testing.assert_array_equal(ctrl.predict(OBS)[0], first)


# ---------------------------------------------------------------------------------------------
# The batch contract of predict.


@pytest.mark.parametrize("name", list(CONTROLLERS))
def test_batch_predict_equals_per_element_predict(env, name):
    rng = np.random.default_rng(5)
    batch, steps = 4, 6
    base = np.tile(OBS, (batch, 1))
    batched = make_controller(name, env, memory=8) if name == "fosmc" else make_controller(name, env)
    singles = [make_controller(name, env, **({"memory": 8} if name == "fosmc" else {}))
               for _ in range(batch)]
    for k in range(steps):
        obs = base + rng.normal(scale=0.05, size=base.shape)
        obs[:, -1] = k * DT
        start = np.zeros(batch, dtype=bool)
        if k == 3:
            start[2] = True  # element 2 starts a new episode mid-way
        actions, state = batched.predict(obs.astype(np.float32), episode_start=start)
        assert state is None and actions.shape == (batch, N) and actions.dtype == np.float32
        for i, single in enumerate(singles):
            expected, _ = single.predict(obs[i].astype(np.float32), episode_start=start[i:i + 1])
            np.testing.assert_array_equal(actions[i], expected, err_msg=f"step {k}, element {i}")


def test_predict_shape_errors(env):
    ctrl = make_controller("tdlnsmc", env)
    with pytest.raises(ValueError, match="entries"):
        ctrl.predict(np.zeros(5))
    with pytest.raises(ValueError, match="episode_start"):
        ctrl.predict(np.stack([OBS, OBS]), episode_start=np.array([True, False, True]))
    ctrl.reset()
    ctrl.predict(np.stack([OBS, OBS]))
    with pytest.raises(ValueError, match="reset"):
        ctrl.predict(OBS)  # the batch size changed without a reset
    ctrl.reset()
    assert ctrl.predict(OBS)[0].shape == (N,)


# ---------------------------------------------------------------------------------------------
# Gains: presets, overrides, validation.


def test_presets_are_the_paper_tables():
    assert PRESETS == ("paper-high", "paper-low")
    assert TDLnSMCGains.preset().as_dict() == {"k1": 12.445, "k2": 0.485, "k3": 11.165, "k4": 0.86,
                                               "beta": 0.925}
    assert TDLnSMCGains.preset("paper-low").as_dict() == {"k1": 0.7, "k2": 0.7, "k3": 0.7, "k4": 0.6,
                                                          "beta": 0.925}
    assert LnSMCGains.preset().as_dict() == {"k1": 12.445, "k2": 0.485, "k3": 11.165, "beta": 0.925}
    assert LnSMCGains.preset("paper-low").as_dict() == {"k1": 0.7, "k2": 0.7, "k3": 0.7, "beta": 0.925}
    assert LSMCGains.preset().as_dict() == {"k1": 4.84, "k2": 14.89}
    assert LSMCGains.preset("paper-low").as_dict() == {"k1": 1.0, "k2": 1.0}
    assert FOSMCGains.preset().as_dict() == {"k1": 4.84, "k2": 14.89, "k3": 0.3, "alpha": 0.4}
    assert FOSMCGains.preset("paper-low").as_dict() == {"k1": 1.0, "k2": 1.0, "k3": 0.11, "alpha": 0.6}


def test_make_controller_presets_and_overrides(env):
    ctrl = make_controller("tdlnsmc", env, "paper-low", k4=0.2, k3=2)
    assert isinstance(ctrl, TDLnSMC)
    assert ctrl.gains == TDLnSMCGains(k1=0.7, k2=0.7, k3=2.0, k4=0.2, beta=0.925)
    assert ctrl.k_reach == 2.0
    assert make_controller("lsmc", env).k_reach == 14.89  # LSMC's reaching gain is k2
    fosmc = make_controller("fosmc", env)
    assert fosmc.memory == env.unwrapped.max_steps == FOSMC_DEFAULT_MEMORY
    assert make_controller("fosmc", env, memory=2000, alpha=0.5).memory == 2000
    with pytest.raises(AttributeError):
        ctrl.gains.k1 = 1.0  # frozen


def test_unknown_names_list_the_valid_ones(env):
    with pytest.raises(ValueError, match="pid") as info:
        make_controller("pid", env)
    assert all(repr(name) in str(info.value) for name in CONTROLLERS)
    with pytest.raises(ValueError, match=r"paper-high.*paper-low"):
        make_controller("lsmc", env, preset="paper-medium")
    with pytest.raises(ValueError, match=r"\['k4'\].*valid gains: \['k1', 'k2'\]"):
        make_controller("lsmc", env, k4=0.5)
    with pytest.raises(ValueError, match="memory"):
        make_controller("lnsmc", env, memory=100)  # only FOSMC has a memory length


@pytest.mark.parametrize("cls, gain, value", [
    (LSMCGains, "k1", 0.0), (LSMCGains, "k2", -1.0),
    (LnSMCGains, "beta", 0.0), (LnSMCGains, "k3", -0.5), (LnSMCGains, "k1", math.nan),
    (TDLnSMCGains, "k4", 1.0), (TDLnSMCGains, "k4", -0.1), (TDLnSMCGains, "k2", 0.0),
    (FOSMCGains, "alpha", 0.0), (FOSMCGains, "alpha", 1.0), (FOSMCGains, "k3", 0.0),
    (FOSMCGains, "k2", math.inf), (FOSMCGains, "k1", "abc"), (LSMCGains, "k1", True),
])
def test_invalid_gains_raise_naming_the_gain_and_value(cls, gain, value):
    with pytest.raises(ValueError, match=rf"{cls.__name__}\.{gain} .*{value!r}"):
        cls.preset(**{gain: value})


def test_k4_zero_is_lnsmc(env):
    td, _ = make_controller("tdlnsmc", env, k4=0.0).predict(OBS)
    ln, _ = make_controller("lnsmc", env).predict(OBS)
    np.testing.assert_array_equal(td, ln)


def test_wrong_gains_type_is_rejected(model):
    with pytest.raises(ValueError, match="LSMCGains"):
        LSMC(model, DT, LIMIT, LnSMCGains.preset())


# ---------------------------------------------------------------------------------------------
# Closed loop on the ideal plant (unknown_dynamics=None, disturbance=None), paper-high gains, 20 s.

FINAL_BOUND = {  # [rad] on max_j |e_j(20 s)|; measured values in the module docstring
    ("time-varying", "tdlnsmc"): 3e-4, ("time-varying", "lnsmc"): 3e-4, ("time-varying", "lsmc"): 3e-4,
    ("time-varying", "fosmc"): 3e-2,
    ("constant", "tdlnsmc"): 1e-6, ("constant", "lnsmc"): 1e-6, ("constant", "lsmc"): 1e-6,
    ("constant", "fosmc"): 5e-2,
    # on the ideal plant without disturbance the time-delay estimate is only the one-step O(dt) term
    ("time-varying", "tdlnsmc-tde"): 3e-4, ("constant", "tdlnsmc-tde"): 1e-6,
}


def rollout(name, env_kwargs, **overrides):
    """One recorded 20 s episode of controller ``name`` (the project's one recorder)."""
    result = run_episodes(lambda venv: make_controller(name, venv, **overrides), env_kwargs, 1, seed=0,
                          progress=False)
    return result.trajectories[0]


@pytest.mark.parametrize("scenario", ["time-varying", "constant"])
@pytest.mark.parametrize("name", ["tdlnsmc", "lnsmc", "lsmc", "fosmc", "tdlnsmc-tde"])
def test_stabilizes_the_ideal_plant(scenario, name):
    episode = rollout(name, {"scenario": scenario, "unknown_dynamics": None, "disturbance": None})
    assert not episode.diverged
    assert len(episode.t) == 20_001 and episode.t[-1] == pytest.approx(20.0)
    assert np.isfinite(episode.error).all()
    final = np.abs(episode.error[-1]).max()
    assert final < FINAL_BOUND[scenario, name]
    # no late growth: the last second stays within the bound too
    assert np.abs(episode.error[-1000:]).max() < FINAL_BOUND[scenario, name]


def test_short_gl_window_forgets_and_converges_fast():
    """A 2 s GL window turns FOSMC's power-law tail into fast convergence (measured 1.0e-7 rad)."""
    episode = rollout("fosmc", {"scenario": "constant", "unknown_dynamics": None, "disturbance": None},
                      memory=2000)
    assert np.abs(episode.error[-1]).max() < 1e-5
