# Residual learning over the tuned DPD, rewarded by the lattice's edges too
# (models/ppo_velocity_residual_tuned_long): longer, at a lower learning rate: the action
# corrects the command of the DPD with the gains of docs/results/tune_formation/best_gains.json
# (the `dpd_tuned` baseline), which runs inside the env every control period (100 Hz), so a
# zero action is `dpd_tuned` exactly and learning starts from the strongest analytic policy.
# Episodes as long as the benchmark's (30 s), so no horizon is judged that was not trained.
velocity:                   # a 10 Hz correction over the 100 Hz tuned DPD and PD
  n_timesteps: !!float 1e7  # policy steps (robot-steps at 10 Hz)
  n_worlds: 32
  env:
    episode_seconds: 30.0
    policy_period: 0.1      # one action per 0.1 s, held over 10 control periods
    residual: true          # the action corrects the DPD's command
    dpd:                    # the tuned gains (make tune; docs/results/tune_formation/best_gains.json)
      k_dp: 2.638121365642205
      k_dd: 0.12865780557492926
      lam: 17.4694800653504
    reward:
      w_formation: 1.0      # e_delta / SR, summed over the 10 periods
      formation_power: 1.0  # linear: keeps a gradient near the lattice, where edges are judged
      w_edges: 2.0          # the share of the robot's edges off delta by 10 % or more, twice
      w_action: 0.05        # keeps the correction small where the tuned DPD does well
      w_collision: 4.0      # contacts cost four times the default
  normalize: true
  normalize_reward: true
  policy: MlpPolicy
  n_steps: 32               # 3.2 s of policy steps x 672 robots = 21,504 samples per update
  batch_size: 5376
  n_epochs: 10
  learning_rate: !!float 1e-4  # a third of the others: the validation curves at 3e-4 swing by 0.15
  gamma: 0.95               # a 2 s horizon at 10 Hz
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), log_std_init=-2.0)"
