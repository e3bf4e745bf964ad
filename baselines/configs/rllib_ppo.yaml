# Ray RLlib PPO (new API stack) for `python train.py --backend rllib`, section "rllib",
# used at both action levels. Keys (anything else is an error):
#   n_timesteps              robot-steps (agent steps) to train for
#   env                      environment options (see swarm_env.parallel_env)
#   num_envs_per_env_runner  worlds each env runner steps (--n-worlds overrides)
#   metrics_num_episodes_for_smoothing  episodes the reported mean return is taken over
#   model                    ray.rllib DefaultModelConfig fields (one network per robot, shared)
#   training                 PPOConfig.training(...) keyword arguments; batch sizes count
#                            robot-steps (count_steps_by="agent_steps")
rllib:
  n_timesteps: !!float 1e6
  env:
    episode_seconds: 10.0
    reward:
      w_angle: 1.0          # as in ppo.yaml: weigh the wheel-angle error like the speed error
  num_envs_per_env_runner: 1
  metrics_num_episodes_for_smoothing: 10
  model:
    fcnet_hiddens: [64, 64]
    fcnet_activation: tanh
    vf_share_layers: false  # separate policy and value networks, as ppo.yaml (pi and vf [64, 64])
  training:
    train_batch_size_per_learner: 8400   # 400 control periods x 21 robots
    minibatch_size: 2100
    num_epochs: 5
    lr: !!float 3e-4
    gamma: 0.95
    lambda_: 0.9
    clip_param: 0.2
    use_kl_loss: false      # the clipped objective alone, as SB3's PPO
    vf_clip_param: !!float 1e6   # returns are in the hundreds: RLlib's default (10) stalls the critic
    entropy_coeff: 0.0
    grad_clip: 0.5
