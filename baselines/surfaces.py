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

The classes describe a surface (its parameters, :meth:`SlidingSurface.spec_fields`) and hold its
memory; the arithmetic is :mod:`baselines.laws`' compiled parts, the same the controllers' law runs.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any, Final, NamedTuple

import numpy as np

from baselines.fractional import ShortMemoryGL
from baselines.laws import (
    DELAY_CODES,
    FRACTIONAL,
    LINEAR,
    LOG,
    LOG_NORM,
    LawMemory,
    LawSpec,
    clear_rows,
    has_memory,
    law_memory,
    law_spec,
    surface_step,
)
from ffsm_gym.task import MAX_EPISODE_STEPS

#: [samples] longest delay of :class:`TimeDelaySurface` (the longest episode).
MAX_DELAY: Final = MAX_EPISODE_STEPS


class SurfaceValue(NamedTuple):
    """A sliding variable and its equivalent acceleration term, each ``(B, n)``."""

    s: np.ndarray  #: sliding variable ``S`` [rad/s]
    a_eq: np.ndarray  #: ``Sdot - eddot`` [rad/s^2]


class SlidingSurface(ABC):
    """A sliding surface ``S(e, edot, memory)`` with its equivalent term ``a_eq = Sdot - eddot``."""

    _spec: LawSpec | None = None
    _memory: LawMemory | None = None

    @abstractmethod
    def spec_fields(self) -> dict[str, Any]:
        """The surface's part of a law: keywords of :func:`~baselines.laws.law_spec`."""

    def evaluate(self, e: np.ndarray, edot: np.ndarray) -> SurfaceValue:
        """Return ``S`` and ``a_eq`` at the current sample and advance the memory by one sample.

        Args:
            e: angle errors ``q - qr`` [rad], ``(B, n)``.
            edot: rate errors ``qdot - qr_dot`` [rad/s], ``(B, n)``.

        Raises:
            ValueError: if a surface with memory gets another batch shape without a :meth:`reset`.
        """
        e = np.asarray(e, dtype=np.float64)
        mem = self._memory
        if mem is None or mem.e.shape != e.shape:
            n = e.shape[1]
            spec = law_spec(**{"dt": 1.0, **self.spec_fields()}, k_reach=0.0, torque_limit=np.ones(n),
                            coupling=np.zeros((n, n)), inertia=np.zeros(n))
            if mem is not None and has_memory(spec):
                raise ValueError(f"batch shape {e.shape} differs from the stored surface's {mem.e.shape}; "
                                 "reset() before changing the batch size")
            self._spec, mem = spec, law_memory(spec, e.shape[0])
            self._memory = mem
        mem.e[:], mem.edot[:] = e, edot
        surface_step(self._spec, mem)
        return SurfaceValue(mem.s.copy(), mem.a_eq.copy())

    def reset(self, mask: np.ndarray | None = None) -> None:
        """Clear the memory of the elements flagged in ``mask`` ``(B,)``; all, and the batch size, if None."""
        if mask is None:
            self._memory = None
        elif self._memory is not None:
            clear_rows(self._memory, np.asarray(mask, dtype=np.bool_))


class LinearSurface(SlidingSurface):
    """``S = edot + k1 e``; ``a_eq = k1 edot``."""

    def __init__(self, k1: float) -> None:
        self.k1 = k1

    def spec_fields(self) -> dict[str, Any]:
        """``k1`` of :func:`baselines.laws.linear_row`."""
        return {"surface": LINEAR, "k1": self.k1}


#: Readings of the logarithmic surface's ``qe / ||qe||`` (:class:`LogarithmicSurface`).
LOG_FORMS: Final = ("element-wise", "norm")


class LogarithmicSurface(SlidingSurface):
    r"""The logarithmic surface, element-wise (default) or in the vector-norm reading.

    ``form="element-wise"`` (``docs/model.md`` section 5, the default):
    ``S = beta ln(k1 |e| + 1) sgn(e) + k2 e + edot`` per coordinate.
    ``d/dt [ln(k1 |e| + 1) sgn(e)] = k1 edot / (k1 |e| + 1)`` (also at ``e = 0``, where the
    function is ``C^1``), so ``a_eq = beta k1 edot / (k1 |e| + 1) + k2 edot`` exactly.

    ``form="norm"`` reads the paper's ``qe / ||qe||`` as the unit vector of the whole error vector:
    with ``r = ||e||`` (Euclidean, over all coordinates), ``u = e / r`` and ``g(r) = beta ln(k1 r + 1)``,

        S = g(r) u + k2 e + edot.

    Its exact time derivative (``rdot = u . edot``, ``d/dt u = (edot - u (u . edot)) / r``) is
    ``Sdot = eddot + a_eq`` with

        a_eq = (g(r) / r) (edot - u (u . edot)) + g'(r) u (u . edot) + k2 edot,
        g'(r) = beta k1 / (k1 r + 1),

    the radial part of ``edot`` weighted by the slope ``g'`` and the tangential part by the secant
    ``g / r``. At ``e = 0`` both tend to ``beta k1``: ``S = edot`` and ``a_eq = (beta k1 + k2) edot``
    there (the surface is ``C^1`` at the origin, as the element-wise one).

    Args:
        beta: [rad/s] weight of the logarithmic term.
        k1: [1/rad] scale inside the logarithm.
        k2: [1/s] linear part.
        form: one of :data:`LOG_FORMS`.

    Raises:
        ValueError: naming ``form`` if it is not one of :data:`LOG_FORMS`.
    """

    def __init__(self, beta: float, k1: float, k2: float, form: str = "element-wise") -> None:
        if not isinstance(form, str) or form not in LOG_FORMS:
            raise ValueError(f"log_form must be one of {LOG_FORMS}, got {form!r}")
        self.beta, self.k1, self.k2, self.form = beta, k1, k2, form

    def spec_fields(self) -> dict[str, Any]:
        """``beta``, ``k1``, ``k2`` of :func:`baselines.laws.log_row` (or ``log_norm_row``)."""
        return {"surface": LOG if self.form == "element-wise" else LOG_NORM, "beta": self.beta, "k1": self.k1,
                "k2": self.k2}


#: Readings of where ``k4`` enters the time-delay surface (:class:`TimeDelaySurface`).
DELAY_FORMS: Final = ("recursive", "fir", "unit-gain")


class TimeDelaySurface(SlidingSurface):
    r"""The time-delay surface around an inner surface ``S0``, with a delay of ``d`` samples.

    Where ``k4`` enters is a reconstruction (``docs/model.md`` section 5: "the surface adds its own
    value from the previous sample"); three readings, with ``S_k = 0`` and ``S0_k = 0`` for ``k < 0``:

    - ``"recursive"`` (default): ``S_k = S0_k + k4 S_{k-d}``, the surface adds *its own* delayed value.
      A filter of ``S0`` with DC gain ``1 / (1 - k4)``, stable for ``|k4| < 1``.
    - ``"fir"``: ``S_k = S0_k + k4 S0_{k-d}``, it adds the delayed value of the logarithmic surface
      (a finite impulse response; DC gain ``1 + k4``).
    - ``"unit-gain"``: ``S_k = (1 - k4) S0_k + k4 S_{k-d}``, the recursion as a weighted average of the
      present and the delayed value (DC gain 1: the same lag as ``"recursive"`` without its gain).

    ``d = 1`` (the 1 ms sample, default) is the paper's "previous sample"; ``d > 1`` reads its delay
    ``T`` as ``d dt``. ``a_eq`` is the inner surface's in every form, so the control law is the inner
    method's law with this ``S`` (``docs/model.md`` section 5, TD-LnSMC).

    Args:
        inner: the surface ``S0``.
        k4: the delay weight.
        delay: ``d`` [samples], an integer ``>= 1``.
        form: one of :data:`DELAY_FORMS`.

    Raises:
        ValueError: naming ``delay`` or ``delay_form`` if it is invalid.
    """

    def __init__(self, inner: SlidingSurface, k4: float, delay: int = 1, form: str = "recursive") -> None:
        if isinstance(delay, bool) or not isinstance(delay, int | np.integer) or not 1 <= delay <= MAX_DELAY:
            raise ValueError(f"delay must be an integer number of samples in [1, {MAX_DELAY}], got {delay!r}")
        if not isinstance(form, str) or form not in DELAY_FORMS:
            raise ValueError(f"delay_form must be one of {DELAY_FORMS}, got {form!r}")
        self.inner, self.k4, self.delay, self.form = inner, k4, int(delay), form

    def spec_fields(self) -> dict[str, Any]:
        """The inner surface's fields, ``k4``, ``delay``, the form (:func:`baselines.laws.time_delay_row`)."""
        return {**self.inner.spec_fields(), "delay_form": DELAY_CODES[self.form], "k4": self.k4,
                "delay": self.delay}


class FractionalSurface(SlidingSurface):
    r"""``S = edot + k2 I^alpha e + k1 e``; ``a_eq = k2 D^(1-alpha) e + k1 edot``.

    ``I^alpha = D^(-alpha)`` and ``D^(1-alpha)`` are short-memory Grunwald-Letnikov operators at the
    sample time ``dt`` over the last ``memory`` samples, both from one history of ``e`` whose lower
    terminal is the element's last reset (:class:`baselines.fractional.ShortMemoryGL` of order
    ``-alpha``, which gives the order ``1 - alpha`` from the same sum), evaluated by ``scheme``
    (:data:`baselines.fractional.GL_SCHEMES`).
    """

    def __init__(self, k1: float, k2: float, alpha: float, dt: float, memory: int,
                 scheme: str = "modes") -> None:
        self.k1, self.k2, self.alpha = k1, k2, alpha
        self.operators = ShortMemoryGL(-alpha, dt, memory, scheme)

    def spec_fields(self) -> dict[str, Any]:
        """``k1``, ``k2`` and the GL operator's weights of :func:`baselines.laws.fractional_row`."""
        op = self.operators
        return {"surface": FRACTIONAL, "k1": self.k1, "k2": self.k2, "gl_weights": op.reversed_weights,
                "gl_scale": op.scale, "gl_modes": op.modes, "dt": op.dt}
