"""The trained residual agent as a 1 ms predictor, and its files on disk.

A saved agent is a directory with ``model.zip`` (the SB3 PPO model), ``vecnormalize.pkl`` (the
observation statistics it was trained with) and ``config.json`` (the exact training configuration).
:func:`load_policy` turns it into a :class:`ResidualPolicy`, which runs on the plain ``FFSMTrack-v0``
(single or batched) like the sliding-mode controllers: TD-LnSMC every step, the agent every
``period`` steps, the same observation as in training (:class:`agents.residual.ResidualCore`).
"""

from __future__ import annotations

import json
import os
import pickle
import shutil
import tempfile
from pathlib import Path
from typing import Any, Final

import numpy as np

from agents.residual import ResidualConfig, ResidualCore
from baselines.controllers import TDLnSMC
from baselines.gains import TDLnSMCGains
from ffsm_gym.evaluation import DEFAULT_MODEL  # noqa: F401  (the shipped model; re-exported)
from ffsm_gym.task import split_observation

MODEL_FILES: Final = ("model.zip", "vecnormalize.pkl", "config.json")
#: Version of the directory layout, checked on load.
FORMAT_VERSION: Final = 1


class ResidualPolicy:
    """TD-LnSMC plus the trained residual, with the SB3 predictor protocol at the 1 ms rate.

    ``predict(obs (B, 16) or (16,), state, episode_start, deterministic)`` returns unclipped
    normalized torques (the plant saturates). Internal memory is per batch element; ``state`` is
    ``None``.

    Args:
        model: the PPO model (anything with SB3's ``predict``).
        normalize: maps agent observations to the model's input (the training ``VecNormalize``'s
            ``normalize_obs``), or ``None``.
        controller: TD-LnSMC for the plant.
        config: the residual interface settings used in training.
    """

    def __init__(self, model: Any, normalize: Any, controller: TDLnSMC, config: ResidualConfig) -> None:
        self.model, self.normalize, self.config = model, normalize, config
        self.core = ResidualCore(controller, config, controller.torque_limit)
        self._steps: np.ndarray | None = None

    def reset(self) -> None:
        """Forget every batch element's memory."""
        self.core.memory = None
        self._steps = None

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: np.ndarray | None = None,
                deterministic: bool = True) -> tuple[np.ndarray, None]:
        """Return TD-LnSMC's torque plus the held residual, normalized, for ``observation``."""
        obs = np.asarray(observation, dtype=np.float32)
        single = obs.ndim == 1
        obs = obs[None] if single else obs
        b = obs.shape[0]
        start = np.zeros(b, dtype=bool)
        if episode_start is not None:
            start = np.asarray(episode_start, dtype=bool).reshape(b)
        core = self.core
        if self._steps is None or self._steps.shape[0] != b:
            self._steps, start = np.zeros(b, dtype=np.int64), np.ones(b, dtype=bool)
            core.memory = None
        self._steps[start] = 0
        core.begin(obs, start)  # TD-LnSMC's torque for this step, and memory resets
        decide = self._steps % self.config.period == 0
        if decide.any():
            agent_obs = core.observe(obs)
            if self.normalize is not None:
                agent_obs = self.normalize(agent_obs)
            action, _ = self.model.predict(agent_obs, deterministic=deterministic)
            action = np.clip(np.asarray(action, dtype=np.float64).reshape(b, -1), -1.0, 1.0)
            o = split_observation(obs, core.n)
            core.memory.residual[decide] = action[decide]
            core.memory.previous_error[decide] = (o.q - o.qr)[decide]
        self._steps += 1
        # float64, as the training interface hands it to the plant (a float32 cast would differ)
        total = core.memory.base + core.memory.residual * core.residual_scale
        return (total[0] if single else total), None


def save_agent(directory: str | Path, model: Any, vec_normalize: Any, config: dict[str, Any],
               extra: dict[str, Any] | None = None) -> Path:
    """Write an agent directory atomically (a temporary sibling renamed into place).

    Args:
        directory: the target directory (replaced if it exists).
        model: the SB3 model.
        vec_normalize: the training ``VecNormalize`` (its statistics are saved).
        config: the exact training configuration (JSON-serializable).
        extra: more files, name -> object to pickle (e.g. a checkpoint's ``resume.pkl``).
    """
    directory = Path(directory)
    directory.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{directory.name}.", dir=directory.parent))
    try:
        model.save(tmp / "model.zip")
        vec_normalize.save(str(tmp / "vecnormalize.pkl"))
        (tmp / "config.json").write_text(json.dumps({"format": FORMAT_VERSION, **config}, indent=2) + "\n")
        for name, obj in (extra or {}).items():
            with open(tmp / name, "wb") as f:
                pickle.dump(obj, f, protocol=pickle.HIGHEST_PROTOCOL)
        if directory.exists():
            old = directory.with_name(f".{directory.name}.old")
            shutil.rmtree(old, ignore_errors=True)
            os.replace(directory, old)
            os.replace(tmp, directory)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, directory)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return directory


def read_config(directory: str | Path) -> dict[str, Any]:
    """Return an agent directory's ``config.json``, checking that the directory is complete.

    Raises:
        FileNotFoundError: naming the missing directory or file.
        ValueError: naming the file if it is not a readable agent configuration of this format.
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise FileNotFoundError(f"no agent directory at {directory} (expected {', '.join(MODEL_FILES)})")
    for name in MODEL_FILES:
        if not (directory / name).is_file():
            raise FileNotFoundError(f"agent directory {directory} lacks {name}")
    path = directory / "config.json"
    try:
        config = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path} is not a readable agent configuration: {exc}") from None
    if not isinstance(config, dict) or config.get("format") != FORMAT_VERSION:
        raise ValueError(f"{path} is not an agent configuration of format {FORMAT_VERSION}")
    return config


def load_policy(directory: str | Path, env: Any) -> ResidualPolicy:
    """Load a saved agent as a :class:`ResidualPolicy` for ``env`` (single or batched FFSMTrack).

    The observation statistics are restored with ``training=False`` and ``norm_reward=False``.

    Raises:
        FileNotFoundError: if the directory or one of its files is missing.
        ValueError: naming the file if it is corrupted or incompatible.
    """
    from stable_baselines3 import PPO

    directory = Path(directory)
    config = read_config(directory)
    try:
        residual = ResidualConfig(**config["residual"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{directory / 'config.json'}: bad 'residual' section: {exc}") from None
    try:
        model = PPO.load(directory / "model.zip", device="cpu")
    except Exception as exc:  # SB3 raises many kinds on a damaged zip
        raise ValueError(f"{directory / 'model.zip'} is not a loadable PPO model: {exc}") from None
    try:
        with open(directory / "vecnormalize.pkl", "rb") as f:
            vec_normalize = pickle.load(f)
        vec_normalize.training, vec_normalize.norm_reward = False, False
        normalize = vec_normalize.normalize_obs
    except Exception as exc:
        raise ValueError(f"{directory / 'vecnormalize.pkl'} is not a VecNormalize file: {exc}") from None
    base = env.unwrapped
    if model.observation_space.shape != vec_normalize.observation_space.shape:
        raise ValueError(f"{directory}: model and normalization statistics disagree on the observation")
    controller = TDLnSMC(base.nominal_model, base.dt, base.torque_limit,
                         TDLnSMCGains.preset(residual.gains_preset))
    return ResidualPolicy(model, normalize, controller, residual)
