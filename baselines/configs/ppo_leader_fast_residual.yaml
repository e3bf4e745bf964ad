# A variant where the DPD loses followers (models/ppo_leader_fast_residual): the leader at
# 0.2 m/s, 2.5x the scenario's 0.08 m/s. The DPD with the leader spring at 100 Hz loses
# followers on most validation seeds even with its gains tuned for this variant
# (docs/results/tune_leader_fast: `make tune-leader-fast`). The policy corrects that tuned
# DPD (residual, inside the env every control period), so a zero action is the strongest
# analytic controller of the variant and learning starts from it.
velocity:
  n_timesteps: !!float 8e6  # policy steps (robot-steps at 10 Hz)
  n_worlds: 16
  env:
    scenario: leader
    leader_speed: 0.2       # m/s at the path's peak (robots: v_max 0.3 m/s)
    episode_seconds: 60.0
    policy_period: 0.1      # one action per 0.1 s, held over 10 control periods
    residual: true          # the action corrects the DPD's command (leader terms included)
    dpd:                    # the tuned gains of docs/results/tune_leader_fast/best_gains.json
      k_dp: 2.5317642867143944
      k_dd: 0.09679501760427833
      lam: 2.252099278458193
    reward:
      w_action: 0.05        # keeps the correction small where the tuned DPD does well
      w_collision: 4.0      # contacts cost four times the default
  normalize: true
  normalize_reward: true
  policy: MlpPolicy
  n_steps: 32
  batch_size: 2688          # 32 steps x 16 worlds x 21 robots = 10,752 samples per update
  n_epochs: 10
  learning_rate: !!float 1e-4
  gamma: 0.98               # a 5 s horizon at 10 Hz: a follower is lost seconds after it falls behind
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), log_std_init=-2.0)"
