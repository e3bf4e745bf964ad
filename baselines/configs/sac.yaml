# SAC hyperparameters per action level (rl-zoo3 style). SAC takes one gradient step per
# environment step of all sub-envs together, so it wants fewer worlds than PPO.
torque:
  n_timesteps: !!float 1e6
  n_worlds: 2
  env:
    episode_seconds: 10.0
  normalize: true
  policy: MlpPolicy
  learning_rate: !!float 1e-3
  buffer_size: 1000000
  batch_size: 1024
  learning_starts: 5000
  train_freq: 1
  gradient_steps: 2
  gamma: 0.95
  tau: 0.01
  policy_kwargs: "dict(net_arch=[64, 64])"

velocity:
  n_timesteps: !!float 1e6
  n_worlds: 2
  env:
    episode_seconds: 20.0
  normalize: true
  policy: MlpPolicy
  learning_rate: !!float 3e-4
  buffer_size: 1000000
  batch_size: 1024
  learning_starts: 5000
  train_freq: 1
  gradient_steps: 2
  gamma: 0.99
  policy_kwargs: "dict(net_arch=[64, 64])"
