# PPO hyperparameters per action level, in the rl-zoo3 style: every key but the ones
# listed under "swarm_env keys" in train.py goes to the SB3 algorithm's constructor;
# policy_kwargs is a Python expression, as in rl-zoo3.
torque:
  n_timesteps: !!float 2e7      # about 5 minutes on 2 cores
  n_worlds: 32
  env:                      # environment options (see swarm_env.parallel_env)
    episode_seconds: 10.0
    reward:                 # RewardParams: weigh the wheel-angle error like the speed error
      w_angle: 1.0          # (the default 0.1 learns speed tracking but lets e_t drift)
      w_slip: 1.0           # and wheel spin like both (without it PPO slipped 41 % of the
                            # wheel-time in the randomised comparison, pd_ff 17 %)
  normalize: true           # VecNormalize on observations (rewards are already scaled)
  policy: MlpPolicy
  n_steps: 64               # per sub-env: 64 x 32 worlds x 21 robots = 43,008 samples per update
  batch_size: 10752
  n_epochs: 5
  learning_rate: !!float 1e-3
  gamma: 0.95
  gae_lambda: 0.9
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), log_std_init=-1.5)"

velocity:                   # the recipe of models/ppo_velocity: a 10 Hz residual over the 100 Hz DPD and PD
  n_timesteps: !!float 3e6  # policy steps (robot-steps at 10 Hz); about 7 min on 2 cores
  n_worlds: 32
  env:
    episode_seconds: 20.0
    policy_period: 0.1      # one action per 0.1 s, held over 10 control periods
    residual: true          # the action corrects the DPD's command: a zero action is the paper's DPD
    reward:
      w_formation: 1.0      # (e_delta / SR)^2, summed over the 10 periods
      w_action: 0.01        # keeps the correction small where the DPD does well
      w_collision: 4.0      # contacts cost four times the default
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
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), log_std_init=-2.0)"  # small exploration about the DPD
