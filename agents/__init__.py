"""The PPO residual agent on top of TD-LnSMC: interface, batched training env, training, policy."""

from agents.residual import ResidualConfig, ResidualCore, ResidualTrackEnv, observation_size

__all__ = ["ResidualConfig", "ResidualCore", "ResidualTrackEnv", "observation_size"]
