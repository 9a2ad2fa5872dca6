# PPO hyperparameters in rl-zoo3's layout: one section per registered env id (agents/env.py).
# One agent step is `period` physics steps (10 ms), so an episode is 2000 agent steps and gamma 0.98
# looks about 0.5 s ahead. env_kwargs are the keywords of agents.env.make_residual_env: the residual
# interface (agents.interface.ResidualConfig), the per-episode randomization of the disturbance and
# model mismatch (Randomization() defaults), the reference scenarios trained on and the noise.
FFSMResidual-v0: &residual
  n_envs: 16
  n_timesteps: !!float 2e6
  policy: 'MlpPolicy'
  n_steps: 256          # x 16 envs = 4096 agent steps per update
  batch_size: 512
  n_epochs: 5
  gamma: 0.98
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  # Falls linearly from 3e-4 to 0 over the run (rl-zoo3's schedule syntax; docs/residual_agent.md).
  learning_rate: lin_3e-4
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  # log_std_init -2: exploration std 0.14 of the residual bound (7 N m) at the start.
  policy_kwargs: "dict(log_std_init=-2.0, net_arch=dict(pi=[64, 64], vf=[64, 64]))"
  env_kwargs:
    period: 10
    residual_limit: 50.0
    randomize: true
    scenarios: [time-varying, constant]

FFSMResidualTDE-v0:
  <<: *residual
  # The merge is shallow: the whole env_kwargs block. This agent observes the period means of e, edot
  # and S and not the time-delay estimate (docs/residual_agent.md, "Observing less noise"). Its noise
  # gate ("A noise gate"; exactly open on these noise-free plants) is a deployment setting of the
  # residual-ppo-tde policy (agents/registry.py), applied when a model is loaded, not set here.
  env_kwargs:
    period: 10
    residual_limit: 50.0
    randomize: true
    scenarios: [time-varying, constant]
    period_means: true
    observe_estimate: false

FFSMResidualTuned-v0:
  # The residual on TD-LnSMC with the tuned gains (tdlnsmc-tuned, from the id): FFSMResidual-v0's
  # recipe unchanged, to ask whether learning adds anything to what tuning the gains gives
  # (docs/residual_agent.md, "A residual on the tuned gains").
  <<: *residual

FFSMAdaptive-v0:
  # The adaptive agent (docs/adaptive_agent.md): a gain schedule on the TDE peer tuned on the deployment
  # mix (tdlnsmc-tde-tuned, from the id), every parameter of its law in log space (1/4x..4x, filtered
  # between periods), plus the bounded torque residual, trained on the deployment mix (sensors and
  # actuators drawn per episode) and on the score itself (the summed IAE and IATE over the base's on the
  # same episode), the torque variation beyond the base's a penalty. PPO settings as above.
  <<: *residual
  env_kwargs:
    period: 10
    residual_limit: 50.0
    randomize: true
    deployment: true
    scenarios: [time-varying, constant, random-reference, random-reference]
    schedule: [k1, k2, beta, k_reach, tde_alpha, tde_bound]
    period_means: true
    relative: false
    score_reward: true
    w_residual: 0.0
    w_change: 0.0
    w_variation: 1.0

FFSMAdaptiveTV-v0:
  # FFSMAdaptive-v0's recipe with one lever moved (docs/adaptive_agent.md, "A stricter torque penalty"):
  # each N m of torque variation beyond the base's costs ten times as much (w_variation 10, not 1).
  <<: *residual
  env_kwargs:
    period: 10
    residual_limit: 50.0
    randomize: true
    deployment: true
    scenarios: [time-varying, constant, random-reference, random-reference]
    schedule: [k1, k2, beta, k_reach, tde_alpha, tde_bound]
    period_means: true
    relative: false
    score_reward: true
    w_residual: 0.0
    w_change: 0.0
    w_variation: 10.0

FFSMAdaptiveSchedule-v0:
  # FFSMAdaptive-v0's recipe with one lever moved (docs/adaptive_agent.md, "The schedule alone"): no
  # torque residual, the action is the six multipliers only (the exploration of the residual alone
  # raises the torque variation 37 % above the base's on average).
  <<: *residual
  env_kwargs:
    period: 10
    residual_limit: 50.0
    randomize: true
    deployment: true
    scenarios: [time-varying, constant, random-reference, random-reference]
    schedule: [k1, k2, beta, k_reach, tde_alpha, tde_bound]
    period_means: true
    relative: false
    score_reward: true
    w_residual: 0.0
    w_change: 0.0
    w_variation: 1.0
    torque_residual: false

FFSMAdaptiveLagrange-v0:
  # FFSMAdaptive-v0's recipe with one lever moved (docs/adaptive_agent.md, "The torque limit as a
  # constraint"): the training's torque-variation weight is a Lagrange multiplier, from FFSMAdaptive-v0's
  # 1 at the start, raised by dual ascent while the training episodes exceed the base's variation by more
  # than 2 % on average (agents.training.constraint); the validation that selects the model prices the
  # deterministic policy's excess at w_variation 10 (FFSMAdaptiveTV-v0's weight).
  <<: *residual
  callback:
    - agents.training.constraint.TorqueMultiplier: {initial: 1.0, rate: 1.0, target: 0.02, maximum: 20.0}
  env_kwargs:
    period: 10
    residual_limit: 50.0
    randomize: true
    deployment: true
    scenarios: [time-varying, constant, random-reference, random-reference]
    schedule: [k1, k2, beta, k_reach, tde_alpha, tde_bound]
    period_means: true
    relative: false
    score_reward: true
    w_residual: 0.0
    w_change: 0.0
    w_variation: 10.0

FFSMAdaptiveTuned-v0:
  # The adaptive agent's recipe on the other base the design measures: TD-LnSMC tuned on the deployment
  # mix (tdlnsmc-tuned, from the id), whose law has no time-delay estimate, so the schedule is its four
  # gains (docs/adaptive_agent.md, "Which base").
  <<: *residual
  env_kwargs:
    period: 10
    residual_limit: 50.0
    randomize: true
    deployment: true
    scenarios: [time-varying, constant, random-reference, random-reference]
    schedule: [k1, k2, beta, k_reach]
    period_means: true
    relative: false
    score_reward: true
    w_residual: 0.0
    w_change: 0.0
    w_variation: 1.0

FFSMResidualMix-v0:
  # The mission's agent (FFSMResidual-v0's recipe unchanged) trained on the deployment mix: sensors and
  # actuators drawn per episode (docs/adaptive_agent.md, "The residual agent on the mix").
  <<: *residual
  env_kwargs:
    period: 10
    residual_limit: 50.0
    randomize: true
    deployment: true
    scenarios: [time-varying, constant]
