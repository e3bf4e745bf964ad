# PPO for the "obstacles" scenario (train.py --scenario obstacles takes this file by default;
# the torque section of ppo.yaml serves the torque level). Read as ppo.yaml is.
# direct (not residual): a 10 Hz policy over the 100 Hz PD in place of the DPD + navigation
velocity:
  n_timesteps: !!float 5e6  # about 4 min on 2 shared cores with --torch-threads 1
  n_worlds: 32
  env:
    scenario: obstacles
    episode_seconds: 60.0
    policy_period: 0.1
    reward:
      w_action: 0.0005      # as ppo_velocity_direct.yaml (the default 0.01 outweighs the rest)
  normalize: true
  normalize_reward: true
  policy: MlpPolicy
  n_steps: 32
  batch_size: 3072
  n_epochs: 10
  learning_rate: !!float 3e-4
  gamma: 0.95
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), log_std_init=-1.0)"
