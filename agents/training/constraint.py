"""The score reward's torque-variation limit as a constraint with a Lagrange multiplier.

The adaptive agents' score reward charges each N m of torque variation beyond ``tv_limit`` times the
base's on the same episode at the weight ``w_variation`` (:mod:`agents.interface`, "Score reward").
A fixed weight is a guess: at 1 the agent trades the torque rule for score, at 10 the exploration
alone exceeds the limit and the penalty stops the learning (``docs/adaptive_agent.md``).
:class:`TorqueMultiplier` makes the weight the multiplier ``lambda`` of the constraint

    E[ max(TV / TV_b - tv_limit, 0) ] <= target

over the training episodes (``TV_b``: the base's torque total variation on the same episode; the env
reports each episode's excess as ``info["tv_excess"]``, :mod:`agents.vec_env`) and adjusts it by
projected dual ascent after every rollout in which episodes ended (a fresh run starts it at
``initial``):

    lambda <- min(max(lambda + rate * (mean excess - target), 0), maximum)

so the penalty grows only while the training episodes exceed the limit on average, and falls back
when they keep within it. The training episodes are the stochastic policy's, whose exploration
alone raises the variation; the validation episodes that select the best model are the
deterministic policy's and keep the config's ``w_variation``, a fixed price of the excess.

A callback of rl-zoo3's kind: a hyperparameter file names it under ``callback`` (rl-zoo3's syntax,
``- agents.training.constraint.TorqueMultiplier: {rate: 1.0}``), and both ``train.py`` and rl-zoo3
add it to the run.
"""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from ffsm_gym.checks import check_nonnegative, check_positive


class TorqueMultiplier(BaseCallback):
    """Dual ascent on the score reward's torque-variation weight (the constraint's Lagrange multiplier).

    A fresh run starts the multiplier at ``initial`` (``None``: the env's ``w_variation``); a resumed
    one at the training env's weight (on an exact resume the pickled env's: the multiplier continues
    where it was; from ``checkpoints/interrupted``, fresh envs, the config's ``w_variation``). It is set
    on the env with ``env_method("set_variation_weight", lambda)``. TensorBoard receives
    ``constraint/multiplier``, ``constraint/tv_excess`` and ``constraint/tv_ratio`` (the means over the
    rollout's finished episodes) at every update.

    Args:
        initial: [-] the multiplier at the start of a fresh run (``None``: the env's ``w_variation``,
            which the validation episodes keep).
        rate: [-] the dual step per unit of mean excess (``rate * excess`` is added to the weight).
        target: [-] the admissible mean excess over ``tv_limit``, in units of ``TV_b`` (``0.01``: the
            training episodes may exceed the limit by 1 % of the base's variation on average).
        maximum: [-] the largest weight.

    Raises:
        ValueError: naming the argument if it is not finite, ``rate`` or ``maximum`` not positive, or
            ``target`` negative; at the start of training if the env has no torque-variation weight
            to set (it is not a score-reward env).
    """

    def __init__(self, initial: float | None = None, rate: float = 1.0, target: float = 0.02,
                 maximum: float = 20.0, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.initial = None if initial is None else check_nonnegative("initial", initial)
        self.rate = check_positive("rate", rate)
        self.target = check_nonnegative("target", target)
        self.maximum = check_positive("maximum", maximum)
        self.multiplier = float("nan")
        self._excess: list[float] = []
        self._ratio: list[float] = []

    def _on_training_start(self) -> None:
        try:
            self.multiplier = float(self.training_env.env_method("variation_weight")[0])
        except AttributeError:
            raise ValueError("TorqueMultiplier needs a score-reward env (an adaptive agent's: "
                             "ResidualConfig.score_reward), whose torque-variation weight it sets") from None
        if self.initial is not None and self.num_timesteps == 0:
            self.multiplier = self.initial
            self.training_env.env_method("set_variation_weight", self.multiplier)

    def _on_step(self) -> bool:
        for info in self.locals.get("infos", ()):
            if "tv_excess" in info:
                self._excess.append(float(info["tv_excess"]))
                self._ratio.append(float(info["tv_ratio"]))
        return True

    def _on_rollout_end(self) -> None:
        if self._excess:
            self.multiplier = self.update(self.multiplier, float(np.mean(self._excess)))
            self.training_env.env_method("set_variation_weight", self.multiplier)
            self.logger.record("constraint/multiplier", self.multiplier)
            self.logger.record("constraint/tv_excess", float(np.mean(self._excess)))
            self.logger.record("constraint/tv_ratio", float(np.mean(self._ratio)))
        self._excess.clear()
        self._ratio.clear()

    def update(self, multiplier: float, excess: float) -> float:
        """The multiplier after one dual step from ``multiplier`` at the mean excess ``excess``."""
        return float(min(max(multiplier + self.rate * (excess - self.target), 0.0), self.maximum))

    def __repr__(self) -> str:
        return (f"TorqueMultiplier(initial={self.initial!r}, rate={self.rate!r}, target={self.target!r}, "
                f"maximum={self.maximum!r})")

