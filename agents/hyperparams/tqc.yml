# TQC (sb3-contrib) hyperparameters in rl-zoo3's layout (the same env ids and env_kwargs as ppo.yml). Off-policy:
# one update of batch_size transitions per gradient step, gradient_steps per vector step of n_envs
# plants. For the same-budget comparison with PPO (reports/residual).
FFSMResidual-v0: &residual
  n_envs: 16
  n_timesteps: !!float 6e5
  policy: 'MlpPolicy'
  learning_rate: !!float 3e-4
  buffer_size: 300000
  learning_starts: 10000
  batch_size: 256
  tau: 0.005
  gamma: 0.98
  train_freq: 1
  gradient_steps: 2
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  top_quantiles_to_drop_per_net: 2
  policy_kwargs: "dict(log_std_init=-2.0, net_arch=[64, 64], n_quantiles=25)"
  env_kwargs:
    period: 10
    residual_limit: 50.0
    randomize: true
    scenarios: [time-varying, constant]

FFSMResidualTDE-v0:
  <<: *residual
