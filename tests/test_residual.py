"""Residual learning over an analytic policy: a zero correction is the base, exactly."""

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from baselines.reference import TrackerPolicy  # noqa: E402
from baselines.residual import base_meta, base_policy, combine, residual_vec_env  # noqa: E402
from swarm_env.vec_env import SwarmVecEnv  # noqa: E402

OPTS = dict(n_robots=5, init_radius=0.8, episode_seconds=0.3, mu=0.3)


def rollout(venv, act, steps=40):
    venv.seed(3)
    obs = venv.reset()
    seen = [obs]
    for _ in range(steps):
        obs, _, _, _ = venv.step(act(obs))
        seen.append(obs)
    return np.stack(seen)


def test_zero_corrections_reproduce_the_base_policy_bit_for_bit_across_episode_ends():
    gains = {"k_p": 4.0, "k_d": 0.3}
    base = TrackerPolicy(SwarmVecEnv(**OPTS).task, "computed_torque", **gains)
    direct = rollout(SwarmVecEnv(n_worlds=2, **OPTS), base.act)  # 40 steps span one episode end
    wrapped = residual_vec_env(SwarmVecEnv(n_worlds=2, **OPTS), base)
    res = rollout(wrapped, lambda o: np.zeros((o.shape[0], 2), np.float32))
    np.testing.assert_array_equal(direct, res)
    a = np.full((2, 2), 0.9, np.float32)
    np.testing.assert_array_equal(combine(a, a), np.ones((2, 2), np.float32))


def test_the_metadata_rebuilds_the_tuned_base(tmp_path):
    import json

    task = SwarmVecEnv(**OPTS).task
    f = tmp_path / "tracker_gains.json"
    f.write_text(json.dumps({"trackers": {"sliding_mode": {"gains": {"lam": 20.0, "k_s": 0.5, "phi": 3.0}}}}))
    meta = base_meta(f"sliding_mode@{f}", task)
    assert meta["kind"] == "sliding_mode" and meta["gains"] == {"lam": 20.0, "k_s": 0.5, "phi": 3.0}
    f.unlink()  # the model carries the gains, not the file's name
    pol = base_policy(meta, task)
    assert pol.gains == meta["gains"]
    with pytest.raises(ValueError, match="analytic policy"):
        base_meta(3, task)
