# TorchRL MAPPO on the direct velocity recipe, with the scales PPO gets from SB3
# (models/mappo_velocity_direct_norm): rewards scaled by 1/20 for GAE and the critic, and
# advantages standardised per minibatch (without them, models/mappo_velocity_direct did not
# learn in 3 M steps). Otherwise as torchrl_mappo_velocity_direct.yaml:
# TorchRL MAPPO on the direct velocity recipe (ppo_velocity_direct.yaml's env, reward and
# budget): a 10 Hz policy in place of the DPD over the 100 Hz PD, one actor shared by every
# robot, a centralised critic on the global state. `--algo ippo` with this file gives the
# same with a local critic. Keys as in torchrl_mappo.yaml.
velocity:
  n_timesteps: !!float 3e6  # robot-steps at 10 Hz, as the PPO recipe
  env:
    episode_seconds: 20.0
    policy_period: 0.1
    reward:
      w_formation: 1.0
      w_action: 0.0005
  frames_per_batch: 1024    # 32 policy steps of each of 32 worlds: 21,504 robot samples, as PPO's
  n_worlds: 32
  epochs: 10
  minibatch: 256            # 5,376 robot samples, as PPO's batch_size
  gamma: 0.95
  lmbda: 0.95
  clip: 0.2
  entropy: 0.0
  lr: !!float 3e-4
  hidden: 64
  max_grad_norm: 1.0
  reward_scale: 0.05        # about -22 per policy step at the start -> -1.1
  normalize_advantage: true
