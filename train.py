"""Train an RL controller shared by all robots with stable-baselines3.

    python train.py --help
    python train.py --out results/train                     # PPO, torque level, shipped config
    python train.py --out results/train_rand --randomize-mass 0.3 \
        --randomize-friction 0.5 2.0 --randomize-motor 0.2 --range-noise 0.01

See ``baselines/training.py`` for what is written, and ``docs/training.md`` for a recorded run.
"""

import os

# Before torch or numba load the OpenMP runtime (both use one libgomp): threads that wait
# sleep instead of spinning, so training beside other processes keeps its speed
# (docs/performance.md, "On a busy machine"). Set OMP_WAIT_POLICY yourself to override.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from baselines.train_cli import main  # noqa: E402

if __name__ == "__main__":
    raise SystemExit(main())
