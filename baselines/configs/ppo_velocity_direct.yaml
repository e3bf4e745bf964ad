# The direct recipe (models/ppo_velocity_direct): the policy replaces the DPD outright, a
# 10 Hz command over the 100 Hz PD. It forms a lattice but never comes to rest (docs/training.md).
velocity:                   # a 10 Hz policy over the 100 Hz PD
  n_timesteps: !!float 3e6  # policy steps (robot-steps at 10 Hz); about 4.5 min on 2 cores
  n_worlds: 32
  env:
    episode_seconds: 20.0
    policy_period: 0.1      # one action per 0.1 s, held over 10 control periods
    reward:
      w_formation: 1.0      # (e_delta / SR)^2, summed over the 10 periods
      w_action: 0.0005      # the default 0.01 outweighs the formation term near the lattice
  normalize: true
  normalize_reward: true    # VecNormalize on returns too: the formation term is small near the end
  policy: MlpPolicy
  n_steps: 32               # 3.2 s of policy steps x 672 robots = 21,504 samples per update
  batch_size: 5376
  n_epochs: 10
  learning_rate: !!float 3e-4
  gamma: 0.95               # a 2 s horizon at 10 Hz
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), log_std_init=-1.0)"
