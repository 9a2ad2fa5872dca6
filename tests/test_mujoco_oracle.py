"""MuJoCo as an independent oracle of the reduced free-floating dynamics (:mod:`ffsm_gym.dynamics`).

MuJoCo simulates the full system with base translation (:mod:`oracles.mujoco_model`, with the tests); its
translation is eliminated by the Schur complement at zero linear momentum and compared with our ``M(q)`` and
``C(q, qdot) qdot``, then whole torque-driven rollouts are compared.

Tolerances are ``np.testing.assert_allclose`` style, ``|ours - mujoco| <= atol + rtol * |mujoco|``,
unless a test says otherwise.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from support import plant_rollout

from ffsm_gym import dynamics
from ffsm_gym.dynamics import ChainModel
from ffsm_gym.params import ChainParams

mujoco = pytest.importorskip("mujoco")
from oracles import mujoco_model as mm  # noqa: E402

CHAINS = {"no-payload": ChainParams(), "payload": ChainParams().with_payload()}
N_STATES = 25
DURATION = 1.0  # [s] of each rollout
Q0 = np.array([math.pi / 4, math.pi / 6, math.pi / 6])
QDOT0 = np.array([0.3, -0.5, 0.8])


def torque(t: float) -> np.ndarray:
    """The smooth test torque profile [N m] on base attitude, joint 1, joint 2."""
    return np.array([20.0 * math.sin(3.0 * t), -15.0 * math.cos(2.0 * t), 10.0 * math.sin(5.0 * t)])


def random_states(seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    return [(rng.uniform(-np.pi, np.pi, 3), rng.uniform(-2.0, 2.0, 3)) for _ in range(N_STATES)]


def rollout_ours(params: ChainParams, dt: float, integrator: str) -> tuple[np.ndarray, np.ndarray]:
    """Our plant (ideal, no disturbance) from ``(Q0, QDOT0)``: ``(q, qdot)`` at every step, ``(N+1, 3)``."""
    _, plant = dynamics.make_plant(params, None, None)
    return plant_rollout(plant, Q0, QDOT0, torque, dt, DURATION, integrator, record=True)


def rollout_mujoco(params: ChainParams, dt: float, integrator: str) -> dict[str, np.ndarray]:
    """MuJoCo's rollout from the same reduced state; per step: q, qdot, system CoM, body CoMs (xipos)."""
    model, data = mm.load_model(params, dt, integrator)
    mm.set_reduced_state(model, data, Q0, QDOT0)
    out: dict[str, list[np.ndarray]] = {"q": [], "qdot": [], "com": [], "xipos": []}
    steps = round(DURATION / dt)
    for k in range(steps + 1):
        if k:
            data.ctrl[:] = torque((k - 1) * dt)
            mujoco.mj_step(model, data)
            # After mj_step the derived quantities (xipos, subtree_com) belong to the step's last
            # evaluation (the last RK4 stage, or the start of an Euler step): recompute for this state.
            mujoco.mj_forward(model, data)
        q, qd = mm.reduced_state(data)
        out["q"].append(q)
        out["qdot"].append(qd)
        out["com"].append(data.subtree_com[1].copy())  # subtree of the base = the whole system
        out["xipos"].append(data.xipos[1:].copy())
    return {k: np.array(v) for k, v in out.items()}


@pytest.fixture(scope="module", params=list(CHAINS))
def chain(request: pytest.FixtureRequest) -> ChainParams:
    return CHAINS[request.param]


@pytest.fixture(scope="module")
def rk4_pair(chain: ChainParams) -> tuple[tuple[np.ndarray, np.ndarray], dict[str, np.ndarray]]:
    return rollout_ours(chain, 1e-3, "rk4"), rollout_mujoco(chain, 1e-3, "rk4")


# ------------------------------------------------------------------------------------------------
# (a) the reduced mass matrix, bias and accelerations at random states


def test_mjcf_structure(chain: ChainParams) -> None:
    model, _ = mm.load_model(chain, 0.002, "rk4")
    n_bodies = 1 + len(chain.links) + (chain.payload is not None)
    assert (model.nq, model.nv, model.nu, model.nbody) == (5, 5, 3, n_bodies + 1)
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert model.opt.timestep == 0.002
    assert np.all(model.opt.gravity == 0.0)
    assert not model.jnt_limited.any() and not model.actuator_ctrllimited.any()
    assert np.all(model.dof_damping == 0.0) and np.all(model.dof_armature == 0.0)
    assert np.all(model.geom_contype == 0) and np.all(model.geom_conaffinity == 0)
    assert np.allclose(model.body_mass[1:], ChainModel.from_params(chain).masses)
    euler, _ = mm.load_model(chain, 0.001, "euler")
    assert euler.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    with pytest.raises(ValueError, match="integrator"):
        mm.build_mjcf(chain, 0.001, "implicit")


def test_mass_matrix_and_bias_match_mujoco(chain: ChainParams) -> None:
    """``M(q)`` and ``C(q, qdot) qdot`` equal MuJoCo's reduced ones: rtol = atol = 1e-9 (SI units)."""
    ours = ChainModel.from_params(chain)
    model, data = mm.load_model(chain)
    worst_m = worst_b = 0.0
    for q, qd in random_states(1234):
        m_red, b_red = mm.reduced_dynamics(model, data, q, qd)
        np.testing.assert_allclose(ours.mass_matrix(q), m_red, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(ours.bias(q, qd), b_red, rtol=1e-9, atol=1e-9)
        worst_m = max(worst_m, np.abs(ours.mass_matrix(q) - m_red).max())
        worst_b = max(worst_b, np.abs(ours.bias(q, qd) - b_red).max())
        # The state MuJoCo was put in is the reduced one: CoM at the origin, zero linear momentum.
        assert np.abs(data.subtree_com[0]).max() < 1e-12
        mujoco.mj_subtreeVel(model, data)
        assert np.abs(data.subtree_linvel[0]).max() < 1e-12
    print(f"max |dM| = {worst_m:.2e} kg m^2, max |d(C qdot)| = {worst_b:.2e} N m")
    # Non-trivial states: the bias is not tiny and the coupling terms are really there.
    assert np.abs(b_red).max() > 1.0 and np.abs(m_red[0, 1:]).max() > 1.0


def test_forward_dynamics_matches_mujoco_qacc(chain: ChainParams) -> None:
    """With the motors driven, MuJoCo's ``qacc`` of the hinges equals our ``M^-1 (tau - C qdot)``."""
    ours = ChainModel.from_params(chain)
    model, data = mm.load_model(chain)
    rng = np.random.default_rng(99)
    for q, qd in random_states(4321):
        tau = rng.uniform(-100.0, 100.0, 3)
        data.ctrl[:] = tau
        mm.set_reduced_state(model, data, q, qd)
        np.testing.assert_allclose(ours.forward_dynamics(q, qd, tau), data.qacc[2:], rtol=1e-9, atol=1e-9)


# ------------------------------------------------------------------------------------------------
# (b) rollouts


def test_rk4_rollout_matches_mujoco_rk4(chain: ChainParams, rk4_pair) -> None:
    (q, qd), mj = rk4_pair
    err_q = np.abs(q - mj["q"]).max()
    err_qd = np.abs(qd - mj["qdot"]).max()
    print(f"RK4 dt=1 ms, 1 s: max |dq| = {err_q:.2e} rad, max |dqdot| = {err_qd:.2e} rad/s")
    # Round-off level, not truncation level: in CoM coordinates the hinge accelerations of the full
    # system do not depend on the translation at all, so both RK4s take the same stages.
    assert err_q < 1e-12 and err_qd < 1e-11
    # The motion is not trivial: every coordinate moves by a good fraction of a radian.
    assert np.ptp(q, axis=0).min() > 0.05


def test_euler_step_is_semi_implicit_in_mujoco(chain: ChainParams) -> None:
    """One MuJoCo ``Euler`` step is velocity first; its velocity update is exactly ours."""
    ours = ChainModel.from_params(chain)
    dt = 1e-3
    model, data = mm.load_model(chain, dt, "euler")
    for q, qd in random_states(7)[:5]:
        tau = torque(0.3)
        data.ctrl[:] = tau
        mm.set_reduced_state(model, data, q, qd)
        mujoco.mj_step(model, data)
        q_mj, qd_mj = mm.reduced_state(data)
        np.testing.assert_allclose(qd_mj, qd + dt * ours.forward_dynamics(q, qd, tau), rtol=0, atol=1e-12)
        np.testing.assert_allclose(q_mj, q + dt * qd_mj, rtol=0, atol=1e-12)  # semi-implicit
        _, plant = dynamics.make_plant(chain, None, None)
        q_ex, qd_ex = dynamics.step(plant, q[None], qd[None], tau[None], np.zeros(1), dt, "euler")
        np.testing.assert_allclose(qd_ex[0], qd_mj, rtol=0, atol=1e-12)
        np.testing.assert_allclose(q_ex[0], q + dt * qd, rtol=0, atol=1e-15)  # explicit: old rate


def test_euler_rollouts_agree_to_first_order(chain: ChainParams) -> None:
    """Our explicit Euler vs MuJoCo's semi-implicit Euler: the gap is O(dt), halving with dt."""
    ours = ChainModel.from_params(chain)
    errs = []
    for dt in (2e-3, 1e-3):
        q, _ = rollout_ours(chain, dt, "euler")
        mj = rollout_mujoco(chain, dt, "euler")
        errs.append(np.abs(q - mj["q"]).max())
    # Semi-implicit Euler on our model reproduces MuJoCo's rollout (dt = 1 ms) to round-off.
    q_si, qd_si = Q0.copy(), QDOT0.copy()
    worst = 0.0
    for k in range(round(DURATION / dt)):
        qd_si = qd_si + dt * ours.forward_dynamics(q_si, qd_si, torque(k * dt))
        q_si = q_si + dt * qd_si
        worst = max(worst, np.abs(q_si - mj["q"][k + 1]).max())
    print(f"semi-implicit Euler on our model vs MuJoCo Euler: max |dq| = {worst:.1e} rad")
    assert worst < 1e-11
    print(f"Euler, 1 s: max |dq| = {errs[0]:.3e} rad (dt 2 ms), {errs[1]:.3e} rad (dt 1 ms), "
          f"ratio {errs[0] / errs[1]:.3f}")
    assert errs[0] < 1e-2
    assert 1.8 < errs[0] / errs[1] < 2.2
    # ... and that gap is much larger than the RK4 one: it is the scheme, not the model.
    assert errs[1] > 1e-6


# ------------------------------------------------------------------------------------------------
# (c) the system CoM stays put and body positions agree


def test_system_com_fixed_and_body_positions(chain: ChainParams, rk4_pair) -> None:
    (q, _), mj = rk4_pair
    ours = ChainModel.from_params(chain)
    com_drift = np.abs(mj["com"] - mj["com"][0]).max()
    assert np.abs(mj["com"][0]).max() < 1e-12
    assert com_drift < 1e-11
    rel = mj["xipos"][:, :, :2] - mj["com"][:, None, :2]
    assert np.abs(mj["xipos"][:, :, 2]).max() == 0.0  # planar
    # Pure kinematics at MuJoCo's own angles, then along our own trajectory.
    kin = np.abs(ours.body_positions(mj["q"]) - rel).max()
    traj = np.abs(ours.body_positions(q) - rel).max()
    print(f"CoM drift {com_drift:.1e} m; body CoMs: {kin:.1e} m (MuJoCo q), {traj:.1e} m (our q)")
    assert kin < 1e-12 and traj < 1e-11
    assert np.ptp(rel, axis=0).max() > 0.1  # the bodies really moved


# ------------------------------------------------------------------------------------------------
# (d) reaction: driving joint 1 turns the base the other way


def test_joint_torque_turns_base_backwards(chain: ChainParams) -> None:
    dt, steps = 1e-3, 200
    tau = np.array([0.0, 50.0, 0.0])
    ours = ChainModel.from_params(chain)
    _, plant = dynamics.make_plant(chain, None, None)
    model, data = mm.load_model(chain, dt, "rk4")
    q, qd = np.zeros((1, 3)), np.zeros((1, 3))
    data.ctrl[:] = tau
    mm.set_reduced_state(model, data, q[0], qd[0])
    assert ours.forward_dynamics(q[0], qd[0], tau)[0] < 0.0 and data.qacc[2] < 0.0
    for _ in range(steps):
        q, qd = dynamics.step(plant, q, qd, tau[None], np.zeros(1), dt, "rk4")
        mujoco.mj_step(model, data)
    mujoco.mj_forward(model, data)
    q_mj, qd_mj = mm.reduced_state(data)
    for rates in (qd[0], qd_mj):
        assert rates[1] > 0.0 and rates[0] < -1e-3
    np.testing.assert_allclose(qd[0], qd_mj, rtol=0, atol=1e-12)
    np.testing.assert_allclose(q[0], q_mj, rtol=0, atol=1e-12)
    # No external torque on the attitude: the angular momentum about the CoM stays zero in both.
    mujoco.mj_subtreeVel(model, data)
    assert abs(data.subtree_angmom[1, 2]) < 1e-9
    assert abs(ours.angular_momentum(q[0], qd[0])) < 1e-9
