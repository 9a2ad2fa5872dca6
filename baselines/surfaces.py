r"""Sliding surfaces: ``S`` and its "equivalent" acceleration term from the tracking errors.

A surface maps the errors ``e = q - qr``, ``edot = qdot - qr_dot`` (and its own memory) to the
sliding variable ``S`` and to ``a_eq``, the part of ``Sdot`` that does not contain ``eddot``:
``Sdot = eddot + a_eq``. The computed-torque reaching law of
:class:`baselines.controllers.SlidingModeController`,

    tau = M(q) (qr_ddot - a_eq - k_reach S) + C(q, qdot) qdot,

then gives ``eddot = -a_eq - k_reach S`` on the nominal plant, i.e. ``Sdot = -k_reach S``.
(For :class:`TimeDelaySurface` the ``a_eq`` is that of the inner surface; see there.)

Every surface is batch-first: ``e`` and ``edot`` are ``(B, n)``; surfaces with memory keep it per
batch element and per coordinate. One :meth:`SlidingSurface.evaluate` call is one sample.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import NamedTuple

import numpy as np

from baselines.fractional import ShortMemoryGL
from ffsm_gym.dynamics import jit


class SurfaceValue(NamedTuple):
    """A sliding variable and its equivalent acceleration term, each ``(B, n)``."""

    s: np.ndarray  #: sliding variable ``S`` [rad/s]
    a_eq: np.ndarray  #: ``Sdot - eddot`` [rad/s^2]


class SlidingSurface(ABC):
    """A sliding surface ``S(e, edot, memory)`` with its equivalent term ``a_eq = Sdot - eddot``."""

    @abstractmethod
    def evaluate(self, e: np.ndarray, edot: np.ndarray) -> SurfaceValue:
        """Return ``S`` and ``a_eq`` at the current sample and advance the memory by one sample.

        The returned arrays may be kept as the surface's memory: treat them as read-only.

        Args:
            e: angle errors ``q - qr`` [rad], ``(B, n)``.
            edot: rate errors ``qdot - qr_dot`` [rad/s], ``(B, n)``.
        """

    def reset(self, mask: np.ndarray | None = None) -> None:  # noqa: B027 - memoryless default
        """Clear the memory of the batch elements flagged in ``mask`` ``(B,)``, or all if ``None``.

        A memoryless surface has nothing to clear.
        """


class LinearSurface(SlidingSurface):
    """``S = edot + k1 e``; ``a_eq = k1 edot``."""

    def __init__(self, k1: float) -> None:
        self.k1 = k1

    def evaluate(self, e: np.ndarray, edot: np.ndarray) -> SurfaceValue:
        """Return ``S = edot + k1 e`` and ``a_eq = k1 edot``."""
        return SurfaceValue(edot + self.k1 * e, self.k1 * edot)


class LogarithmicSurface(SlidingSurface):
    r"""``S = beta ln(k1 |e| + 1) sgn(e) + k2 e + edot``, element-wise.

    ``d/dt [ln(k1 |e| + 1) sgn(e)] = k1 edot / (k1 |e| + 1)`` (also at ``e = 0``, where the
    function is ``C^1``), so ``a_eq = beta k1 edot / (k1 |e| + 1) + k2 edot`` exactly.
    """

    def __init__(self, beta: float, k1: float, k2: float) -> None:
        self.beta, self.k1, self.k2 = beta, k1, k2

    def evaluate(self, e: np.ndarray, edot: np.ndarray) -> SurfaceValue:
        """Return the logarithmic ``S`` and ``a_eq = (beta k1 / (k1 |e| + 1) + k2) edot``."""
        return SurfaceValue(*_logarithmic(np.asarray(e, dtype=np.float64), np.asarray(edot, dtype=np.float64),
                                          self.beta, self.k1, self.k2))


@jit
def _logarithmic(e, edot, beta, k1, k2):
    """``S`` and ``a_eq`` of :class:`LogarithmicSurface`, element by element (compiled: one pass)."""
    s = np.empty(e.shape)
    a_eq = np.empty(e.shape)
    for i in range(e.shape[0]):
        for j in range(e.shape[1]):
            scaled = k1 * abs(e[i, j])
            s[i, j] = beta * np.copysign(np.log1p(scaled), e[i, j]) + k2 * e[i, j] + edot[i, j]
            a_eq[i, j] = (beta * k1 / (scaled + 1.0) + k2) * edot[i, j]
    return s, a_eq


class TimeDelaySurface(SlidingSurface):
    r"""``S_k = S0_k + k4 S_{k-1}``, ``S_{-1} = 0``, around an inner surface ``S0``.

    ``a_eq`` is the inner surface's, so the control law is the inner method's law with this ``S``
    (``shared/MODEL.md`` section 5, TD-LnSMC). The recursion is a first-order filter of ``S0``
    with pole ``k4``: stable for ``|k4| < 1``, with DC gain ``1 / (1 - k4)``.
    """

    def __init__(self, inner: SlidingSurface, k4: float) -> None:
        self.inner, self.k4 = inner, k4
        self._previous: np.ndarray | None = None

    def evaluate(self, e: np.ndarray, edot: np.ndarray) -> SurfaceValue:
        """Return ``S_k = S0_k + k4 S_{k-1}`` and the inner ``a_eq``; store ``S_k``.

        Raises:
            ValueError: if the batch shape differs from the stored ``S_{k-1}``'s.
        """
        s, a_eq = self.inner.evaluate(e, edot)  # s is a fresh array: update it in place
        previous = self._previous
        if previous is not None:
            if previous.shape != s.shape:
                raise ValueError(f"batch shape {s.shape} differs from the stored surface's "
                                 f"{previous.shape}; reset() before changing the batch size")
            s += self.k4 * previous
        self._previous = s  # kept as S_{k-1}: callers must not modify the returned S
        return SurfaceValue(s, a_eq)

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Set ``S_{k-1} = 0`` for the flagged elements (drop it, and its batch size, if ``None``)."""
        self.inner.reset(mask)
        if mask is None:
            self._previous = None
        elif self._previous is not None:
            self._previous[mask] = 0.0


class FractionalSurface(SlidingSurface):
    r"""``S = edot + k2 I^alpha e + k1 e``; ``a_eq = k2 D^(1-alpha) e + k1 edot``.

    ``I^alpha = D^(-alpha)`` and ``D^(1-alpha)`` are short-memory Grunwald-Letnikov operators at the
    sample time ``dt`` over the last ``memory`` samples, both from one history of ``e`` whose lower
    terminal is the element's last reset (:class:`baselines.fractional.ShortMemoryGL` of order
    ``-alpha``, which gives the order ``1 - alpha`` from the same sum).
    """

    def __init__(self, k1: float, k2: float, alpha: float, dt: float, memory: int) -> None:
        self.k1, self.k2, self.alpha = k1, k2, alpha
        self.operators = ShortMemoryGL(-alpha, dt, memory)

    def evaluate(self, e: np.ndarray, edot: np.ndarray) -> SurfaceValue:
        """Push ``e`` into the GL history and return ``S`` and ``a_eq``."""
        integral, derivative = self.operators.push(e)
        return SurfaceValue(edot + self.k2 * integral + self.k1 * e,
                            self.k2 * derivative + self.k1 * edot)

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Forget the error history of the flagged elements (all, and the batch size, if ``None``)."""
        self.operators.clear(mask)
