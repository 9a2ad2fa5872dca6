"""ffsm-gym: a planar free-floating space manipulator tracking benchmark for Gymnasium.

Importing the package registers ``FFSMTrack-v0`` (20 s episodes at 1 ms, ``max_episode_steps=20000``).
"""

from gymnasium.envs.registration import register, registry

# First: the kernels' on-disk cache must know its sources before any kernel is compiled or loaded.
from ffsm_gym import kernel_cache  # noqa: F401, I001
from ffsm_gym.params import Body, ChainParams, Disturbance, UnknownDynamics

__all__ = ["Body", "ChainParams", "Disturbance", "UnknownDynamics", "__version__"]
__version__ = "0.1.0"

if "FFSMTrack-v0" not in registry:
    register(
        id="FFSMTrack-v0",
        entry_point="ffsm_gym.env:FFSMTrackEnv",
        vector_entry_point="ffsm_gym.vector:FFSMTrackVectorEnv",
        max_episode_steps=20_000,
    )
