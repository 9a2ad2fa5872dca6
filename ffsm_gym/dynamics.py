"""Reduced free-floating dynamics of a planar chain: the one dynamics core of the project.

Base translation is eliminated exactly: the system starts at rest and only internal torques act, so
the linear momentum stays zero and the system centre of mass never moves (``shared/MODEL.md``
section 1). With absolute angles ``phi = S q`` (``S`` lower-triangular ones) and each body's CoM
relative to the system CoM written ``rho_i = sum_k c_ik u(phi_k)``, ``u(a) = (cos a, sin a)``, the
kinetic energy is ``1/2 phidot^T H phidot`` with

    H_kl = A_kl cos(phi_k - phi_l) + I_k delta_kl,   A_kl = sum_i m_i c_ik c_il,

and Lagrange's equations give ``M(q) qddot + C(q, qdot) qdot = tau`` with ``M = S^T H S`` and
``C qdot = S^T c``, ``c_k = sum_l A_kl sin(phi_k - phi_l) phidot_l^2``.

Every function works on a leading batch axis ``B``: states are ``(B, n)`` arrays, plant parameters
``(B, ...)`` arrays (:class:`PlantArrays`). The numerical kernels are compiled with numba; the single
environment calls them with ``B = 1`` and a batched environment with any ``B``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final, NamedTuple

import numba
import numpy as np

from ffsm_gym.params import ChainParams, Disturbance, UnknownDynamics

INTEGRATORS: Final = ("euler", "rk4")

#: Decorator of every compiled kernel of the project (cached on disk, no fast-math reordering).
jit = numba.njit(cache=True, fastmath=False, nogil=True)


# --------------------------------------------------------------------------------------------------
# Geometry: the constant coupling matrix A and per-angle inertias of a chain.


@dataclass(frozen=True, eq=False)
class ChainModel:
    """Kinematic and inertial constants of a :class:`ChainParams` chain, and its rigid-body dynamics.

    Attributes:
        params: the chain's parameters.
        coupling: ``A``, shape ``(n, n)`` [kg m^2].
        inertia: ``I_k``, summed inertia of the bodies turning with absolute angle ``k``, ``(n,)`` [kg m^2].
        masses: body masses, ``(n_bodies,)`` [kg]: base, links, then the payload if any.
        com_coefficients: ``c_ik``, ``(n_bodies, n)`` [m], so that ``rho_i = sum_k c_ik u(phi_k)``.
        joint_spans: ``e_k``, distance along body ``k`` from its inboard point to the next joint,
            ``(n,)`` [m] (the base's inboard point is its CoM; the last entry is the last link's length).
        base_coefficients: ``c_0k``, the base CoM coefficients, ``(n,)`` [m].
    """

    params: ChainParams
    coupling: np.ndarray
    inertia: np.ndarray
    masses: np.ndarray
    com_coefficients: np.ndarray
    joint_spans: np.ndarray

    @classmethod
    def from_params(cls, params: ChainParams) -> ChainModel:
        """Compute the chain constants of ``params`` (one time, in Python)."""
        n = params.n_dof
        spans = np.array([params.joint1_offset] + [b.length for b in params.links])
        bodies = [(params.base, 0, np.zeros(n))]
        for j, link in enumerate(params.links, start=1):
            offset = np.zeros(n)
            offset[:j] = spans[:j]
            offset[j] = params.com_fraction * link.length
            bodies.append((link, j, offset))
        if params.payload is not None:
            offset = np.zeros(n)
            offset[:n] = spans
            offset[n - 1] += params.payload_offset
            bodies.append((params.payload, n - 1, offset))
        masses = np.array([b.mass for b, _, _ in bodies])
        offsets = np.array([o for _, _, o in bodies])  # b_ik: CoM of body i from the base CoM
        coeffs = offsets - masses @ offsets / masses.sum()  # c_ik: relative to the system CoM
        inertia = np.zeros(n)
        for body, angle, _ in bodies:
            inertia[angle] += body.inertia
        coupling = (coeffs * masses[:, None]).T @ coeffs
        for arr in (coupling, inertia, masses, coeffs, spans):
            arr.setflags(write=False)
        return cls(params, coupling, inertia, masses, coeffs, spans)

    @property
    def n_dof(self) -> int:
        """Number of generalized coordinates."""
        return self.params.n_dof

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Return ``M(q)`` [kg m^2], shape ``(n, n)`` for ``q`` of shape ``(n,)``, or ``(B, n, n)``."""
        q2, squeeze = _as_batch(q, self.n_dof, "q")
        out = mass_matrix(_tile(self.coupling, len(q2)), _tile(self.inertia, len(q2)), q2)
        return out[0] if squeeze else out

    def bias(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """Return the Coriolis/centrifugal vector ``C(q, qdot) qdot`` [N m], shaped like ``q``."""
        q2, squeeze = _as_batch(q, self.n_dof, "q")
        qd2, _ = _as_batch(qdot, self.n_dof, "qdot")
        out = bias_force(_tile(self.coupling, len(q2)), q2, qd2)
        return out[0] if squeeze else out

    def forward_dynamics(self, q: np.ndarray, qdot: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Return ``qddot = M^-1 (tau - C qdot)`` [rad/s^2] for generalized force ``tau`` [N m]."""
        q2, squeeze = _as_batch(q, self.n_dof, "q")
        qd2, _ = _as_batch(qdot, self.n_dof, "qdot")
        tau2, _ = _as_batch(tau, self.n_dof, "tau")
        b = len(q2)
        out = accelerations(_tile(self.coupling, b), _tile(self.inertia, b), q2, qd2, tau2)
        return out[0] if squeeze else out

    def kinetic_energy(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """Return ``1/2 qdot^T M(q) qdot`` [J] (a float, or ``(B,)``)."""
        m = self.mass_matrix(q)
        return 0.5 * np.einsum("...i,...ij,...j->...", qdot, m, qdot)

    def angular_momentum(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """Return the total angular momentum about the system CoM [kg m^2/s]: ``(M qdot)_0``."""
        return (self.mass_matrix(q) @ np.asarray(qdot, dtype=float)[..., None])[..., 0, 0]

    def body_positions(self, q: np.ndarray) -> np.ndarray:
        """Return each body's CoM relative to the system CoM, ``(..., n_bodies, 2)`` [m]."""
        u = _unit_vectors(q)
        return np.einsum("ik,...kx->...ix", self.com_coefficients, u)

    def joint_positions(self, q: np.ndarray) -> np.ndarray:
        """Return base CoM, each joint and the tip, relative to the system CoM, ``(..., n + 1, 2)`` [m]."""
        u = _unit_vectors(q)
        base = self.body_positions(q)[..., 0, :]
        steps = self.joint_spans[:, None] * u
        return np.concatenate([base[..., None, :], base[..., None, :] + np.cumsum(steps, axis=-2)], -2)


def _unit_vectors(q: np.ndarray) -> np.ndarray:
    phi = np.cumsum(np.asarray(q, dtype=float), axis=-1)
    return np.stack([np.cos(phi), np.sin(phi)], axis=-1)


def _as_batch(x: np.ndarray, n: int, name: str) -> tuple[np.ndarray, bool]:
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim not in (1, 2) or arr.shape[-1] != n:
        raise ValueError(f"{name} must have shape ({n},) or (B, {n}), got {arr.shape}")
    return (arr[None, :], True) if arr.ndim == 1 else (np.ascontiguousarray(arr), False)


def _tile(a: np.ndarray, b: int) -> np.ndarray:
    return np.ascontiguousarray(np.broadcast_to(a, (b, *a.shape)))


# --------------------------------------------------------------------------------------------------
# The plant: the true chain plus what the controller does not know, as batched arrays.


class PlantArrays(NamedTuple):
    """Everything the integrator needs about ``B`` plants, as contiguous float64 arrays.

    Attributes:
        coupling: ``A`` of each plant, ``(B, n, n)`` [kg m^2].
        inertia: ``I_k`` of each plant, ``(B, n)`` [kg m^2].
        friction: rows viscous [N m s/rad], Coulomb [N m], Coulomb tanh scale [rad/s]; ``(B, 3, n)``.
        disturbance: rows amplitude [N m], frequency [rad/s], phase [rad], onset [s]; ``(B, 4, n)``.
    """

    coupling: np.ndarray
    inertia: np.ndarray
    friction: np.ndarray
    disturbance: np.ndarray

    @property
    def batch_size(self) -> int:
        """Number of plants ``B``."""
        return self.inertia.shape[0]


def make_plant(
    nominal: ChainParams,
    unknown: UnknownDynamics | None,
    disturbance: Disturbance | None,
) -> tuple[ChainModel, PlantArrays]:
    """Build the true plant of one environment (``B = 1``) from the nominal chain.

    Args:
        nominal: the chain the controllers know (payload included if the plant carries one).
        unknown: model mismatch and friction; ``None`` for the ideal plant (true = nominal).
        disturbance: the external torque profile; ``None`` for none.

    Returns:
        The true chain model and its :class:`PlantArrays`.

    Raises:
        ValueError: if a per-coordinate field does not have ``nominal.n_dof`` entries.
    """
    n = nominal.n_dof
    if unknown is None:
        true_params, friction = nominal, np.zeros((3, n))
        friction[2] = 1.0
    else:
        true_params = nominal.scaled(unknown.mass_scale, unknown.inertia_scale)
        for name in ("viscous", "coulomb"):
            if len(getattr(unknown, name)) != n:
                raise ValueError(
                    f"unknown_dynamics.{name} must have {n} entries, got {getattr(unknown, name)!r}"
                )
        friction = np.array([unknown.viscous, unknown.coulomb, (unknown.coulomb_velocity,) * n])
    dist = np.zeros((4, n)) if disturbance is None else disturbance.as_array(n)
    model = ChainModel.from_params(true_params)
    plant = PlantArrays(
        model.coupling[None].copy(), model.inertia[None].copy(), friction[None], dist[None]
    )
    return model, plant


def stack_plants(plants: list[PlantArrays]) -> PlantArrays:
    """Concatenate plants along the batch axis."""
    return PlantArrays(*(np.ascontiguousarray(np.concatenate(f)) for f in zip(*plants, strict=True)))


# --------------------------------------------------------------------------------------------------
# Compiled kernels (single system), then their batched drivers.


@jit
def _mass_and_bias(a, inertia, q, qdot, m_out, b_out):  # pragma: no cover - compiled
    """Fill ``m_out = M(q)`` and ``b_out = C(q, qdot) qdot`` for one system."""
    n = q.shape[0]
    cos_phi = np.empty(n)
    sin_phi = np.empty(n)
    phid = np.empty(n)
    phi = 0.0
    rate = 0.0
    for k in range(n):
        phi += q[k]
        rate += qdot[k]
        cos_phi[k] = np.cos(phi)
        sin_phi[k] = np.sin(phi)
        phid[k] = rate
    # H in phi coordinates, then M = S^T H S via suffix sums over rows and columns.
    c = np.zeros(n)
    for k in range(n):
        for p in range(n):
            cos_kp = cos_phi[k] * cos_phi[p] + sin_phi[k] * sin_phi[p]
            sin_kp = sin_phi[k] * cos_phi[p] - cos_phi[k] * sin_phi[p]
            m_out[k, p] = a[k, p] * cos_kp
            c[k] += a[k, p] * sin_kp * phid[p] * phid[p]
        m_out[k, k] += inertia[k]
    for k in range(n - 2, -1, -1):
        for p in range(n):
            m_out[k, p] += m_out[k + 1, p]
        c[k] += c[k + 1]
    for p in range(n - 2, -1, -1):
        for k in range(n):
            m_out[k, p] += m_out[k, p + 1]
    for k in range(n):
        b_out[k] = c[k]


@jit
def _solve_spd(m, rhs, out):  # pragma: no cover - compiled
    """Solve ``m x = rhs`` for symmetric positive definite ``m`` by Cholesky; ``m`` is overwritten."""
    n = rhs.shape[0]
    for j in range(n):
        s = m[j, j]
        for k in range(j):
            s -= m[j, k] * m[j, k]
        m[j, j] = np.sqrt(s)
        for i in range(j + 1, n):
            s = m[i, j]
            for k in range(j):
                s -= m[i, k] * m[j, k]
            m[i, j] = s / m[j, j]
    for i in range(n):
        s = rhs[i]
        for k in range(i):
            s -= m[i, k] * out[k]
        out[i] = s / m[i, i]
    for i in range(n - 1, -1, -1):
        s = out[i]
        for k in range(i + 1, n):
            s -= m[k, i] * out[k]
        out[i] = s / m[i, i]


@jit
def disturbance_into(dist, t, out):  # pragma: no cover - compiled
    """``out_j = A_j sin(w_j t + phase_j)`` if ``t >= onset_j`` else 0, for one plant."""
    for j in range(out.shape[0]):
        out[j] = dist[0, j] * np.sin(dist[1, j] * t + dist[2, j]) if t >= dist[3, j] else 0.0


@jit
def _accel(a, inertia, friction, dist, q, qdot, tau, t, m, b, f, out):  # pragma: no cover
    """Plant acceleration: ``M qddot = tau - C qdot - tau_friction(qdot) - d(t)``."""
    _mass_and_bias(a, inertia, q, qdot, m, b)
    disturbance_into(dist, t, f)
    for j in range(q.shape[0]):
        fric = friction[0, j] * qdot[j] + friction[1, j] * np.tanh(qdot[j] / friction[2, j])
        f[j] = tau[j] - b[j] - fric - f[j]
    _solve_spd(m, f, out)


@jit
def step_kernel(a, inertia, friction, dist, q, qdot, tau, t, dt, method):  # pragma: no cover
    """Advance every plant of the batch by one step with torque held (zero-order hold)."""
    nb, n = q.shape
    q_new = np.empty((nb, n))
    qd_new = np.empty((nb, n))
    m = np.empty((n, n))
    b = np.empty(n)
    f = np.empty(n)
    k1 = np.empty(n)
    for i in range(nb):
        _accel(a[i], inertia[i], friction[i], dist[i], q[i], qdot[i], tau[i], t[i], m, b, f, k1)
        if method == 0:  # explicit (forward) Euler, as in the paper
            for j in range(n):
                q_new[i, j] = q[i, j] + dt * qdot[i, j]
                qd_new[i, j] = qdot[i, j] + dt * k1[j]
        else:  # classical RK4 on (q, qdot)
            k2 = np.empty(n)
            k3 = np.empty(n)
            k4 = np.empty(n)
            qs = np.empty(n)
            vs = np.empty(n)
            v2 = np.empty(n)
            v3 = np.empty(n)
            for j in range(n):
                qs[j] = q[i, j] + 0.5 * dt * qdot[i, j]
                vs[j] = qdot[i, j] + 0.5 * dt * k1[j]
                v2[j] = vs[j]
            _accel(a[i], inertia[i], friction[i], dist[i], qs, vs, tau[i], t[i] + 0.5 * dt, m, b, f, k2)
            for j in range(n):
                qs[j] = q[i, j] + 0.5 * dt * v2[j]
                vs[j] = qdot[i, j] + 0.5 * dt * k2[j]
                v3[j] = vs[j]
            _accel(a[i], inertia[i], friction[i], dist[i], qs, vs, tau[i], t[i] + 0.5 * dt, m, b, f, k3)
            for j in range(n):
                qs[j] = q[i, j] + dt * v3[j]
                vs[j] = qdot[i, j] + dt * k3[j]
            _accel(a[i], inertia[i], friction[i], dist[i], qs, vs, tau[i], t[i] + dt, m, b, f, k4)
            for j in range(n):
                q_new[i, j] = q[i, j] + dt / 6.0 * (qdot[i, j] + 2.0 * v2[j] + 2.0 * v3[j] + vs[j])
                qd_new[i, j] = qdot[i, j] + dt / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
    return q_new, qd_new


@jit
def mass_matrix(coupling, inertia, q):  # pragma: no cover - compiled
    """Return ``M(q)`` [kg m^2], ``(B, n, n)``; shapes: coupling ``(B, n, n)``, inertia and q ``(B, n)``."""
    nb, n = q.shape
    out = np.empty((nb, n, n))
    b = np.empty(n)
    for i in range(nb):
        _mass_and_bias(coupling[i], inertia[i], q[i], q[i], out[i], b)
    return out


@jit
def bias_force(coupling, q, qdot):  # pragma: no cover - compiled
    """Return ``C(q, qdot) qdot`` [N m], ``(B, n)`` (inertias do not enter it)."""
    nb, n = q.shape
    out = np.empty((nb, n))
    m = np.empty((n, n))
    zero = np.zeros(n)
    for i in range(nb):
        _mass_and_bias(coupling[i], zero, q[i], qdot[i], m, out[i])
    return out


@jit
def accelerations(coupling, inertia, q, qdot, tau):  # pragma: no cover - compiled
    """Return ``M^-1 (tau - C qdot)`` [rad/s^2], ``(B, n)``: rigid-body forward dynamics."""
    nb, n = q.shape
    out = np.empty((nb, n))
    m = np.empty((n, n))
    b = np.empty(n)
    f = np.empty(n)
    for i in range(nb):
        _mass_and_bias(coupling[i], inertia[i], q[i], qdot[i], m, b)
        for j in range(n):
            f[j] = tau[i, j] - b[j]
        _solve_spd(m, f, out[i])
    return out


@jit
def disturbance_torque(dist, t):  # pragma: no cover - compiled
    """Return the disturbance ``d(t)`` [N m], ``(B, n)``, for ``dist (B, 4, n)`` and ``t (B,)`` [s]."""
    nb, _, n = dist.shape
    out = np.empty((nb, n))
    for i in range(nb):
        disturbance_into(dist[i], t[i], out[i])
    return out


def step(
    plant: PlantArrays,
    q: np.ndarray,
    qdot: np.ndarray,
    tau: np.ndarray,
    t: np.ndarray,
    dt: float,
    integrator: str = "euler",
) -> tuple[np.ndarray, np.ndarray]:
    """Advance ``B`` plants by ``dt`` [s] with the applied torque ``tau`` [N m] held over the step.

    Args:
        plant: the plants' parameters.
        q: angles [rad], ``(B, n)``.
        qdot: rates [rad/s], ``(B, n)``.
        tau: applied (already saturated) torque [N m], ``(B, n)``.
        t: each plant's time at the start of the step [s], ``(B,)``.
        dt: step [s].
        integrator: ``"euler"`` (explicit forward Euler, the paper's) or ``"rk4"``.

    Returns:
        New ``(q, qdot)``, fresh arrays of shape ``(B, n)``.
    """
    return step_kernel(*plant, q, qdot, tau, t, dt, INTEGRATORS.index(integrator))
