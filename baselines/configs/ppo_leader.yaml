# PPO for the "leader" scenario (train.py --scenario leader takes this file by default; the
# torque section of ppo.yaml serves the torque level). Read as ppo.yaml is.
# direct (not residual): a 10 Hz policy over the 100 Hz PD in place of the DPD + leader spring
velocity:
  n_timesteps: !!float 6e6  # about 4.5 min on 2 shared cores with --torch-threads 1
  n_worlds: 16
  env:
    scenario: leader
    episode_seconds: 60.0
    policy_period: 0.1
    reward:
      w_action: 0.0005      # as ppo_velocity_direct.yaml (the default 0.01 outweighs the rest)
  normalize: true
  normalize_reward: true
  policy: MlpPolicy
  n_steps: 32
  batch_size: 2688          # 32 steps x 16 worlds x 21 robots = 10,752 samples per update
  n_epochs: 10
  learning_rate: !!float 3e-4
  gamma: 0.95
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), log_std_init=-1.0)"
