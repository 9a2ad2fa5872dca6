# PPO hyperparameters in rl-zoo3's layout: one section per env id.
# FFSMResidual-v0 is the residual agent on top of TD-LnSMC (agents/residual.py): one agent step is
# 10 physics steps (10 ms), so an episode is 2000 agent steps and gamma 0.99 looks ~1 s ahead.
FFSMResidual-v0:
  n_envs: 16
  n_timesteps: !!float 1e6
  policy: 'MlpPolicy'
  n_steps: 256          # x 16 envs = 4096 agent steps per update
  batch_size: 512
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  learning_rate: !!float 3e-4
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  # log_std_init -2: exploration std 0.14 of the residual bound (7 N m) at the start.
  policy_kwargs: "dict(log_std_init=-2.0, net_arch=dict(pi=[64, 64], vf=[64, 64]))"
  # The residual interface (agents.residual.ResidualConfig) and whether to randomize the
  # disturbance and model mismatch per episode (ffsm_gym.randomization.Randomization defaults).
  env_kwargs:
    period: 10
    residual_limit: 50.0
    gains_preset: paper-high
    randomize: true
