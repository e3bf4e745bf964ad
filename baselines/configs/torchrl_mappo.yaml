# TorchRL MAPPO for `python train.py --backend torchrl --algo mappo` (baselines/torchrl_backend.py):
# one actor shared by every robot, a centralised critic on the global state (env.state(), every robot's rows).
# One section per action level. Keys (anything else is an error):
#   n_timesteps       robot-steps (env steps x robots) to train for
#   env               environment options (see swarm_env.parallel_env; black_death is always on)
#   the fields of baselines.torchrl_backend.TorchRLConfig: frames_per_batch (env steps per
#   update, each of every robot), epochs, minibatch (env steps), gamma, lmbda (GAE), clip,
#   entropy, lr, hidden (both networks' two layers), max_grad_norm, n_worlds (worlds stepped
#   together in one call of the engine, a divisor of frames_per_batch; null: one world),
#   reward_scale (the rewards GAE and the critic see, x; default 1), normalize_advantage
#   (standardise each minibatch's advantages; default false)
torque:
  n_timesteps: 200000
  env:
    episode_seconds: 10.0
    reward:
      w_angle: 1.0          # as in ppo.yaml: weigh the wheel-angle error like the speed error
      w_slip: 1.0
  frames_per_batch: 1000   # 50 env steps of each of 20 worlds
  n_worlds: 20
  epochs: 4
  minibatch: 250
  gamma: 0.95
  lmbda: 0.9
  clip: 0.2
  entropy: 0.001
  lr: !!float 3e-4
  hidden: 64
  max_grad_norm: 1.0

velocity:                   # as ppo.yaml's: a 10 Hz residual over the 100 Hz DPD and PD
  n_timesteps: 200000
  env:
    episode_seconds: 20.0
    policy_period: 0.1
    residual: true          # the action corrects the DPD's command: a zero action is the paper's DPD
    reward:
      w_formation: 1.0
      w_action: 0.01
      w_collision: 4.0
  frames_per_batch: 400     # 40 s of 10 Hz steps: 5 s of each of 8 worlds
  n_worlds: 8
  epochs: 10
  minibatch: 100
  gamma: 0.95
  lmbda: 0.95
  clip: 0.2
  entropy: 0.0
  lr: !!float 3e-4
  hidden: 64
  max_grad_norm: 1.0
