"""The learned policies as named policies, beside the controllers of :data:`baselines.CONTROLLERS`.

Each entry names a shipped model (``agents/models/<model>``); :meth:`LearnedPolicySpec.load` builds
its predictor for an env. The experiments layer assembles the full policy table from this and the
controllers'.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

from agents.env import ADAPTIVE_IDS, RESIDUAL_IDS


@dataclass(frozen=True)
class LearnedPolicySpec:
    """A trained residual agent as a policy.

    Attributes:
        name: the policy name, e.g. ``"residual-ppo"``.
        label: the name in tables and figures.
        model: the directory name of its shipped model under ``agents/models``.
        summary: one line for ``--help`` and reports.
        env_id: the residual env it is trained on (:data:`agents.env.RESIDUAL_IDS`); a training run
            of that env is an instance of this policy (the residual report loads it so).
        algo: the learning algorithm (``config.json``'s ``algo``).
        deployment: deployment-only interface settings applied on load over the model's training
            configuration (:meth:`agents.interface.ResidualConfig.deployed`), so a model trained
            before a setting existed, or with another value, stays as training wrote it.
    """

    name: str
    label: str
    model: str
    summary: str = ""
    env_id: str = "FFSMResidual-v0"
    algo: str = "ppo"
    deployment: Mapping[str, Any] = field(default_factory=dict)

    def default_model(self) -> Path:
        """The shipped model's directory (it may be missing from a partial checkout)."""
        import importlib.resources

        return Path(str(importlib.resources.files("agents") / "models" / self.model))

    def load(self, env: Any, model_path: str | Path | None = None,
             deployment: Mapping[str, Any] | None = None) -> Any:
        """Load the agent (``model_path``, default the shipped model) as a predictor for ``env``.

        ``deployment`` overrides this policy's own :attr:`deployment` settings, field by field.
        """
        from agents.policy import load_policy

        return load_policy(env, self.default_model() if model_path is None else model_path,
                           {**self.deployment, **dict(deployment or {})})


#: The learned policies by name, in table order.
LEARNED: Final[dict[str, LearnedPolicySpec]] = {s.name: s for s in (
    LearnedPolicySpec("residual-ppo", "residual PPO", "residual_ppo",
                      "PPO residual on TD-LnSMC (table 2 gains)"),
    # The noise gate was chosen on validation noise episodes after training (docs/residual_agent.md,
    # "A noise gate"); it is exactly open on the noise-free training plants.
    LearnedPolicySpec("residual-ppo-tde", "residual PPO on TDE", "residual_ppo_tde",
                      "PPO residual on TD-LnSMC + time-delay estimation (table 2 gains), noise-gated",
                      env_id="FFSMResidualTDE-v0",
                      deployment={"noise_gate": 0.015, "noise_floor": 0.001}),
    # Whether learning adds anything to tuning the gains (docs/residual_agent.md, "A residual on the
    # tuned gains"); listed when its env id is registered (once the tuned preset is committed).
    # The mission's agent in the deployment light: FFSMResidual-v0's recipe trained on the deployment
    # mix (docs/adaptive_agent.md, "The residual agent on the mix").
    LearnedPolicySpec("residual-ppo-mix", "residual PPO (mix)", "residual_ppo_mix",
                      "PPO residual on TD-LnSMC (table 2 gains), trained on the deployment mix",
                      env_id="FFSMResidualMix-v0"),
    # The gain schedule with context on the TDE peer tuned on the mix (docs/adaptive_agent.md).
    *([LearnedPolicySpec("adaptive-ppo", "adaptive PPO", "adaptive_ppo",
                         "PPO gain schedule (with context) on the TDE peer tuned on the mix, trained on the "
                         "score",
                         env_id="FFSMAdaptive-v0")] if "FFSMAdaptive-v0" in ADAPTIVE_IDS else []),
    # The same recipe with a 10x torque-variation penalty (docs/adaptive_agent.md, "A stricter torque
    # penalty"), and on the other base (docs/adaptive_agent.md, "Which base"): TD-LnSMC tuned on the mix.
    *([LearnedPolicySpec("adaptive-ppo-tv", "adaptive PPO, strict TV", "adaptive_ppo_tv",
                         "PPO gain schedule (with context) on the TDE peer tuned on the mix, trained on the "
                         "score with a 10x torque-variation penalty",
                         env_id="FFSMAdaptiveTV-v0")] if "FFSMAdaptiveTV-v0" in ADAPTIVE_IDS else []),
    # The same recipe with the torque-variation weight a Lagrange multiplier (docs/adaptive_agent.md,
    # "The torque limit as a constraint").
    *([LearnedPolicySpec("adaptive-ppo-lagrange", "adaptive PPO, TV multiplier", "adaptive_ppo_lagrange",
                         "PPO gain schedule (with context) on the TDE peer tuned on the mix, trained on the "
                         "score with the torque-variation limit as a constraint (Lagrange multiplier)",
                         env_id="FFSMAdaptiveLagrange-v0")] if "FFSMAdaptiveLagrange-v0" in ADAPTIVE_IDS
      else []),
    # The same recipe without the torque residual: the schedule alone (docs/adaptive_agent.md, "The
    # schedule alone").
    *([LearnedPolicySpec("adaptive-ppo-schedule", "adaptive PPO, schedule only", "adaptive_ppo_schedule",
                         "PPO gain schedule (with context) on the TDE peer tuned on the mix, trained on the "
                         "score, without the torque residual",
                         env_id="FFSMAdaptiveSchedule-v0")] if "FFSMAdaptiveSchedule-v0" in ADAPTIVE_IDS
      else []),
    *([LearnedPolicySpec("adaptive-ppo-tuned", "adaptive PPO on tuned", "adaptive_ppo_tuned",
                         "PPO gain schedule (with context) on TD-LnSMC tuned on the mix, trained on the "
                         "score",
                         env_id="FFSMAdaptiveTuned-v0")] if "FFSMAdaptiveTuned-v0" in ADAPTIVE_IDS else []),
    *([LearnedPolicySpec("residual-ppo-tuned", "residual PPO on tuned", "residual_ppo_tuned",
                         "PPO residual on TD-LnSMC with the noise-free tuned gains (tdlnsmc-tuned at "
                         "tuned-ideal)",
                         env_id="FFSMResidualTuned-v0")] if "FFSMResidualTuned-v0" in RESIDUAL_IDS else []),
)}
