"""Simulator: determinism, batch = loop, save/load, bad input, long runs stay finite."""

import dataclasses

import numpy as np
import pytest

import swarm_env as se
from swarm_env import engine
from swarm_env.dynamics import STATE_DIM
from swarm_env.sim import Trajectory

CFG = se.SwarmConfig.scenario("formation")
ARRAYS = [f.name for f in dataclasses.fields(Trajectory) if f.name != "config"]


def test_same_seed_gives_bit_identical_trajectories():
    a = se.simulate(CFG, 5.0, seed=11)
    b = se.simulate(CFG, 5.0, seed=11)
    c = se.simulate(CFG, 5.0, seed=12)
    for name in ARRAYS:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert not np.array_equal(a.x, c.x)


def test_batch_equals_single_worlds():
    batch = se.simulate_batch(CFG, 3.0, [1, 2, 3])
    for seed, tr in zip([1, 2, 3], batch, strict=True):
        one = se.simulate(CFG, 3.0, seed)
        for name in ARRAYS:
            np.testing.assert_array_equal(getattr(tr, name), getattr(one, name), err_msg=name)


def test_trajectory_layout_and_npz_roundtrip(tmp_path):
    tr = se.simulate(CFG, 1.0, seed=0)
    T = int(round(1.0 / CFG.sim.control_period)) + 1
    assert tr.t.shape == (T,)
    for name in ["x", "y", "beta", "e_delta", "psi"]:
        assert getattr(tr, name).shape == (T, CFG.n)
    for name in ["q", "q_dot", "q_d", "q_dot_d", "u", "cmd"]:
        assert getattr(tr, name).shape == (T, CFG.n, 2)
    path = tr.save(tmp_path / "trajectory.npz")
    with np.load(path) as z:
        assert {"t", "x", "y", "beta", "config"} <= set(z.files)
    back = Trajectory.load(path)
    for name in ARRAYS:
        np.testing.assert_array_equal(getattr(back, name), getattr(tr, name))
    assert back.swarm_config == CFG


def test_config_dict_roundtrip_and_unknown_keys():
    d = CFG.to_dict()
    assert se.SwarmConfig.from_dict(d) == CFG
    d["swarm"]["colour"] = "red"
    with pytest.raises(TypeError, match="colour"):
        se.SwarmConfig.from_dict(d)


def test_recorded_quantities_are_consistent():
    tr = se.simulate(CFG, 2.0, seed=3)
    # the recorded command respects the shaping limits
    assert np.abs(tr.cmd[..., 0]).max() <= CFG.dpd.v_max + 1e-12
    dv = np.diff(tr.cmd[..., 0], axis=0)
    assert np.abs(dv).max() <= CFG.dpd.accel_max * CFG.sim.control_period + 1e-12
    assert np.abs(tr.q_dot_d).max() <= CFG.dpd.wheel_speed_max + 1e-9
    # u is the PD law (27) of the recorded e_t and q̇ (no clipping in this run)
    assert not tr.clipped.any()
    np.testing.assert_allclose(tr.u, CFG.pd.k_p * (tr.q_d - tr.q) - CFG.pd.k_d * tr.q_dot)


def test_long_run_stays_finite_under_randomised_dynamics():
    rng = np.random.default_rng(0)
    lo_hi = {"mass": (0.7, 1.3), "inertia": (0.7, 1.3), "friction": (0.5, 2.0), "motor": (0.8, 1.2)}
    scale = {k: rng.uniform(*v, size=CFG.n) for k, v in lo_hi.items()}
    tr = se.simulate(CFG, 120.0, seed=5, coef_scale=scale)
    for name in ARRAYS:
        assert np.all(np.isfinite(getattr(tr, name).astype(float))), name


def test_too_stiff_dynamics_for_the_step_are_refused():
    with pytest.raises(ValueError, match="SimParams.dt"):
        se.simulate(CFG, 1.0, seed=0, coef_scale={"motor": np.full(CFG.n, 2.0)})


def test_paper_formation_claims_hold_on_a_few_seeds():
    """Section 3.1: e_δ reaches the proximity zone, and most sensed edges are near δ."""
    from swarm_env.metrics import trajectory_metrics

    for tr in se.simulate_batch(CFG, 40.0, [0, 1]):
        m = trajectory_metrics(tr)
        assert m["convergence_time"] < 25.0
        assert m["edge_error_mean"] < 0.2
        assert m["isolated_robots"] == 0


@pytest.mark.parametrize("seconds", [0.0, -1.0, float("nan"), float("inf")])
def test_bad_duration_raises(seconds):
    with pytest.raises(ValueError, match="seconds"):
        se.simulate(CFG, seconds, seed=0)


TASK = se.TaskParams(config=CFG)


def test_bad_initial_state_raises():
    rng = [np.random.default_rng(0)]
    with pytest.raises(ValueError, match="shape"):
        engine.initial_state(TASK, rng, positions=np.zeros((1, CFG.n + 1, 2)))
    with pytest.raises(ValueError, match="shape"):
        engine.initial_state(TASK, rng, headings=np.zeros((1, 3)))
    bad = np.zeros((1, CFG.n, 2))
    bad[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        engine.initial_state(TASK, rng, positions=bad)
    with pytest.raises(ValueError, match="batch shape"):
        se.simulate_batch(CFG, 1.0, [0, 1], initial=engine.initial_state(TASK, rng * 3))
    good = engine.initial_state(TASK, rng)
    assert good.x.shape == (1, CFG.n, STATE_DIM)
    assert good.gripping.all() and not good.body_velocity.any()


def test_bad_actions_raise():
    state, _ = engine.reset(TASK, engine.initial_state(TASK, [np.random.default_rng(0)]))
    a = np.zeros((1, CFG.n, 2))
    a[0, 3, 1] = np.inf
    with pytest.raises(ValueError, match="robot_3.*not finite"):
        engine.control_period(TASK, state, a)
    with pytest.raises(ValueError, match="shape"):
        engine.control_period(TASK, state, np.zeros((1, CFG.n, 3)))


def test_initial_positions_respect_separation_and_radius():
    rng = np.random.default_rng(0)
    p = np.stack([engine.sample_positions(CFG.swarm, CFG.robot.diameter, rng) for _ in range(4)])
    from swarm_env.metrics import pair_distances

    assert p.shape == (4, CFG.n, 2)
    assert pair_distances(p).min() >= CFG.robot.diameter
    assert np.hypot(p[..., 0], p[..., 1]).max() <= CFG.swarm.init_radius
    with pytest.raises(ValueError, match="init_radius") as info:
        engine.sample_positions(se.SwarmParams(n_robots=500, init_radius=0.5), 0.15, rng)
    # the bound the message gives is the one that works
    bound = float(str(info.value).rsplit(">=", 1)[1])
    engine.sample_positions(se.SwarmParams(n_robots=500, init_radius=bound * 1.01), 0.15, rng)
