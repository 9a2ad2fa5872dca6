"""The learned residual agent on top of a sliding-mode controller: interface, envs, training, policy.

``load_policy(env)`` loads the shipped residual PPO agent as a predictor for ``env``; the training
envs (:mod:`agents.vec_env`) and :mod:`agents.training` need the ``rl`` extra (torch, SB3).
"""

from agents.core import REWARD_TERMS, ResidualCore, base_controller
from agents.env import ResidualTrackEnv
from agents.interface import OBSERVATION_FIELDS, ResidualConfig, observation_size
from agents.policy import ResidualPolicy, load_policy, shipped_model
from agents.registry import LEARNED, LearnedPolicySpec

__all__ = [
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
    "observation_size",
    "shipped_model",
]
