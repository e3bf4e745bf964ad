# Residual PPO over the tuned computed torque in the "slippery" regime of baselines.regimes
# (floor friction mu = 0.3; docs/training.md "A regime where tracking matters"): the action
# corrects the tracker's voltages (baselines.residual), so a zero action is the strongest
# analytic tracker there, its gains tuned on validation seeds (docs/results/regimes).
torque:
  residual_over: computed_torque@docs/results/regimes/tracker_gains.json
  n_timesteps: !!float 2e7      # about 5 minutes on 2 cores
  n_worlds: 32
  env:                      # environment options (see swarm_env.parallel_env)
    episode_seconds: 10.0
    mu: 0.3                 # the slippery floor (the default floor: 0.8)
    reward:                 # RewardParams: weigh the wheel-angle error like the speed error
      w_angle: 1.0          # (the default 0.1 learns speed tracking but lets e_t drift)
      w_slip: 1.0           # and wheel spin like both (without it PPO slipped 41 % of the
                            # wheel-time in the randomised comparison, pd_ff 17 %)
  normalize: true           # VecNormalize on observations (rewards are already scaled)
  policy: MlpPolicy
  n_steps: 64               # per sub-env: 64 x 32 worlds x 21 robots = 43,008 samples per update
  batch_size: 10752
  n_epochs: 5
  learning_rate: !!float 3e-4
  gamma: 0.95
  gae_lambda: 0.9
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), log_std_init=-3.0)"  # small corrections first
