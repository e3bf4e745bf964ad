# TorchRL MAPPO over the tuned DPD (models/mappo_velocity_residual_tuned): the env, reward and
# budget of ppo_velocity_residual_tuned_edges.yaml (a 10 Hz correction of the DPD with the gains
# of docs/results/tune_formation/best_gains.json, running in the env every control period, so a
# zero action is `dpd_tuned`; 30 s episodes; the bad-edge term), with MAPPO's centralised critic
# and the scales of torchrl_mappo_velocity_direct_norm.yaml, and a small initial exploration
# (init_scale 0.135: SB3's log_std_init -2) so that learning starts near the base.
velocity:
  n_timesteps: !!float 3e6  # robot-steps at 10 Hz
  env:
    episode_seconds: 30.0
    policy_period: 0.1
    residual: true
    dpd:
      k_dp: 2.638121365642205
      k_dd: 0.12865780557492926
      lam: 17.4694800653504
    reward:
      w_formation: 1.0
      formation_power: 1.0
      w_edges: 1.0
      w_action: 0.05
      w_collision: 4.0
  frames_per_batch: 1024    # 32 policy steps of each of 32 worlds
  n_worlds: 32
  epochs: 10
  minibatch: 256
  gamma: 0.95
  lmbda: 0.95
  clip: 0.2
  entropy: 0.0
  lr: !!float 3e-4
  hidden: 64
  max_grad_norm: 1.0
  reward_scale: 0.05
  normalize_advantage: true
  init_scale: 0.135
