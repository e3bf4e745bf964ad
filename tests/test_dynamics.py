"""Dynamics and kinematics against analytic cases and invariants (eqs. 20-31)."""

import dataclasses

import numpy as np
import pytest

import swarm_env as se
from swarm_env import controllers as ctl
from swarm_env.dynamics import (
    QDOT,
    body_to_wheel,
    clip_input,
    coriolis_matrix,
    kinetic_energy,
    wheel_acceleration,
    wheel_to_body,
    wrap_angle,
)
from swarm_env.dynamics import integrate as rk4
from swarm_env.metrics import trajectory_metrics

P = se.RobotParams()


def lossless(coef):
    """The same robot with no damping and no friction."""
    return dataclasses.replace(coef, b=np.zeros_like(coef.b), f=np.zeros_like(coef.f))


def test_mass_matrix_symmetric_positive_definite():
    for p in [P, se.RobotParams(d=0.0, m_c=3.0, l=0.2), se.RobotParams(r=0.1, body_radius=0.3)]:
        for M in (p.M, p.MJ):
            np.testing.assert_allclose(M, M.T)
            assert np.all(np.linalg.eigvalsh(M) > 0)
    # The packed coefficients describe the same matrix.
    c = P.coefficients()
    np.testing.assert_allclose([[c.m11, c.m12], [c.m12, c.m11]], P.MJ)
    np.testing.assert_allclose(
        np.array([[c.inv11, c.inv12], [c.inv12, c.inv11]], dtype=float), np.linalg.inv(P.MJ)
    )


def test_derived_coefficients_from_first_principles():
    # a1..a4 from MODEL.md §1, recomputed here independently of the properties.
    r, l, m_c, m_w, d = 0.025, 0.06, 1.0, 0.05, 0.02
    m = m_c + 2 * m_w
    I_m = m_w * (3 * r**2 + 0.01**2) / 12
    I_A = 0.5 * m_c * 0.075**2 + m_c * d**2 + 2 * m_w * l**2 + 2 * I_m
    assert P.a1 == pytest.approx(m * r**2 / 4)
    assert P.a2 == pytest.approx(I_A * r**2 / (4 * l**2))
    assert P.a3 == pytest.approx(0.5 * m_w * r**2)
    assert P.a4 == pytest.approx(r**3 * m_c * d / (4 * l**2))
    # the wheels and a caster 0.065 m ahead of A carry the weight; C is m_c d / m ahead of A
    share = 0.5 * (1.0 - (1.0 * 0.02 / m) / 0.065)
    assert P.wheel_load == pytest.approx(share * m * 9.81) and 0.35 < share < 0.37
    assert P.a5 == P.a6 == pytest.approx(share * m * 9.81 * 0.001)
    mo = P.motor
    assert mo.J == pytest.approx(1.03e-6 * 30**2)
    assert mo.B == pytest.approx((1e-6 + 0.0234**2 / 2.32) * 30**2)


def test_coriolis_skew_and_consistent_with_acceleration():
    rng = np.random.default_rng(0)
    c = P.coefficients()
    q_dot = rng.normal(scale=20.0, size=(50, 2))
    C = coriolis_matrix(q_dot, c.a4)
    np.testing.assert_allclose(C, -np.swapaxes(C, -1, -2))
    # q̇ᵀ C q̇ = 0: the Coriolis term does no work.
    np.testing.assert_allclose(np.einsum("ni,nij,nj->n", q_dot, C, q_dot), 0.0, atol=1e-12)
    # The integrator's acceleration solves eq. (26) with this C.
    u = rng.normal(size=(50, 2))
    acc = wheel_acceleration(q_dot, u, c)
    lhs = acc @ P.MJ.T + np.einsum("nij,nj->ni", C, q_dot) + c.b * q_dot + c.f * np.tanh(q_dot / c.eps_f)
    np.testing.assert_allclose(lhs, u, rtol=1e-10, atol=1e-12)


def test_kinematics_and_eq21_invert_each_other():
    rng = np.random.default_rng(1)
    u_v, u_b = rng.normal(size=100), rng.normal(size=100)
    v, b = wheel_to_body(body_to_wheel(u_v, u_b, P.r, P.l), P.r, P.l)
    np.testing.assert_allclose(v, u_v)
    np.testing.assert_allclose(b, u_b)
    q_dot = rng.normal(size=(100, 2))
    np.testing.assert_allclose(body_to_wheel(*wheel_to_body(q_dot, P.r, P.l), P.r, P.l), q_dot)


def _kinematic_run(q_dot, seconds, dt=0.005):
    """Integrate the packed state with wheel speeds held fixed (no force acts: q̈ = 0)."""
    s = np.zeros((len(q_dot), 7))
    s[:, QDOT] = q_dot
    frozen = dataclasses.replace(lossless(P.coefficients()), a4=np.zeros(()))
    return rk4(s, np.zeros((len(q_dot), 2)), frozen, dt, int(round(seconds / dt)))


def test_straight_and_turning_runs_match_the_analytic_arc():
    w = np.array([[10.0, 10.0], [12.0, 8.0], [-5.0, 9.0]])
    T = 3.0
    s = _kinematic_run(w, T)
    v, bd = wheel_to_body(w, P.r, P.l)
    # straight: x = v t
    np.testing.assert_allclose(s[0, :3], [v[0] * T, 0.0, 0.0], atol=1e-12)
    # arcs: radius R = v / β̇ about (0, R); x = R sin(β̇ t), y = R (1 − cos(β̇ t))
    for i in (1, 2):
        R = v[i] / bd[i]
        expect = [R * np.sin(bd[i] * T), R * (1 - np.cos(bd[i] * T)), bd[i] * T]
        np.testing.assert_allclose(s[i, :3], expect, atol=1e-9)
    np.testing.assert_allclose(s[:, 3:5], w * T, atol=1e-12)


def test_equal_torques_drive_straight_with_the_analytic_speed():
    c = lossless(P.coefficients())
    c = dataclasses.replace(c, b=np.asarray(P.motor.B))  # damping only, no friction
    u0 = 1.0
    s = np.zeros((1, 7))
    T = 0.5
    s = rk4(s, np.full((1, 2), u0), c, 0.001, 500)
    tau = (c.m11 + c.m12) / c.b  # ω̇ (m11 + m12) = u − b ω by symmetry
    w = u0 / c.b * (1 - np.exp(-T / tau))
    np.testing.assert_allclose(s[0, 5:7], [w, w], rtol=1e-8)
    assert s[0, 2] == 0.0 and s[0, 1] == 0.0
    dist = P.r * u0 / c.b * (T - tau * (1 - np.exp(-T / tau)))
    np.testing.assert_allclose(s[0, 0], dist, rtol=1e-8)


def test_energy_conserved_without_losses_and_decreasing_with_them():
    rng = np.random.default_rng(2)
    s = np.zeros((20, 7))
    s[:, 2] = rng.uniform(-3, 3, 20)
    s[:, QDOT] = rng.normal(scale=15.0, size=(20, 2))
    u = np.zeros((20, 2))
    c = P.coefficients()
    e0 = kinetic_energy(s[:, QDOT], c)
    free = rk4(s, u, lossless(c), 0.001, 1000)
    np.testing.assert_allclose(kinetic_energy(free[:, QDOT], c), e0, rtol=1e-9)
    # with damping and friction the energy decreases monotonically
    e_prev = e0
    state = s
    for _ in range(20):
        state = rk4(state, u, c, 0.001, 5)
        e = kinetic_energy(state[:, QDOT], c)
        assert np.all(e < e_prev)
        e_prev = e


def test_closed_pd_loop_converges_with_lyapunov_decrease():
    """Eq. (31): with q_d fixed, V of eq. (28) does not increase and e_t → 0."""
    c = P.coefficients()
    pd = se.PDParams()
    rng = np.random.default_rng(3)
    s = np.zeros((10, 7))
    s[:, QDOT] = rng.normal(scale=10.0, size=(10, 2))
    q_d = rng.normal(scale=2.0, size=(10, 2))
    dt = 0.0005  # the PD acts every physics step: the continuous loop of §2.4
    V_prev = ctl.lyapunov_pd(s[:, QDOT], q_d - s[:, 3:5], c, pd.k_p)
    for _ in range(4000):
        u = ctl.pd_torque(q_d - s[:, 3:5], s[:, QDOT], pd)
        s = rk4(s, u, c, dt, 1)
        V = ctl.lyapunov_pd(s[:, QDOT], q_d - s[:, 3:5], c, pd.k_p)
        assert np.all(V <= V_prev * (1 + 1e-9) + 1e-15)
        V_prev = V
    np.testing.assert_allclose(s[:, 3:5], q_d, atol=2e-3)
    np.testing.assert_allclose(s[:, QDOT], 0.0, atol=1e-2)


def test_pd_tracks_a_speed_step_as_documented():
    """MODEL.md §1: a 0.3 m/s step is tracked with a rise time near 0.14 s, |u| < 3 N·m."""
    cfg = se.SwarmConfig()
    c = P.coefficients()
    s = np.zeros((1, 7))
    q_d = np.zeros((1, 2))
    w_d = body_to_wheel(0.3, 0.0, P.r, P.l)[None]
    period = cfg.sim.control_period
    v, us = [], []
    for _ in range(100):
        q_d = q_d + period * w_d
        u = ctl.pd_torque(q_d - s[:, 3:5], s[:, QDOT], cfg.pd)
        us.append(np.abs(u).max())
        s = rk4(s, u, c, cfg.sim.dt, cfg.sim.substeps)
        v.append(wheel_to_body(s[:, QDOT], P.r, P.l)[0][0])
    v = np.array(v)
    t63 = (np.argmax(v > 0.63 * 0.3) + 1) * period
    assert 0.08 < t63 < 0.2
    assert max(us) < 3.0
    assert v[-1] == pytest.approx(0.3, rel=0.02)


def test_voltage_limit_clips_and_reports():
    c = P.coefficients()
    u = np.array([[100.0, -1.0], [1.0, 1.0], [-100.0, 0.0]])
    clipped, mask = clip_input(u, c)
    np.testing.assert_allclose(clipped[:, 0], [c.u_max, 1.0, -c.u_max])
    assert mask.tolist() == [True, False, True]
    # u_max corresponds to V_max through u = K_M / (r_k R) V
    mo = P.motor
    assert float(c.u_max) == pytest.approx(mo.K_M / (mo.r_k * mo.R) * mo.V_max)


def test_batched_dynamics_equal_per_world_loop():
    rng = np.random.default_rng(4)
    s = rng.normal(size=(3, 5, 7))
    u = rng.normal(size=(3, 5, 2))
    scale = rng.uniform(0.7, 1.3, size=(3, 5))
    c = P.coefficients(mass=scale, motor=scale[::-1])
    batched = rk4(s, u, c, 0.005, 3)
    for e in range(3):
        for i in range(5):
            ci = P.coefficients(mass=scale[e, i], motor=scale[::-1][e, i])
            one = rk4(s[e, i][None], u[e, i][None], ci, 0.005, 3)[0]
            np.testing.assert_array_equal(batched[e, i], one)


def test_wrap_angle():
    a = np.array([0.0, np.pi, -np.pi, 3 * np.pi, -3 * np.pi + 1e-3, 7.0])
    w = wrap_angle(a)
    assert np.all(w > -np.pi) and np.all(w <= np.pi)
    np.testing.assert_allclose(np.cos(w), np.cos(a), atol=1e-12)
    np.testing.assert_allclose(np.sin(w), np.sin(a), atol=1e-12)


def _metrics_at(dt, period, seconds=20.0):
    cfg = se.SwarmConfig.scenario("formation").replace(sim=se.SimParams(dt=dt, control_period=period))
    tr = se.simulate(cfg, seconds, seed=0)
    return tr, trajectory_metrics(tr)


KEYS_PHYS = ["edge_error_mean", "radius_of_gyration", "tracking_rmse_speed", "tracking_rmse_angle", "effort"]


def test_physics_step_converged():
    """The default physics step: halving it changes every metric by less than 1.5 %."""
    sim = se.SimParams()
    tr1, m1 = _metrics_at(sim.dt, sim.control_period)
    tr2, m2 = _metrics_at(sim.dt / 2, sim.control_period)
    for k in KEYS_PHYS:
        assert m1[k] == pytest.approx(m2[k], rel=0.015), k
    # and the paths agree to a millimetre over the first 2 s: the few slip steps of the
    # start (voltage steps from rest) fall on other steps at dt / 2, a slip step moves a robot
    # as a free body where RK4 moves it along its heading, and the swarm's interactions
    # amplify the difference (0.56 mm within 2 s, 1.2 mm at 4 s; effort 1.1 %, 0.6 % at dt / 5)
    n2 = int(2.0 / sim.control_period)
    assert np.abs(tr1.pos[:n2] - tr2.pos[:n2]).max() < 1e-3


def test_physics_step_is_the_coarsest_safe_one():
    """Doubling the default step leaves RK4's stability margin on the nominal robot."""
    from swarm_env.dynamics import RK4_STEP_LIMIT, check_step, stiffness

    sim = se.SimParams()
    coef = se.RobotParams().coefficients()
    check_step(coef, sim.dt)
    assert 2 * sim.dt * stiffness(coef) > RK4_STEP_LIMIT
    with pytest.raises(ValueError, match="too large"):
        _metrics_at(2 * sim.dt, 2 * sim.dt)


def test_control_period_reproduces_the_continuous_loop():
    """The sampled controller at the default period matches a 4× faster one on the swarm."""
    sim = se.SimParams()
    fine = sim.control_period / 4
    tr1, m1 = _metrics_at(sim.dt, sim.control_period)
    tr2, m2 = _metrics_at(fine, fine)
    for k in ["edge_error_mean", "radius_of_gyration", "neighbours_mean"]:
        assert m1[k] == pytest.approx(m2[k], rel=0.01), k
    # the paths agree to about a centimetre over the first 2 s; later the swarm's
    # interactions amplify any difference (both runs still reach the same formation metrics)
    n2 = int(2.0 / sim.control_period)
    assert np.abs(tr1.pos[:n2] - tr2.pos[: 4 * n2 : 4]).max() < 0.02


def test_compiled_rk4_equals_the_numpy_oracle_and_the_textbook_rk4():
    """The kernel's stage-ordered RK4 equals the numpy oracle's (same arithmetic: to the
    last bits) and RK4 on the oracle's derivative() (another arrangement: to rounding)."""
    from oracle.dynamics import rk4 as oracle_rk4
    from oracle.dynamics import rk4_reference

    rng = np.random.default_rng(9)
    s = rng.normal(size=(4, 30, 7))
    s[..., QDOT] *= 15.0
    u = rng.normal(size=(4, 30, 2))
    c = P.coefficients(mass=rng.uniform(0.7, 1.3, (4, 30)), friction=rng.uniform(0.5, 2, (4, 30)))
    fast = rk4(s, u, c, 0.005, 3)
    np.testing.assert_allclose(fast, oracle_rk4(s, u, c, 0.005, 3), rtol=1e-15, atol=1e-14)
    np.testing.assert_allclose(fast, rk4_reference(s, u, c, 0.005, 3), rtol=1e-13, atol=1e-13)
    # and the compiled eq. (26) is the oracle's
    from oracle.dynamics import wheel_acceleration as oracle_acc

    np.testing.assert_allclose(wheel_acceleration(s[..., QDOT], u, c), oracle_acc(s[..., QDOT], u, c),
                               rtol=1e-14, atol=1e-12)
