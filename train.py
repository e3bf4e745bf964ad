"""Train an RL controller shared by all robots with stable-baselines3.

    python train.py --help
    python train.py --out results/train                     # PPO, torque level, shipped config
    python train.py --out results/train_rand --randomize-mass 0.3 \
        --randomize-friction 0.5 2.0 --randomize-motor 0.2 --range-noise 0.01

See ``baselines/training.py`` for what is written, and ``docs/training.md`` for a recorded run.
"""

from baselines.training import main

if __name__ == "__main__":
    raise SystemExit(main())
