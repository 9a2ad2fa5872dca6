"""The residual agent: interface equivalences, a tiny training run, loading, bad configuration."""

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import torch  # noqa: E402

import ffsm_gym  # noqa: E402, F401
from agents import ResidualConfig, ResidualTrackEnv, load_policy, shipped_model  # noqa: E402
from agents.training import TrainSettings, train  # noqa: E402
from agents.vec_env import ResidualVecEnv  # noqa: E402
from baselines import make_controller  # noqa: E402

DURATION = 0.3  # s: 300 physics steps, 30 agent steps
TINY_HP = ("FFSMResidual-v0:\n  n_envs: 2\n  n_timesteps: {steps}\n  policy: MlpPolicy\n  n_steps: 64\n"
           "  batch_size: 64\n  n_epochs: 2\n  normalize: \"{{'norm_obs': True, 'norm_reward': True}}\"\n"
           "  policy_kwargs: \"dict(log_std_init=-2.0, net_arch=[16])\"\n"
           "  env_kwargs:\n    period: 10\n    residual_limit: 50.0\n    randomize: true\n")


def tdlnsmc_trajectory(seed=0, every=10):
    env = gym.make("FFSMTrack-v0", duration=DURATION)
    ctrl = make_controller("tdlnsmc", env)
    obs, _ = env.reset(seed=seed)
    qs = []
    for k in range(round(DURATION / env.unwrapped.dt)):
        action, _ = ctrl.predict(obs, episode_start=np.array([k == 0]))
        obs, _, _, _, info = env.step(action)
        if k % every == every - 1:
            qs.append(info["q"].copy())
    return np.array(qs)


def test_zero_residual_reproduces_tdlnsmc_exactly():
    env = ResidualTrackEnv(gym.make("FFSMTrack-v0", duration=DURATION))
    env.reset(seed=0)
    qs, done = [], False
    while not done:
        _, _, terminated, truncated, info = env.step(np.zeros(3))
        qs.append(info["q"].copy())
        np.testing.assert_array_equal(info["tau_residual"], 0.0)
        done = terminated or truncated
    np.testing.assert_array_equal(np.array(qs), tdlnsmc_trajectory())


def test_batched_training_env_matches_the_single_wrapper():
    vec = ResidualVecEnv(3, duration=DURATION)
    vec.seed(5)
    obs_v = vec.reset()
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (30, 3, 3)).astype(np.float32)
    single = ResidualTrackEnv(gym.make("FFSMTrack-v0", duration=DURATION))
    obs_s, _ = single.reset(seed=6)
    np.testing.assert_array_equal(obs_v[1], obs_s)
    for k in range(29):
        obs_v, rew_v, done_v, _ = vec.step(actions[k])
        obs_s, rew_s, *_ = single.step(actions[k, 1])
        np.testing.assert_allclose(obs_v[1], obs_s, rtol=1e-6, atol=1e-6)
        assert rew_v[1] == pytest.approx(rew_s, rel=1e-6)
    obs_v, rew_v, done_v, infos = vec.step(actions[29])
    assert done_v.all() and infos[1]["TimeLimit.truncated"]
    assert "terminal_observation" in infos[1]


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("train")
    hp = tmp / "ppo.yml"
    hp.write_text(TINY_HP.format(steps=256))
    settings = TrainSettings(out=tmp, hyperparams=hp, seed=3, run_name="tiny", eval_freq=128,
                             checkpoint_freq=128, progress_bar=False)
    return train(settings)


def _parameters(agent_dir):
    from stable_baselines3 import PPO

    return PPO.load(agent_dir / "model.zip", device="cpu").policy.state_dict()


def test_resume_from_a_checkpoint_equals_the_uninterrupted_run(tmp_path):
    """Three rollouts straight through, or one, a checkpoint, a new process-like resume, two more."""
    import shutil

    hp = tmp_path / "ppo.yml"
    hp.write_text(TINY_HP.format(steps=384))
    common = {"hyperparams": hp, "seed": 7, "eval_freq": 10_000, "checkpoint_freq": 128,
              "progress_bar": False}
    straight = train(TrainSettings(out=tmp_path / "a", run_name="run", **common))
    checkpoint = straight / "checkpoints" / "step_000000128"
    assert (checkpoint / "resume.pkl").is_file()
    copy = tmp_path / "b" / "run" / "checkpoints" / checkpoint.name
    shutil.copytree(checkpoint, copy)
    resumed = train(TrainSettings(out=tmp_path / "b", resume=copy, **common))
    assert resumed == tmp_path / "b" / "run"
    a, b = _parameters(straight / "final"), _parameters(resumed / "final")
    assert a.keys() == b.keys()
    for key in a:
        torch.testing.assert_close(a[key], b[key], rtol=0, atol=0, msg=key)
    start = _parameters(checkpoint)
    assert any(not torch.equal(start[k], a[k]) for k in a)  # training did move them


def test_tiny_training_run_saves_and_reloads(tiny_run):
    for sub in ("final", "best"):
        config = json.loads((tiny_run / sub / "config.json").read_text())
        assert config["seed"] == 3 and config["residual"]["period"] == 10
    assert config["num_timesteps"] >= 0
    assert (tiny_run / "eval" / "evaluations.npz").is_file()
    assert json.loads((tiny_run / "train_time.json").read_text())["timesteps"] == 256
    env = gym.make("FFSMTrack-v0", duration=DURATION)
    policy = load_policy(env, tiny_run / "final")
    obs, _ = env.reset(seed=0)
    action, state = policy.predict(obs, episode_start=np.array([True]))
    assert action.shape == (3,) and state is None


def test_policy_on_the_plain_env_equals_the_training_interface(tiny_run):
    """ResidualPolicy (1 ms, for evaluation) and ResidualTrackEnv + model (training) agree."""
    env = gym.make("FFSMTrack-v0", duration=DURATION)
    policy = load_policy(env, tiny_run / "final")
    with torch.no_grad():  # make the residual clearly non-zero
        policy.model.policy.action_net.bias.fill_(0.4)
    obs, _ = env.reset(seed=0)
    q_policy = []
    for k in range(round(DURATION / 0.001)):
        action, _ = policy.predict(obs, episode_start=np.array([k == 0]))
        obs, _, _, _, info = env.step(action)
        if k % 10 == 9:
            q_policy.append(info["q"].copy())
    wrapped = ResidualTrackEnv(gym.make("FFSMTrack-v0", duration=DURATION))
    agent_obs, _ = wrapped.reset(seed=0)
    q_train, done = [], False
    while not done:
        action, _ = policy.model.predict(policy.normalize(agent_obs[None]), deterministic=True)
        agent_obs, _, terminated, truncated, info = wrapped.step(np.clip(action[0], -1, 1))
        q_train.append(info["q"].copy())
        done = terminated or truncated
    np.testing.assert_array_equal(np.array(q_policy), np.array(q_train))
    assert np.abs(np.array(q_train) - tdlnsmc_trajectory()).max() > 1e-4  # the residual acted


def test_shipped_model_loads_and_runs_an_episode():
    assert shipped_model().is_dir()
    env = gym.make("FFSMTrack-v0", duration=DURATION)
    policy = load_policy(env)
    obs, _ = env.reset(seed=0)
    for k in range(300):
        action, _ = policy.predict(obs, episode_start=np.array([k == 0]))
        obs, _, terminated, truncated, info = env.step(action)
        assert not terminated
    assert truncated


def test_corrupted_model_file_names_the_file(tiny_run, tmp_path):
    import shutil

    bad = tmp_path / "bad"
    shutil.copytree(tiny_run / "final", bad)
    (bad / "model.zip").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="model.zip"):
        load_policy(gym.make("FFSMTrack-v0"), bad)
    (bad / "config.json").write_text("{")
    with pytest.raises(ValueError, match="config.json"):
        load_policy(gym.make("FFSMTrack-v0"), bad)
    (bad / "vecnormalize.pkl").unlink()
    with pytest.raises(FileNotFoundError, match="vecnormalize.pkl"):
        load_policy(gym.make("FFSMTrack-v0"), bad)
    with pytest.raises(FileNotFoundError, match="no agent directory"):
        load_policy(gym.make("FFSMTrack-v0"), tmp_path / "nowhere")


@pytest.mark.parametrize(
    ("make", "field"),
    [
        (lambda: ResidualConfig(period=2.5), "period"),
        (lambda: ResidualConfig(period=0), "period"),
        (lambda: ResidualConfig(residual_limit=-1.0), "residual_limit"),
        (lambda: ResidualConfig(w_sq=-1.0), "w_sq"),
        (lambda: ResidualConfig.from_seconds(0.0105, 0.001), "whole number"),
        (lambda: ResidualTrackEnv(gym.make("Pendulum-v1")), "FFSMTrack"),
    ],
)
def test_bad_configuration_raises(make, field):
    with pytest.raises(ValueError, match=field):
        make()


def test_bad_hyperparameter_file(tmp_path):
    from agents.training import load_hyperparams

    hp = tmp_path / "ppo.yml"
    hp.write_text("FFSMResidual-v0:\n  n_step: 64\n")
    with pytest.raises(ValueError, match="n_step"):
        load_hyperparams(hp)
    with pytest.raises(FileNotFoundError, match="missing.yml"):
        load_hyperparams(tmp_path / "missing.yml")
    assert Path(hp).exists()
