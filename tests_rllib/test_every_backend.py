"""SB3, RLlib and TorchRL policies in one ``baselines.compare`` table, on the same seeds.

``.venv-rllib`` holds the three (``make test-rllib`` installs the ``rllib``, ``train`` and
``dev`` extras there: ray's gymnasium pin admits SB3 and TorchRL), so one compare run
scores a policy of each backend, each given as the run directory ``train.py --out`` wrote.
SB3 and TorchRL are imported plainly: a venv that lacks one fails here, not skips.
"""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("ray.rllib")
pytestmark = pytest.mark.filterwarnings("ignore:.*Overriding environment rllib-multi-agent-env-v0")

import stable_baselines3  # noqa: E402, F401
import torchrl  # noqa: E402, F401

import swarm_env as se  # noqa: E402
from baselines import training  # noqa: E402
from baselines.evaluation import evaluate  # noqa: E402
from baselines.policies import load_policy  # noqa: E402
from baselines.reference import ReferencePolicy  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
# every backend on the same env: 4 robots, 2 s episodes (200 control periods), no env section
ENV_FLAGS = ["--n-robots", "4", "--episode-seconds", "2"]
OPTIONS = {"action_level": "torque", "n_robots": 4, "episode_seconds": 2.0}
CONFIGS = {
    "sb3": """\
torque:
  n_timesteps: 1600
  n_worlds: 1
  env: {}
  normalize: true
  policy: MlpPolicy
  n_steps: 100
  batch_size: 200
  n_epochs: 1
  policy_kwargs: "dict(net_arch=dict(pi=[16, 16], vf=[16, 16]))"
""",
    "rllib": """\
rllib:
  n_timesteps: 1600
  env: {}
  num_envs_per_env_runner: 1
  model: {fcnet_hiddens: [16, 16], fcnet_activation: tanh, vf_share_layers: false}
  training: {train_batch_size_per_learner: 800, minibatch_size: 400, num_epochs: 1, lr: 1.0e-3,
             gamma: 0.95, lambda_: 0.9, vf_clip_param: 1.0e+6, use_kl_loss: false}
""",
    "torchrl": """\
torque:
  n_timesteps: 1600
  env: {}
  frames_per_batch: 100
  minibatch: 50
  epochs: 1
  hidden: 16
""",
}
BACKEND_FLAGS = {"sb3": ["--eval-every", "0"], "rllib": ["--backend", "rllib", "--num-env-runners", "0"],
                 "torchrl": ["--backend", "torchrl", "--algo", "mappo"]}
REFERENCE = "reference (paper's PD)"


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    """A tiny run of each backend (1600 robot-steps), its run directory named after it."""
    root = tmp_path_factory.mktemp("backends")
    out = {}
    for backend, text in CONFIGS.items():
        config = root / f"{backend}.yaml"
        config.write_text(text)
        out[backend] = root / backend
        rc = training.main([*BACKEND_FLAGS[backend], "--config", str(config), *ENV_FLAGS, "--seed", "2",
                            "--timesteps", "1600", "--out", str(out[backend])])
        assert rc == 0, backend
    return out


def test_each_backend_trained_on_the_same_env(runs):
    for backend, run in runs.items():
        pol = load_policy(run)  # the run directory, for RLlib too
        assert pol.meta["env_options"] == OPTIONS, backend
        assert pol.name == backend


def test_one_table_holds_a_policy_of_every_backend_on_the_same_seeds(runs, tmp_path):
    out = tmp_path / "cmp"
    cmd = [sys.executable, "-m", "baselines.compare", "--policies", "reference",
           *(str(runs[b]) for b in ("sb3", "rllib", "torchrl")),
           "--seeds", "2", "--no-figures", "--out", str(out)]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=600, env=env)
    assert res.returncode == 0, res.stderr[-3000:]
    sys.stderr.write((out / "comparison.md").read_text())
    data = json.loads((out / "comparison.json").read_text())
    assert list(data["policies"]) == [REFERENCE, "sb3", "rllib", "torchrl"]
    assert data["env_options"] == OPTIONS and data["seeds"] == [1000, 1001]
    table = (out / "comparison.md").read_text()
    assert "| metric | reference (paper's PD) | sb3 | rllib | torchrl |" in table
    # each column is that policy on those seeds: compare's numbers are evaluate()'s, policy by policy
    task = se.make_task(**OPTIONS)
    pols = {REFERENCE: ReferencePolicy(task), **{b: load_policy(runs[b], task) for b in runs}}
    speed = {}
    for name, pol in pols.items():
        direct = evaluate(pol, task, data["seeds"])
        for key in ("tracking_rmse_speed", "effort", "edge_error_mean"):
            got = data["policies"][name]["metrics"][key]["values"]
            assert all(math.isfinite(v) for v in got), (name, key)
            np.testing.assert_allclose(got, direct.metrics[key], rtol=1e-6, err_msg=f"{name} {key}")
        speed[name] = tuple(data["policies"][name]["metrics"]["tracking_rmse_speed"]["values"])
    # four controllers, not one loaded four times
    assert len(set(speed.values())) == 4
    # the learned columns are paired against the reference, seed by seed
    for b in ("sb3", "rllib", "torchrl"):
        assert data["policies"][b]["metrics"]["tracking_rmse_speed"]["paired"]["n"] == 2
