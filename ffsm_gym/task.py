"""The tracking task on top of the dynamics: observation layout, reward terms, termination.

Batched functions (leading axis ``B``) shared by the single and the batched environment, so that the
task is defined once.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Final, NamedTuple

import numba
import numpy as np

from ffsm_gym.dynamics import D0, Q0, SCRATCH_ROWS, STATE_Q, STATE_V, TAU, V0, inline, jit, step_one
from ffsm_gym.params import MAX_REPORTED, check_at_most, check_nonnegative, check_positive
from ffsm_gym.scenarios import reference, reference_into

#: Names of the reward terms, in the order of the ``terms`` array of :func:`task_step`.
REWARD_TERMS: Final = ("reward_tracking", "reward_torque")

#: Observation fields in order, each ``n`` wide except ``t`` (1 wide).
OBS_FIELDS: Final = ("q", "qdot", "qr", "qr_dot", "qr_ddot", "t")

#: Longest accepted episode [steps] (1000 s at 1 ms): the reference table and the full-memory FOSMC
#: history grow with it (about 72 and 48 MB per sub-environment here).
MAX_EPISODE_STEPS: Final = 1_000_000


def check_action(action: Any, shape: tuple[int, ...], name: str = "action") -> np.ndarray:
    """Return ``action`` as a float64 array of ``shape``, or raise ``ValueError`` naming ``name``.

    Integer and float arrays (and nested sequences of them) are accepted; booleans, complex numbers,
    strings, objects and ragged nesting are not. Finiteness is the kernels' check (:func:`task_step`).
    """
    try:
        a = np.asarray(action)
    except (TypeError, ValueError, OverflowError):  # ragged nesting
        raise ValueError(f"{name} must be an array of real numbers of shape {shape}, "
                         f"got {action!r}") from None
    if a.dtype.kind not in "iuf":
        raise ValueError(f"{name} must be an array of real numbers, got dtype {a.dtype}: {action!r}")
    if a.shape != shape:
        raise ValueError(f"{name} dimension mismatch: expected shape {shape}, got {a.shape}")
    if a.dtype.itemsize > 8:  # a longdouble beyond float64 becomes inf: rejected as non-finite
        with np.errstate(over="ignore"):
            return a.astype(np.float64)
    return a.astype(np.float64, copy=False)


def obs_size(n: int) -> int:
    """Length of the observation vector for ``n`` coordinates: ``5 n + 1``."""
    return 5 * n + 1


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
            label = f"reward_weights.{name}"
            value = check_nonnegative(label, getattr(self, name))
            object.__setattr__(self, name, check_at_most(label, value, MAX_REPORTED))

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
            label = f"divergence.{name}"
            value = check_positive(label, getattr(self, name))
            object.__setattr__(self, name, check_at_most(label, value, MAX_REPORTED))

    def check_state(self, q: tuple[float, ...], qdot: tuple[float, ...],
                    names: tuple[str, str] = ("q", "qdot")) -> None:
        """Raise ``ValueError`` naming ``names`` if the state ``q``, ``qdot`` is already out of bounds."""
        for name, values, bound in ((names[0], q, self.max_angle), (names[1], qdot, self.max_rate)):
            for j, v in enumerate(values):
                if not abs(v) <= bound:
                    raise ValueError(f"{name}[{j}] = {v!r} is outside the divergence bound {bound:g} "
                                     "(the episode would start diverged)")

    def as_array(self) -> np.ndarray:
        """Return ``[max_rate, max_angle]``."""
        return np.array([self.max_rate, self.max_angle])


#: Fields of a step record (:func:`task_step`'s float64 output), each ``n`` wide but the last three.
RECORD_FIELDS: Final = ("q", "qdot", "tau", "tau_command", "disturbance", *REWARD_TERMS, "diverged")


def record_size(n: int) -> int:
    """Width of a step record for ``n`` coordinates: ``5 n + 3``."""
    return 5 * n + 3


def record_slices(n: int) -> dict[str, slice]:
    """Map each :data:`RECORD_FIELDS` name to its columns in a step record.

    ``q``, ``qdot``: true state after the step [rad, rad/s]; ``tau``: applied (saturated) torque [N m];
    ``tau_command``: torque before saturation [N m]; ``disturbance``: ``d(t)`` at the start of the step
    [N m]; the reward terms; ``diverged``: 1.0 if the state is non-finite or out of bounds, else 0.0.
    """
    out = {name: slice(i * n, (i + 1) * n) for i, name in enumerate(RECORD_FIELDS[:5])}
    out.update({name: slice(5 * n + i, 5 * n + i + 1) for i, name in enumerate(RECORD_FIELDS[5:])})
    return out


def task_constants(tau_max: np.ndarray, weights: RewardWeights, bounds: DivergenceBounds) -> np.ndarray:
    """Pack the saturation levels [N m], reward weights and divergence bounds for :func:`task_step`."""
    return np.concatenate([tau_max, weights.as_array(), bounds.as_array()])


def reference_table(ref: np.ndarray, n_steps: int, dt: float) -> np.ndarray:
    """Tabulate the reference ``ref (4, n)`` at ``t = k dt``, ``k = 0..n_steps``: ``(n_steps + 1, 3, n)``.

    The kernels read the table instead of evaluating sines every step; it is computed by the same
    :func:`~ffsm_gym.scenarios.reference_into`, and past its end they evaluate the formula.
    """
    return reference(ref, np.arange(n_steps + 1) * dt)


@inline
def _observe_into(ref, table, k, dt, q, q_col, qdot, v_col, noise, i, out):
    """Write observation ``i`` ``[q + noise, qdot + noise, qr, qr_dot, qr_ddot, t]`` into ``out[i]``.

    The state is read from ``q[i, q_col:q_col + n]`` and ``qdot[i, v_col:v_col + n]``.
    """
    n = noise.shape[2]
    for j in range(n):
        out[i, j] = q[i, q_col + j] + noise[i, 0, j]
        out[i, n + j] = qdot[i, v_col + j] + noise[i, 1, j]
    if k < table.shape[0]:
        for r in range(3):
            for j in range(n):
                out[i, (2 + r) * n + j] = table[k, r, j]
    else:
        rows = np.empty((3, n))
        reference_into(ref, k * dt, rows)
        for r in range(3):
            for j in range(n):
                out[i, (2 + r) * n + j] = rows[r, j]
    out[i, 5 * n] = k * dt


@jit
def observe(ref, table, k, dt, q, qdot, noise):
    """Return float32 observations ``(B, 5 n + 1)``.

    Args:
        ref: sinusoidal reference rows ``(4, n)`` (:meth:`ffsm_gym.scenarios.SinusoidalReference.as_array`).
        table: :func:`reference_table` of ``ref``.
        k: step index of each environment, int ``(B,)``; time is ``k dt``.
        dt: step [s].
        q: true angles [rad], ``(B, n)``.
        qdot: true rates [rad/s], ``(B, n)``.
        noise: measurement noise added to ``q`` and ``qdot``, ``(B, 2, n)``.
    """
    nb, n = q.shape
    out = np.empty((nb, 5 * n + 1), dtype=np.float32)
    for i in range(nb):
        _observe_into(ref, table, k[i], dt, q, 0, qdot, 0, noise, i, out)
    return out


@inline
def _task_one(a, inertia, friction, dist, ref, table, constants, q, qdot, action, k, dt, method, noise,
              record, obs, saturated, i, w, m):
    """:func:`task_step` for environment ``i``; ``w``, ``m`` are the work arrays of ``step_one``."""
    n = q.shape[1]
    w_track, w_torque = constants[n], constants[n + 1]
    max_rate, max_angle = constants[n + 2], constants[n + 3]
    for j in range(n):
        cmd = action[i, j] * constants[j]
        tau = min(max(cmd, -constants[j]), constants[j])  # the actuator saturation
        saturated[i, j] = abs(cmd) > constants[j]
        record[i, 2 * n + j] = w[TAU, j] = tau
        record[i, 3 * n + j] = cmd
        w[Q0, j] = q[i, j]
        w[V0, j] = qdot[i, j]
    step_one(a, inertia, friction, dist, i, k * dt, dt, method, w, m)
    track = 0.0
    effort = 0.0
    bad = False
    for j in range(n):
        qj, vj = w[STATE_Q, j], w[STATE_V, j]
        record[i, j] = qj
        record[i, n + j] = vj
        record[i, 4 * n + j] = w[D0, j]
        u = w[TAU, j] / constants[j]
        effort += u * u
        # not (a <= b) is True for NaN too
        if not (abs(qj) <= max_angle) or not (abs(vj) <= max_rate):
            bad = True
    _observe_into(ref, table, k + 1, dt, record, 0, record, n, noise, i, obs)
    for j in range(n):
        e = record[i, j] - _reference_value(ref, table, k + 1, dt, j)  # true error, float64 reference
        track += e * e
    record[i, 5 * n] = -w_track * dt * track
    record[i, 5 * n + 1] = -w_torque * dt * effort
    record[i, 5 * n + 2] = 1.0 if bad else 0.0


@inline
def _reference_value(ref, table, k, dt, j):
    """``qr_j`` at step ``k`` (from the table, or the formula past its end)."""
    if k < table.shape[0]:
        return table[k, 0, j]
    return ref[0, j] + ref[1, j] * np.sin(ref[2, j] * k * dt + ref[3, j])


@inline
def _all_finite(x):
    for v in x.ravel():
        if not np.isfinite(v):
            return False
    return True


@jit
def task_step(plant_coupling, plant_inertia, plant_friction, plant_disturbance, ref, table, constants,
              q, qdot, action, k, dt, method, noise, record, obs, saturated):
    """Saturate, integrate one step, observe, score and check ``B`` environments at once.

    Args:
        plant_coupling: :attr:`ffsm_gym.dynamics.PlantArrays.coupling`.
        plant_inertia: :attr:`ffsm_gym.dynamics.PlantArrays.inertia`.
        plant_friction: :attr:`ffsm_gym.dynamics.PlantArrays.friction`.
        plant_disturbance: :attr:`ffsm_gym.dynamics.PlantArrays.disturbance`.
        ref: reference rows ``(4, n)``, shared by the environments.
        table: :func:`reference_table` of ``ref``.
        constants: :func:`task_constants`: saturation [N m] ``(n,)``, reward weights ``(2,)``,
            ``[max_rate, max_angle]``.
        q: angles before the step [rad], ``(B, n)``.
        qdot: rates before the step [rad/s], ``(B, n)``.
        action: normalized torque command, ``(B, n)``.
        k: step index of each environment before the step, int ``(B,)``; time is ``k dt``.
        dt: step [s].
        method: 0 explicit Euler, 1 RK4.
        noise: measurement noise on the new observation, ``(B, 2, n)``.
        record: output, the step record ``(B, 5 n + 3)`` (:func:`record_slices`).
        obs: output, the new observations, float32 ``(B, 5 n + 1)``.
        saturated: output, whether each torque command was clipped, bool ``(B, n)``.

    Returns:
        ``False``, with nothing written, if an action is not finite; else ``True``.
    """
    if not _all_finite(action):
        return False
    nb, n = q.shape
    m = np.empty((n, n))
    w = np.empty((SCRATCH_ROWS, n))
    for i in range(nb):
        _task_one(plant_coupling, plant_inertia, plant_friction, plant_disturbance, ref, table, constants,
                  q, qdot, action, k[i], dt, method, noise, record, obs, saturated, i, w, m)
    return True


#: Batch size from which :func:`task_step_parallel` spreads the batch over the cores.
PARALLEL_MIN_BATCH: Final = 64


@numba.njit(cache=True, nogil=True, parallel=True)
def task_step_parallel(plant_coupling, plant_inertia, plant_friction, plant_disturbance, ref, table,
                       constants, q, qdot, action, k, dt, method, noise, record, obs, saturated, n_chunks):
    """:func:`task_step` with the batch split in ``n_chunks`` chunks over the CPU cores (large batches)."""
    if not _all_finite(action):
        return False
    nb, n = q.shape
    n_chunks = max(1, min(nb, n_chunks))
    for c in numba.prange(n_chunks):
        m = np.empty((n, n))
        w = np.empty((SCRATCH_ROWS, n))
        for i in range(c * nb // n_chunks, (c + 1) * nb // n_chunks):
            _task_one(plant_coupling, plant_inertia, plant_friction, plant_disturbance, ref, table, constants,
                      q, qdot, action, k[i], dt, method, noise, record, obs, saturated, i, w, m)
    return True
