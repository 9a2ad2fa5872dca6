"""The learned policies as named policies, beside the controllers of :data:`baselines.CONTROLLERS`.

Each entry names a shipped model (``agents/models/<model>``); :meth:`LearnedPolicySpec.load` builds
its predictor for an env. The experiments layer assembles the full policy table from this and the
controllers'.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final


@dataclass(frozen=True)
class LearnedPolicySpec:
    """A trained residual agent as a policy.

    Attributes:
        name: the policy name, e.g. ``"residual-ppo"``.
        label: the name in tables and figures.
        model: the directory name of its shipped model under ``agents/models``.
        summary: one line for ``--help`` and reports.
    """

    name: str
    label: str
    model: str
    summary: str = ""

    def default_model(self) -> Path:
        """The shipped model's directory (it may be missing from a partial checkout)."""
        import importlib.resources

        return Path(str(importlib.resources.files("agents") / "models" / self.model))

    def load(self, env: Any, model_path: str | Path | None = None) -> Any:
        """Load the agent (``model_path``, default the shipped model) as a predictor for ``env``."""
        from agents.policy import load_policy

        return load_policy(env, self.default_model() if model_path is None else model_path)


#: The learned policies by name, in table order.
LEARNED: Final[dict[str, LearnedPolicySpec]] = {s.name: s for s in (
    LearnedPolicySpec("residual-ppo", "residual PPO", "residual_ppo",
                      "PPO residual on TD-LnSMC (table 2 gains)"),
    LearnedPolicySpec("residual-ppo-tde", "residual PPO on TDE", "residual_ppo_tde",
                      "PPO residual on TD-LnSMC + time-delay estimation (table 2 gains)"),
)}
