"""The learned residual agent on top of a sliding-mode controller: interface, envs, training, policy.

``load_policy(env)`` loads the shipped residual PPO agent as a predictor for ``env``; the training
envs (:mod:`agents.vec_env`) and :mod:`agents.training` need the ``rl`` extra (torch, SB3).
"""

from gymnasium.envs.registration import register
from gymnasium.envs.registration import registry as gym_registry

from agents import _kernel_package  # noqa: F401  (first: the kernels' cache knows its sources)
from agents.core import REWARD_TERMS, ResidualCore, base_controller
from agents.env import (
    ADAPTIVE_IDS,
    AGENT_IDS,
    RESIDUAL_IDS,
    RESIDUAL_PRESETS,
    ResidualTrackEnv,
    make_residual_env,
    residual_setup,
)
from agents.interface import (
    DEPLOYMENT_FIELDS,
    OBSERVATION_FIELDS,
    ResidualConfig,
    observation_fields,
    observation_size,
)
from agents.policy import ResidualPolicy, load_policy, shipped_model
from agents.registry import LEARNED, LearnedPolicySpec

for _id, _base in RESIDUAL_IDS.items():
    if _id not in gym_registry:
        _pinned = {"gains_preset": RESIDUAL_PRESETS[_id]} if _id in RESIDUAL_PRESETS else {}
        register(id=_id, entry_point="agents.env:make_residual_env", kwargs={"base": _base, **_pinned})
for _id, _base in ADAPTIVE_IDS.items():
    if _id not in gym_registry:
        register(id=_id, entry_point="agents.adaptive:make_adaptive_env", kwargs={"base": _base})

__all__ = [
    "ADAPTIVE_IDS",
    "AGENT_IDS",
    "DEPLOYMENT_FIELDS",
    "RESIDUAL_IDS",
    "RESIDUAL_PRESETS",
    "LEARNED",
    "OBSERVATION_FIELDS",
    "REWARD_TERMS",
    "LearnedPolicySpec",
    "ResidualConfig",
    "ResidualCore",
    "ResidualPolicy",
    "ResidualTrackEnv",
    "base_controller",
    "load_policy",
    "make_residual_env",
    "observation_fields",
    "observation_size",
    "residual_setup",
    "shipped_model",
]
