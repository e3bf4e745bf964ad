"""Train an RL tracking controller with stable-baselines3 (one policy shared by all robots).

Not yet implemented: the training entry point arrives with the training issue. The
environment (``swarm_env.parallel_env``) and the paper's reference controller
(``python -m baselines.reproduce``) are usable now.
"""

import sys

if __name__ == "__main__":
    sys.stderr.write("train.py: training is not implemented yet (see the README's roadmap)\n")
    raise SystemExit(2)
