"""baselines.reference's strongest analytic baselines: the DPD at its own rate, tuned gains."""

import json

import numpy as np
import pytest

import swarm_env as se
from baselines.evaluation import evaluate
from baselines.reference import (
    ANALYTIC,
    LEVELS,
    DPDPolicy,
    ReferencePolicy,
    analytic_policy,
    is_analytic,
    read_gains,
)

SEEDS = [30_000, 30_001]


def _same_trajectories(a, b):
    for ta, tb in zip(a.trajectories, b.trajectories, strict=True):
        for name in ("x", "y", "beta", "q", "q_dot", "u"):
            np.testing.assert_array_equal(getattr(ta, name), getattr(tb, name), err_msg=name)


def test_dpd_100hz_in_a_10hz_table_equals_the_env_run_at_the_dpds_own_rate():
    """In a 10 Hz residual table (the shipped velocity models' options) dpd_100hz acts every
    control period as a whole command: its trajectories are those of the reference in the
    env made at the DPD's own rate, and differ from the 10 Hz reference's."""
    opts = dict(action_level="velocity", episode_seconds=1.0, n_robots=6, init_radius=1.0)
    table = se.make_task(**opts, policy_period=0.1)
    own = se.make_task(**opts)  # policy_period = the control period
    pol = analytic_policy("dpd_100hz", table)
    assert isinstance(pol, DPDPolicy) and pol.rate_hz == pytest.approx(100.0)
    fast = evaluate(pol, table, SEEDS)
    _same_trajectories(fast, evaluate(ReferencePolicy(own), own, SEEDS))
    slow = evaluate(ReferencePolicy(table), table, SEEDS)
    assert np.abs(slow.trajectories[0].x - fast.trajectories[0].x).max() > 1e-4
    # and a PettingZoo loop of the env at the DPD's own rate ends where evaluate's does
    env = se.parallel_env(**opts)
    obs, _ = env.reset(seed=SEEDS[1])
    ref = ReferencePolicy(env.task)
    while env.agents:
        obs, *_ = env.step(ref(obs))
    tr = fast.trajectories[1]
    np.testing.assert_allclose(np.stack([tr.x[-1], tr.y[-1]], axis=1), env.state()[:, :2], atol=1e-6)


def test_dpd_tuned_with_the_papers_gains_reproduces_the_reference_exactly(tmp_path):
    path = tmp_path / "best_gains.json"
    path.write_text(json.dumps({"gains": {"k_dp": 2.4, "k_dd": 1.3, "lam": 10.0, "k_p": 3.0, "k_d": 0.2}}))
    for level in ("velocity", "torque"):
        task = se.make_task(action_level=level, episode_seconds=0.6, n_robots=5, init_radius=1.0)
        tuned = analytic_policy(f"dpd_tuned:{path}", task)
        _same_trajectories(evaluate(tuned, task, SEEDS), evaluate(ReferencePolicy(task), task, SEEDS))


def test_dpd_tuned_runs_its_gains_in_both_stages(tmp_path):
    path = tmp_path / "g.json"
    # the format written before the protocol: the gains under held_out.tuned
    path.write_text(json.dumps({"held_out": {"tuned": {"gains": {"k_dp": 4.0, "lam": 3.0, "k_d": 0.5}}}}))
    assert read_gains(path)[0] == {"k_dp": 4.0, "lam": 3.0, "k_d": 0.5}
    task = se.make_task(action_level="torque", episode_seconds=0.6, n_robots=5, init_radius=1.0)
    pol = analytic_policy(f"dpd_tuned:{path}", task)
    assert (pol.task.config.dpd.k_dp, pol.task.config.dpd.k_dd, pol.task.config.dpd.lam) == (4.0, 1.3, 3.0)
    assert (pol.pd.k_p, pol.pd.k_d) == (3.0, 0.5) and pol.task.max_cycles == task.max_cycles
    a, b = evaluate(pol, task, SEEDS[:1]), evaluate(ReferencePolicy(task), task, SEEDS[:1])
    assert np.abs(a.trajectories[0].x - b.trajectories[0].x).max() > 1e-4


def test_the_analytic_names_and_their_refusals(tmp_path):
    assert {"dpd_100hz", "dpd_tuned"} <= set(ANALYTIC)
    assert is_analytic("dpd_tuned:/x/y.json") and not is_analytic("models/ppo_torque")
    assert set(LEVELS) == set(ANALYTIC) and LEVELS["dpd_100hz"] == ("velocity",)
    # at the torque level the env's DPD acts every period: dpd_100hz is the reference there
    task = se.make_task(n_robots=4, init_radius=1.0, episode_seconds=0.3)
    _same_trajectories(evaluate(analytic_policy("dpd_100hz", task), task, SEEDS[:1]),
                       evaluate(ReferencePolicy(task), task, SEEDS[:1]))
    with pytest.raises(FileNotFoundError, match="make tune"):
        analytic_policy(f"dpd_tuned:{tmp_path / 'none.json'}", se.make_task(n_robots=4))
    (tmp_path / "bad.json").write_text(json.dumps({"gains": {"k_dp": -1.0}}))
    with pytest.raises(ValueError, match="positive"):
        read_gains(tmp_path / "bad.json")


def test_a_policy_whose_own_task_simulates_other_worlds_is_refused():
    task = se.make_task(action_level="velocity", episode_seconds=0.5, n_robots=4, init_radius=1.0)
    pol = analytic_policy("dpd_100hz", se.make_task(action_level="velocity", episode_seconds=0.5, n_robots=5,
                                                    init_radius=1.0))
    with pytest.raises(ValueError, match="swarm"):
        evaluate(pol, task, SEEDS[:1])
