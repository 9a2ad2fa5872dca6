r"""The residual agent's interface to the plant: its settings, its observation and its reward weights.

A sliding-mode controller (``base``, TD-LnSMC by default) runs at every 1 ms physics step; the agent
acts every ``period`` steps. Its action ``a`` in ``[-1, 1]^n`` becomes the residual torque
``residual_limit * a`` [N m], held over the period and added to the controller's torque; the plant
saturates the sum once (the controllers do not clip).

Agent observation (float32, :func:`observation_size` = ``7 n + 2 (n - 1)``, 25 for the 2-link chain),
in the order of :data:`OBSERVATION_FIELDS`:

=========================  =====================================================  ====================
field                      meaning                                                scale
=========================  =====================================================  ====================
``e``                      measured tracking error ``q - qr``                     ``error_scale`` rad
``edot``                   measured rate error ``qdot - qr_dot``                  ``rate_scale`` rad/s
``S``                      the base controller's sliding variable                 ``surface_scale``
``tau_base``               the base controller's torque about to be applied       torque limit
``a_prev``                 the agent's previous action                            1
``e_prev``                 ``e`` at the previous agent step (a trend)             ``error_scale`` rad
``qr_ddot``                reference acceleration                                 1 rad/s^2
``cos q_j, sin q_j``       joint angles ``j >= 1`` (the mass matrix depends on    1
                           them)
=========================  =====================================================  ====================

Reward of one agent step (``K = period`` physics steps; each term <= 0):

.. math::

    r = -\frac{1}{K} \sum_{k=1}^{K} \sum_j \Big( w_{sq} \frac{e_{k,j}^2}{s_{sq,j}^2}
                                          + w_{abs} \frac{|e_{k,j}|}{s_{abs,j}} \Big) - w_{res} |a|^2,

with ``e`` the true (noise-free) error after each physics step and per-joint scales ``s_sq`` and
``s_abs``. Summed over an episode, the first term is ``w_sq`` times a weighted sum of the joints' ISE
divided by ``K dt`` and the second the IAE likewise: the reward is the tracking metrics' integrand
plus a small residual-effort term. How the scales were chosen: ``docs/residual_agent.md``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Final

import numpy as np

from baselines.gains import DEFAULT_PRESET
from ffsm_gym.checks import check_nonnegative, check_positive

#: The agent observation's fields, in order (widths: ``n`` each, the last two ``n - 1``).
OBSERVATION_FIELDS: Final = ("e", "edot", "S", "tau_base", "a_prev", "e_prev", "qr_ddot", "cos_q", "sin_q")


@dataclass(frozen=True)
class ResidualConfig:
    """Settings of the residual agent's interface to the plant (not of the learning algorithm)."""

    period: int = 10  #: [physics steps] the agent acts every ``period * dt`` (10 ms at 1 ms)
    residual_limit: float = 50.0  #: [N m] residual torque at action +/-1, every joint
    base: str = "tdlnsmc"  #: the controller underneath (a name of :data:`baselines.CONTROLLERS`)
    gains_preset: str = DEFAULT_PRESET  #: its gain preset ("paper-high", "paper-low", ...)
    error_scale: float = 0.02  #: [rad] scale of angle errors in the observation
    rate_scale: float = 0.2  #: [rad/s] scale of rate errors in the observation
    surface_scale: float = 0.2  #: [rad/s] scale of the sliding variable in the observation
    #: [rad] per-joint error scales of the squared-error reward term (a float: every joint)
    sq_scale: float | tuple[float, ...] = (0.014, 0.1, 0.1)
    #: [rad] per-joint error scales of the absolute-error reward term (a float: every joint)
    abs_scale: float | tuple[float, ...] = (0.001, 0.01, 0.01)
    w_sq: float = 1.0  #: [-] weight of the squared-error term
    w_abs: float = 1.0  #: [-] weight of the absolute-error term
    w_residual: float = 0.01  #: [-] weight of the residual effort ``|a|^2``

    def __post_init__(self) -> None:
        if isinstance(self.period, bool) or not isinstance(self.period, int | np.integer) or self.period < 1:
            raise ValueError(f"period must be a positive whole number of physics steps, got {self.period!r}")
        if not isinstance(self.base, str) or not self.base:
            raise ValueError(f"base must be a controller name, got {self.base!r}")
        for name in ("residual_limit", "error_scale", "rate_scale", "surface_scale"):
            object.__setattr__(self, name, check_positive(name, getattr(self, name)))
        for name in ("sq_scale", "abs_scale"):
            value = getattr(self, name)
            if isinstance(value, list | tuple):
                value = tuple(check_positive(f"{name}[{i}]", v) for i, v in enumerate(value))
            else:
                value = check_positive(name, value)
            object.__setattr__(self, name, value)
        for name in ("w_sq", "w_abs", "w_residual"):
            object.__setattr__(self, name, check_nonnegative(name, getattr(self, name)))

    @classmethod
    def from_seconds(cls, agent_dt: float, dt: float, **kwargs: Any) -> ResidualConfig:
        """Build the config for an agent period of ``agent_dt`` seconds on a ``dt`` physics step.

        Raises:
            ValueError: if ``agent_dt`` is not a whole number of physics steps.
        """
        agent_dt, dt = check_positive("agent_dt", agent_dt), check_positive("dt", dt)
        period = round(agent_dt / dt)
        if period < 1 or abs(period * dt - agent_dt) > 1e-9 * agent_dt:
            raise ValueError(f"agent_dt={agent_dt} s must be a whole number of physics steps of dt={dt} s")
        return cls(period=period, **kwargs)


def observation_size(n: int) -> int:
    """Length of the agent observation for ``n`` coordinates."""
    return 7 * n + 2 * (n - 1)
