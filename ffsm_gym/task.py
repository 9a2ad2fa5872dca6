"""The tracking task on top of the dynamics: observation layout, reward terms, termination.

Batched functions (leading axis ``B``) shared by the single and the batched environment, so that the
task is defined once.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final, NamedTuple

import numpy as np

from ffsm_gym.dynamics import disturbance_into, jit, step_kernel
from ffsm_gym.params import check_nonnegative, check_positive
from ffsm_gym.scenarios import reference_into

#: Names of the reward terms, in the order of the ``terms`` array of :func:`task_step`.
REWARD_TERMS: Final = ("reward_tracking", "reward_torque")

#: Observation fields in order, each ``n`` wide except ``t`` (1 wide).
OBS_FIELDS: Final = ("q", "qdot", "qr", "qr_dot", "qr_ddot", "t")


def obs_size(n: int) -> int:
    """Length of the observation vector for ``n`` coordinates: ``5 n + 1``."""
    return 5 * n + 1


def obs_slices(n: int) -> dict[str, slice]:
    """Map each observation field name to its slice in the observation vector."""
    return {name: slice(i * n, (i + 1) * n) if name != "t" else slice(5 * n, 5 * n + 1)
            for i, name in enumerate(OBS_FIELDS)}


class Observation(NamedTuple):
    """An observation split into its fields (each ``(..., n)``, ``t`` is ``(...,)``)."""

    q: np.ndarray  #: measured angles [rad]
    qdot: np.ndarray  #: measured rates [rad/s]
    qr: np.ndarray  #: reference angles [rad]
    qr_dot: np.ndarray  #: reference rates [rad/s]
    qr_ddot: np.ndarray  #: reference accelerations [rad/s^2]
    t: np.ndarray  #: time [s]


def split_observation(obs: np.ndarray, n: int) -> Observation:
    """Split an observation ``(..., 5 n + 1)`` into float64 fields.

    Raises:
        ValueError: if the last axis does not have ``5 n + 1`` entries.
    """
    obs = np.asarray(obs, dtype=np.float64)
    if obs.shape[-1:] != (obs_size(n),):
        raise ValueError(f"observation must have {obs_size(n)} entries on its last axis, got {obs.shape}")
    parts = [obs[..., i * n:(i + 1) * n] for i in range(5)]
    return Observation(*parts, obs[..., 5 * n])


@dataclass(frozen=True)
class RewardWeights:
    """Weights of the reward terms; the reward is their weighted sum, each term <= 0.

    ``tracking = -w_tracking * sum_j e_j^2 * dt`` (the ISE integrand, rad^2 s) and
    ``torque = -w_torque * sum_j (tau_j / tau_max_j)^2 * dt`` (normalized effort, s).
    """

    tracking: float = 1.0  #: [1/(rad^2 s)]
    torque: float = 1e-3  #: [1/s]

    def __post_init__(self) -> None:
        for name in ("tracking", "torque"):
            object.__setattr__(self, name, check_nonnegative(f"reward_weights.{name}", getattr(self, name)))

    def as_array(self) -> np.ndarray:
        """Return the weights in :data:`REWARD_TERMS` order."""
        return np.array([self.tracking, self.torque])


@dataclass(frozen=True)
class DivergenceBounds:
    """The state bound whose violation terminates an episode (the closed loop has diverged)."""

    max_rate: float = 50.0  #: [rad/s] on every |qdot_j|
    max_angle: float = 100.0  #: [rad] on every |q_j| (about 16 turns)

    def __post_init__(self) -> None:
        for name in ("max_rate", "max_angle"):
            object.__setattr__(self, name, check_positive(f"divergence.{name}", getattr(self, name)))

    def as_array(self) -> np.ndarray:
        """Return ``[max_rate, max_angle]``."""
        return np.array([self.max_rate, self.max_angle])




class StepResult(NamedTuple):
    """Outputs of :func:`task_step` for ``B`` environments."""

    q: np.ndarray  #: true angles after the step [rad], ``(B, n)``
    qdot: np.ndarray  #: true rates after the step [rad/s], ``(B, n)``
    obs: np.ndarray  #: observations after the step, float32 ``(B, 5 n + 1)``
    tau: np.ndarray  #: applied (saturated) torque [N m], ``(B, n)``
    tau_command: np.ndarray  #: commanded torque before saturation [N m], ``(B, n)``
    disturbance: np.ndarray  #: disturbance torque over the step [N m], ``(B, n)``
    saturated: np.ndarray  #: whether each torque was clipped, bool ``(B, n)``
    terms: np.ndarray  #: reward terms in :data:`REWARD_TERMS` order, ``(B, 2)``
    diverged: np.ndarray  #: state non-finite or out of bounds after the step, bool ``(B,)``


@jit
def _observe_into(ref, q, qdot, t, noise, out):  # pragma: no cover - compiled
    """Write one observation ``[q + noise, qdot + noise, qr, qr_dot, qr_ddot, t]`` into ``out``."""
    n = q.shape[0]
    for j in range(n):
        out[j] = q[j] + noise[0, j]
        out[n + j] = qdot[j] + noise[1, j]
    reference_into(ref, t, out[2 * n:5 * n].reshape(3, n))
    out[5 * n] = t


@jit
def observe(ref, q, qdot, t, noise):  # pragma: no cover - compiled
    """Return float32 observations ``(B, 5 n + 1)``.

    Args:
        ref: sinusoidal reference rows (see :func:`ffsm_gym.scenarios.reference`), ``(B, 4, n)``.
        q: true angles [rad], ``(B, n)``.
        qdot: true rates [rad/s], ``(B, n)``.
        t: time [s], ``(B,)``.
        noise: measurement noise added to ``q`` and ``qdot``, ``(B, 2, n)``.
    """
    nb, n = q.shape
    out = np.empty((nb, 5 * n + 1), dtype=np.float32)
    row = np.empty(5 * n + 1)
    for i in range(nb):
        _observe_into(ref[i], q[i], qdot[i], t[i], noise[i], row)
        out[i] = row
    return out


@jit
def task_step(plant_coupling, plant_inertia, plant_friction, plant_disturbance, ref, tau_max,
              q, qdot, action, t, dt, method, weights, bounds, noise):  # pragma: no cover - compiled
    """Saturate, integrate one step, observe, score and check ``B`` environments at once.

    Args:
        plant_coupling: :attr:`ffsm_gym.dynamics.PlantArrays.coupling`.
        plant_inertia: :attr:`ffsm_gym.dynamics.PlantArrays.inertia`.
        plant_friction: :attr:`ffsm_gym.dynamics.PlantArrays.friction`.
        plant_disturbance: :attr:`ffsm_gym.dynamics.PlantArrays.disturbance`.
        ref: reference rows ``(B, 4, n)``.
        tau_max: saturation level [N m], ``(n,)``.
        q: angles before the step [rad], ``(B, n)``.
        qdot: rates before the step [rad/s], ``(B, n)``.
        action: normalized torque command, ``(B, n)``.
        t: time at the start of the step [s], ``(B,)``.
        dt: step [s].
        method: 0 explicit Euler, 1 RK4.
        weights: reward weights ``(2,)``.
        bounds: ``[max_rate, max_angle]``.
        noise: measurement noise on the new observation, ``(B, 2, n)``.

    Returns:
        The fields of :class:`StepResult`, in order.
    """
    nb, n = q.shape
    tau_cmd = np.empty((nb, n))
    tau = np.empty((nb, n))
    sat = np.empty((nb, n), dtype=np.bool_)
    dist = np.empty((nb, n))
    for i in range(nb):
        for j in range(n):
            tau_cmd[i, j] = action[i, j] * tau_max[j]
            tau[i, j] = min(max(tau_cmd[i, j], -tau_max[j]), tau_max[j])  # the actuator saturation
            sat[i, j] = abs(tau_cmd[i, j]) > tau_max[j]
        disturbance_into(plant_disturbance[i], t[i], dist[i])
    q_new, qd_new = step_kernel(plant_coupling, plant_inertia, plant_friction, plant_disturbance,
                                 q, qdot, tau, t, dt, method)
    obs = np.empty((nb, 5 * n + 1), dtype=np.float32)
    row = np.empty(5 * n + 1)
    terms = np.zeros((nb, 2))
    bad = np.zeros(nb, dtype=np.bool_)
    for i in range(nb):
        _observe_into(ref[i], q_new[i], qd_new[i], t[i] + dt, noise[i], row)
        obs[i] = row
        for j in range(n):
            e = q_new[i, j] - row[2 * n + j]  # true error against the float64 reference
            u = tau[i, j] / tau_max[j]
            terms[i, 0] -= weights[0] * dt * e * e
            terms[i, 1] -= weights[1] * dt * u * u
            # not (a <= b) is True for NaN too
            if not (abs(q_new[i, j]) <= bounds[1]) or not (abs(qd_new[i, j]) <= bounds[0]):
                bad[i] = True
    return q_new, qd_new, obs, tau, tau_cmd, dist, sat, terms, bad
