"""The paper's controller: DPD stability (eq. 19), formation of 2 and 3 robots, shaping."""

import numpy as np
import pytest

import swarm_env as se
from swarm_env import controllers as ctl
from swarm_env.dynamics import body_to_wheel
from swarm_env.metrics import pair_distances

DPD = se.DPDParams()


def test_polar_error_matches_eq5():
    e_vec = np.array([[1.0, 1.0], [-1.0, 0.0], [0.0, 0.0], [0.0, -2.0]])
    beta = np.array([0.0, 0.5, 1.0, np.pi])
    e, psi = ctl.polar_error(e_vec, beta)
    np.testing.assert_allclose(e, [np.sqrt(2), 1.0, 0.0, 2.0])
    np.testing.assert_allclose(psi, [np.pi / 4, np.pi - 0.5, 0.0, np.pi / 2])


def test_dpd_command_matches_eqs_14_16_and_stops_in_the_proximity_zone():
    e = np.array([1.0, 0.5, 0.001])
    psi = np.array([0.3, -2.0, 1.0])
    cmd = ctl.dpd_command(e, psi, DPD)
    c, s = np.cos(psi[:2]), np.sin(psi[:2])
    den = 1 + DPD.k_dd * c**2
    np.testing.assert_allclose(cmd[:2, 0], DPD.k_dp * e[:2] * c / den)
    np.testing.assert_allclose(cmd[:2, 1], DPD.k_dp * c * s / den + DPD.lam * psi[:2])
    np.testing.assert_array_equal(cmd[2], [0.0, 0.0])


def _unicycle_to_goal(p0, beta0, goal, seconds, dt=1e-3, params=DPD):
    """Kinematic closed loop of eq. (8) toward a fixed goal point, RK4, no shaping."""

    def f(z):
        e_vec = goal - z[..., :2]
        e, psi = ctl.polar_error(e_vec, z[..., 2])
        cmd = ctl.dpd_command(e, psi, params)
        return np.stack([cmd[..., 0] * np.cos(z[..., 2]), cmd[..., 0] * np.sin(z[..., 2]), cmd[..., 1]], -1)

    z = np.concatenate([p0, beta0[:, None]], axis=1)
    out = [z]
    for _ in range(int(seconds / dt)):
        k1 = f(z)
        k2 = f(z + 0.5 * dt * k1)
        k3 = f(z + 0.5 * dt * k2)
        k4 = f(z + dt * k3)
        z = z + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append(z)
    return np.array(out)


def test_lyapunov_function_decreases_along_the_kinematic_closed_loop():
    """Eq. (19): V = ½e_δ² + ½ψ² is non-increasing toward a fixed goal R_z."""
    rng = np.random.default_rng(0)
    n = 30
    p0 = rng.uniform(-3, 3, size=(n, 2))
    beta0 = rng.uniform(-np.pi, np.pi, n)
    goal = np.array([0.5, -0.2])
    no_zone = se.DPDParams(eps_p=0.0)
    z = _unicycle_to_goal(p0, beta0, goal, 4.0, params=no_zone)
    e, psi = ctl.polar_error(goal - z[..., :2], z[..., 2])
    V = ctl.lyapunov_dpd(e, psi)
    dV = np.diff(V, axis=0)
    assert np.all(dV <= 1e-9 * (1 + V[:-1]))
    # and the analytic rate of eq. (19) matches the numerical derivative
    c = np.cos(psi[:-1])
    rate = -no_zone.k_dp * e[:-1] ** 2 * c**2 / (1 + no_zone.k_dd * c**2) - no_zone.lam * psi[:-1] ** 2
    mid = slice(10, 500)
    np.testing.assert_allclose(dV[mid] / 1e-3, rate[mid], rtol=0.02, atol=1e-4)
    assert V[-1].max() < 1e-2 * V[0].min()


def test_shape_command_saturates_ramps_and_limits_wheels():
    r, l, period = 0.025, 0.06, 0.01
    prev = np.array([[0.0, 0.0], [0.29, 5.0], [0.3, -5.0]])
    raw = np.array([[5.0, 0.0], [5.0, 100.0], [-1.0, -100.0]])
    out = ctl.shape_command(raw, prev, DPD, r, l, period)
    step = DPD.accel_max * period
    np.testing.assert_allclose(out[:, 0], [step, 0.29 + step, 0.3 - step])
    turn = DPD.beta_acc_max * period  # the angular ramp: 1 rad/s per period by default
    np.testing.assert_allclose(out[:, 1], [0.0, 5.0 + turn, -5.0 - turn])
    q_dot_d = body_to_wheel(out[:, 0], out[:, 1], r, l)
    assert np.all(np.abs(q_dot_d) <= DPD.wheel_speed_max + 1e-9)
    # without the angular ramp, the wheel limit is reached exactly when u_β asks for more
    free = se.DPDParams(beta_acc_max=np.inf)
    out = ctl.shape_command(raw, prev, free, r, l, period)
    q_dot_d = body_to_wheel(out[:, 0], out[:, 1], r, l)
    np.testing.assert_allclose(np.abs(q_dot_d[1:]).max(axis=1), DPD.wheel_speed_max)


def test_proximity_zone_has_hysteresis_and_scales_with_delta():
    p = se.DPDParams(eps_p=0.02, eps_p_exit=2.0)
    e = np.array([0.015, 0.03, 0.03, 0.05])
    zone = np.array([False, False, True, True])
    cmd = ctl.dpd_command(e, np.zeros(4), p, in_zone=zone)
    moving = np.abs(cmd).sum(axis=1) > 0
    # enters below eps_p; stays stopped until 2 eps_p; moves from outside, or beyond 2 eps_p
    np.testing.assert_array_equal(moving, [False, True, False, True])
    rel = se.DPDParams(eps_p_per_delta=0.05)
    assert rel.zone(1.5) == pytest.approx(0.075) and rel.zone(0.15) == pytest.approx(0.0075)
    cmd = ctl.dpd_command(np.array([0.07, 0.08]), np.zeros(2), rel, delta=1.5)
    np.testing.assert_array_equal(np.abs(cmd).sum(axis=1) > 0, [False, True])


def test_advance_desired_integrates_eq21_with_antiwindup():
    q = np.zeros((2, 2))
    q_d = np.array([[0.0, 0.0], [9.99, 0.0]])
    cmd = np.array([[0.1, 0.5], [0.3, 0.0]])
    new, w = ctl.advance_desired(q_d, q, cmd, 0.025, 0.06, 0.01, e_t_max=10.0)
    np.testing.assert_allclose(w[0], [(0.1 + 0.5 * 0.06) / 0.025, (0.1 - 0.5 * 0.06) / 0.025])
    np.testing.assert_allclose(new[0], 0.01 * w[0])
    assert new[1, 0] == pytest.approx(10.0)  # held at the bound


def _run_small(positions, headings, seconds, delta=1.5):
    cfg = se.SwarmConfig(swarm=se.SwarmParams(n_robots=len(positions), delta=delta))
    return se.simulate(cfg, seconds, seed=0, positions=positions, headings=headings)


def test_two_robots_settle_at_delta():
    tr = _run_small([[0.0, 0.0], [0.6, 0.2]], [0.3, 2.0], 20.0)
    d = pair_distances(tr.pos[-1])[0]
    assert d == pytest.approx(1.5, abs=0.05)
    assert np.abs(tr.v_a[-1]).max() < 1e-3  # at rest in the proximity zone


def test_two_robots_attract_from_beyond_delta():
    tr = _run_small([[0.0, 0.0], [1.75, 0.0]], [np.pi / 2, -np.pi / 2], 20.0)
    assert pair_distances(tr.pos[-1])[0] == pytest.approx(1.5, abs=0.05)


def test_three_robots_settle_as_an_equilateral_triangle():
    tr = _run_small([[0.0, 0.0], [0.5, 0.1], [0.2, 0.6]], [0.0, 2.0, -2.0], 30.0)
    d = pair_distances(tr.pos[-1])
    np.testing.assert_allclose(d, 1.5, atol=0.05)


# ------------------------------------------------------- stronger analytic trackers (issue 10)
def test_pd_ff_is_the_pd_with_desired_speed_feed_forward():
    from swarm_env.controllers import pd, pd_ff

    e1, e2, w1, w2, wd1, wd2, kp, kd = 0.3, -0.2, 5.0, -4.0, 7.0, -1.0, 3.0, 0.2
    u = pd_ff(e1, e2, w1, w2, wd1, wd2, kp, kd)
    assert u == pytest.approx((kp * e1 + kd * (wd1 - w1), kp * e2 + kd * (wd2 - w2)))
    assert pd_ff(e1, e2, w1, w2, 0.0, 0.0, kp, kd) == pytest.approx(pd(e1, e2, w1, w2, kp, kd))


def test_computed_torque_inverts_eq_26():
    """Applied to the nominal robot, the computed torque produces exactly the commanded
    acceleration ``(k_P e_t + k_D (q̇_d − q̇)) / m11`` (eq. 26 solved forward)."""
    from swarm_env.controllers import computed_torque
    from swarm_env.dynamics import wheel_acceleration

    c = se.RobotParams().coefficients()
    rng = np.random.default_rng(0)
    for _ in range(20):
        e = rng.normal(size=2)
        w = rng.uniform(-30, 30, size=2)
        wd = rng.uniform(-30, 30, size=2)
        u = computed_torque(e[0], e[1], w[0], w[1], wd[0], wd[1], 3.0, 0.2, float(c.m11), float(c.m12),
                            float(c.a4), float(c.b), float(c.f), float(c.eps_f))
        acc = wheel_acceleration(w, np.array(u), c)
        np.testing.assert_allclose(acc, (3.0 * e + 0.2 * (wd - w)) / float(c.m11), rtol=1e-9, atol=1e-9)


def test_sliding_mode_is_inverse_dynamics_on_the_surface_plus_a_saturated_switch():
    """Outside the boundary layer the switching term is exactly ``±K``; with ``K = 0`` the law
    is computed torque with ``k_P = 0`` and ``k_D = λ m11`` (both from eq. 26's inverse)."""
    from swarm_env.controllers import computed_torque, sliding_mode

    c = se.RobotParams().coefficients()
    k = (float(c.m11), float(c.m12), float(c.a4), float(c.b), float(c.f), float(c.eps_f))
    lam, ks, phi = 15.0, 0.7, 2.0
    rng = np.random.default_rng(2)
    for _ in range(20):
        e, w, wd = rng.normal(size=2), rng.uniform(-30, 30, size=2), rng.uniform(-30, 30, size=2)
        base = computed_torque(e[0], e[1], w[0], w[1], wd[0], wd[1], 0.0, lam * k[0], *k)
        u0 = sliding_mode(e[0], e[1], w[0], w[1], wd[0], wd[1], lam, 0.0, phi, *k)
        np.testing.assert_allclose(u0, base,
                                   rtol=1e-12, atol=1e-12)
        s = (wd - w) + lam * e
        u = np.array(sliding_mode(e[0], e[1], w[0], w[1], wd[0], wd[1], lam, ks, phi, *k))
        np.testing.assert_allclose(u - np.array(base), ks * np.clip(s / phi, -1.0, 1.0), rtol=1e-9,
                                   atol=1e-12)


def test_stronger_trackers_track_better_and_zero_does_nothing():
    from baselines.evaluation import evaluate
    from baselines.reference import ANALYTIC, analytic_policy

    task = se.make_task(n_robots=7, init_radius=1.0, episode_seconds=3.0)
    rmse = {n: float(np.mean(evaluate(analytic_policy(n, task), task, [5, 6]).metrics["tracking_rmse_speed"]))
            for n in ANALYTIC}
    assert rmse["computed_torque"] < rmse["pd_ff"] < rmse["reference"] < rmse["zero"]
    assert rmse["sliding_mode"] < rmse["reference"]
    obs = np.ones((4, analytic_policy("zero", task).layout.size), np.float32)
    assert not analytic_policy("zero", task).predict(obs)[0].any()
    with pytest.raises(ValueError, match="action_level 'torque'"):
        analytic_policy("pd_ff", se.make_task(action_level="velocity"))
    with pytest.raises(ValueError, match="analytic policies"):
        analytic_policy("pid", task)
