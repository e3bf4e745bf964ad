"""Solid bodies and wheel traction (swarm_env.contact, docs/model.md §5): tests that fail
when the physics is wrong."""

import numpy as np
import pytest

import swarm_env as se
from swarm_env import engine
from swarm_env import kernel as K
from swarm_env.contact import (
    _disc_project,
    _wheels_gauss_seidel,
    grip_forces,
    wheel_matrix,
    wheel_solve,
    wheels,
)
from swarm_env.dynamics import (
    BETA,
    C_IC,
    C_IW,
    C_M11,
    C_M12,
    C_MASS,
    C_MD,
    GRIP,
    OM,
    W1,
    W2,
    U,
    V,
)

ROBOT = se.RobotParams()
D = ROBOT.diameter


def world(n, positions, headings, *, torque=True, coef_scale=None, init_radius=5.0, **options):
    """A one-world task at the torque level and its state at rest at the given pose."""
    task = se.make_task(n_robots=n, init_radius=init_radius, delta=1.5, allow_any_range=True,
                        sensing_range=3.0, action_level="torque" if torque else "velocity", **options)
    st = engine.initial_state(task, [np.random.default_rng(0)], positions=np.asarray(positions, float)[None],
                              headings=np.asarray(headings, float)[None], coef_scale=coef_scale)
    return task, st


def set_motion(st, i, u, v=0.0, om=0.0, grip=None):
    """Give robot ``i`` a body velocity; wheels roll with it (eq. 21)."""
    r, l = ROBOT.r, ROBOT.l
    x = st.x
    x[0, i, U], x[0, i, V], x[0, i, OM] = u, v, om
    x[0, i, W1], x[0, i, W2] = (u + l * om) / r, (u - l * om) / r
    x[0, i, GRIP] = (1.0 if v == 0.0 else 0.0) if grip is None else grip


def vc(st):
    """World velocity of each robot's centre of mass ``(N, 2)``."""
    x, c = st.x[0], st.coef[0]
    dc = c[:, C_MD] / c[:, C_MASS]
    ce, se_ = np.cos(x[:, BETA]), np.sin(x[:, BETA])
    vt = x[:, V] + x[:, OM] * dc
    return np.stack([x[:, U] * ce - vt * se_, x[:, U] * se_ + vt * ce], -1)


def kinetic(st):
    """Kinetic energy of the bodies and wheels (with the rotors) of world 0 [J]."""
    x, c = st.x[0], st.coef[0]
    v = vc(st)
    return float(np.sum(0.5 * c[:, C_MASS] * (v**2).sum(-1) + 0.5 * c[:, C_IC] * x[:, OM] ** 2
                        + 0.5 * c[:, C_IW] * (x[:, W1] ** 2 + x[:, W2] ** 2)))


def run(task, st, action, periods):
    st, out = engine.reset(task, st)
    states, outs = [st], [out]
    for _ in range(periods):
        st, out = engine.control_period(task, st, np.broadcast_to(action, st.x.shape[:2] + (2,)).copy())
        states.append(st)
        outs.append(out)
    return states, outs


def test_kinetic_energy_of_a_gripping_robot_is_that_of_eq_26():
    """The rigid body and wheels carry ½ q̇ᵀ [M+J] q̇ while they grip (one model, two views)."""
    task, st = world(1, [[0.0, 0.0]], [0.3])
    set_motion(st, 0, 0.2, om=1.5)
    c = st.coef[0, 0]
    w1, w2 = st.x[0, 0, W1], st.x[0, 0, W2]
    eq26 = 0.5 * (c[C_M11] * (w1**2 + w2**2) + 2 * c[C_M12] * w1 * w2)
    assert kinetic(st) == pytest.approx(eq26, rel=1e-12)


@pytest.mark.parametrize("restitution", [0.0, ROBOT.restitution, 1.0])
def test_head_on_push_conserves_momentum_and_follows_newtons_restitution(restitution):
    """μ = 0, no torque: robot 0 slides into robot 1 at rest. The pair's momentum is kept
    through the contact, the separating speed is ``e`` times the closing one (so with
    ``e = 0`` they move on together, and ``e = 1`` keeps the energy), and no frame overlaps."""
    task, st = world(2, [[-0.3, 0.0], [0.0, 0.0]], [0.0, np.pi], mu=0.0,
                     robot=se.RobotParams(restitution=restitution))
    set_motion(st, 0, 0.5, grip=0.0)
    m = st.coef[0, :, C_MASS][:, None]
    p0 = (m * vc(st)).sum(0)
    e0 = kinetic(st)
    states, outs = run(task, st, 0.0, 60)
    p = np.array([(m * vc(s)).sum(0) for s in states])
    np.testing.assert_allclose(p, np.broadcast_to(p0, p.shape), rtol=0, atol=1e-12)
    end = vc(states[-1])
    assert end[1, 0] - end[0, 0] == pytest.approx(restitution * 0.5, abs=1e-9)
    assert end[0, 0] == pytest.approx(0.25 * (1 - restitution), abs=1e-9)  # equal masses
    assert kinetic(states[-1]) <= e0 * (1 + 1e-12)
    if restitution == 1.0:  # the bodies' energy is kept (the free wheels spin down on their own)
        body = 0.5 * float(np.sum(m[:, 0] * (end**2).sum(-1)))
        assert body == pytest.approx(0.5 * m[0, 0] * 0.5**2, rel=1e-9)
    assert outs[-1].world_info()["collisions"][0] == 1
    gaps = [np.linalg.norm(s.pos[0, 1] - s.pos[0, 0]) - D for s in states]
    assert min(gaps) > -0.02 * D and gaps[-1] > -1e-3 * D


def test_a_glancing_contact_with_shell_friction_keeps_momentum():
    """μ = 0 floor, no torque: robot 0 slides past robot 1 at rest, their shells overlapping by
    a third of the diameter, robot 1 spinning. Shell friction slows robot 1's spin, but the
    pair's linear momentum is kept to rounding (the tangential impulses are equal and
    opposite too), and no energy is gained; without shell friction no
    tangential impulse acts (the normal one turns robot 1 only through the offset of its
    centre of mass). (The angular momentum about a fixed
    point is kept only to O(h): impulses act at the positions after the free step.)"""
    spins = []
    for mu_s in (0.0, 0.5):
        task, st = world(2, [[-0.3, 0.05], [0.0, 0.0]], [0.0, 1.0], mu=0.0,
                         robot=se.RobotParams(shell_friction=mu_s, restitution=0.0))
        set_motion(st, 0, 0.5, grip=0.0)
        set_motion(st, 1, 0.0, om=4.0, grip=0.0)
        m = st.coef[0, :, C_MASS][:, None]

        lin0 = (m * vc(st)).sum(0)
        e0 = kinetic(st)
        states, outs = run(task, st, 0.0, 60)
        for s in states:
            np.testing.assert_allclose((m * vc(s)).sum(0), lin0, rtol=0, atol=1e-12)
        assert kinetic(states[-1]) <= e0
        assert outs[-1].world_info()["collisions"][0] == 1
        tangential = max(abs(carried(s).get((0, 1), (0.0, 0.0))[1]) for s in states)
        assert (tangential == 0.0) == (mu_s == 0.0)
        spins.append(states[-1].x[0, 1, OM])
    assert abs(spins[1] - spins[0]) > 0.1


def test_a_free_body_spinning_while_it_slides_keeps_its_momenta():
    """μ = 0, no torque: a robot spinning at 8 rad/s while it slides at 0.3 m/s for 10 s
    keeps its centre of mass on the straight line at its speed and its angular momentum, to
    rounding (the pose of a free body moves exactly; a first-order update let C stray by
    0.55 mm/s and lose 1.5 %/s of the angular momentum about the start)."""
    task, st = world(1, [[0.0, 0.0]], [0.4], mu=0.0, episode_seconds=10.0)
    set_motion(st, 0, 0.3, om=8.0, grip=0.0)
    c = st.coef[0, 0]
    dc = c[C_MD] / c[C_MASS]

    def centre(s):
        b = s.x[0, 0, BETA]
        return s.pos[0, 0] + dc * np.array([np.cos(b), np.sin(b)])

    v0, c0 = vc(st)[0], centre(st)
    periods = int(round(10.0 / task.config.sim.control_period))
    states, _ = run(task, st, 0.0, periods)
    t = np.arange(periods + 1) * task.config.sim.control_period
    path = np.array([centre(s) for s in states])
    np.testing.assert_allclose(path, c0 + t[:, None] * v0, rtol=0, atol=1e-9)
    for s in states:
        v = vc(s)[0]
        np.testing.assert_allclose(v, v0, rtol=0, atol=1e-12)
        assert s.x[0, 0, OM] == 8.0
        p = centre(s)
        ang = c[C_IC] * s.x[0, 0, OM] + c[C_MASS] * (p[0] * v[1] - p[1] * v[0])
        assert ang == pytest.approx(c[C_IC] * 8.0 + c[C_MASS] * (c0[0] * v0[1] - c0[1] * v0[0]), rel=1e-10)


@pytest.mark.parametrize("mu", [0.0, 0.3, 0.8])
def test_kinetic_energy_never_rises_through_contacts(mu):
    """Seven robots packed 5 mm apart and thrown at each other at up to 1 m/s, no torque
    (the motors brake), wheels that slide (μ = 0), or grip and slip: the kinetic energy of
    bodies and wheels falls through every period while they collide."""
    rng = np.random.default_rng(3)
    ang = np.arange(6) * np.pi / 3
    pos = np.concatenate([[[0.0, 0.0]], (D + 0.005) * np.stack([np.cos(ang), np.sin(ang)], -1)])
    task, st = world(7, pos, rng.uniform(-np.pi, np.pi, 7), mu=mu)
    for i in range(7):
        set_motion(st, i, rng.uniform(-1, 1), v=rng.uniform(-0.5, 0.5), om=rng.uniform(-3, 3))
    e0 = kinetic(st)
    states, outs = run(task, st, 0.0, 40)
    e = np.array([kinetic(s) for s in states])
    assert np.all(np.diff(e) <= 1e-12 * e0), np.diff(e).max()
    info = outs[-1].world_info()
    assert info["collisions"][0] >= 2 and info["overlap_max"][0] < 0.02 * D
    assert info["contact_force_max"][0] > 1.0


def _pusher(mu_scale_pusher):
    """Robot 0 drives at full voltage into the side of robot 1, which rests with its wheels
    gripping (μ = 0.8) and no torque, shells without friction (a frictional shell would also
    turn robot 1). Returns the two robots' positions and the outputs."""
    pos = [[-0.2, 0.0], [0.0, 0.0]]
    scale = {"traction": np.array([[mu_scale_pusher, 1.0]])}
    task, st = world(2, pos, [0.0, np.pi / 2], coef_scale=scale, robot=se.RobotParams(shell_friction=0.0))
    act = np.array([[[1.0, 1.0], [0.0, 0.0]]])
    states, outs = run(task, st, act, 150)
    return states, outs


def test_a_robot_pushed_sideways_stays_put_below_its_grip_and_slides_above():
    """The side push is what the pusher's slipping wheels give, 2 μ_p N. Robot 1's wheels
    can resist 2 μ N sideways: below that it stays put, above it slides."""
    n_load = ROBOT.wheel_load
    grip_side = 2 * 0.8 * n_load
    # a pusher on a slippery tread: 2 (0.4) N < 2 (0.8) N
    states, outs = _pusher(0.5)
    moved = states[-1].pos[0, 1] - states[50].pos[0, 1]
    assert abs(moved[0]) < 1e-5  # sideways (its heading is +y)
    assert abs(moved[1]) < 1e-3  # along its heading the push may roll it against its motors
    assert states[-1].gripping[0, 1]
    push = outs[-1].robot[0, 0, K.R_FORCE]
    assert push == pytest.approx(2 * 0.4 * n_load, rel=0.05) and push < grip_side
    assert outs[-1].robot[0, 0, K.R_SLIP] == 1.0  # the pusher's wheels spin
    # a pusher with twice the grip: 2 (1.6) N > 2 (0.8) N, and robot 1 slides along +x
    states, outs = _pusher(2.0)
    moved = states[-1].pos[0, 1] - states[50].pos[0, 1]
    assert moved[0] > 0.05 and abs(moved[1]) < 0.1 * moved[0]
    assert not states[-1].gripping[0, 1] and abs(states[-1].x[0, 1, V]) > 0.05
    assert outs[-1].world_info()["overlap_max"][0] < 0.02 * D


@pytest.mark.parametrize("mu", [0.1, 0.8])
def test_wheels_spin_under_a_voltage_step_on_a_low_friction_floor(mu):
    """Full voltage from rest: on μ = 0.1 the wheels spin faster than the robot moves and
    the robot accelerates at the friction limit 2 μ N / m; on μ = 0.8 the same step still
    slips at first (the motor's stall torque is large), and a gentle one does not."""
    task, st = world(1, [[0.0, 0.0]], [0.0], mu=mu)
    states, outs = run(task, st, np.array([1.0, 1.0]), 20)
    k = 4
    rim = ROBOT.r * states[k].x[0, 0, W1]
    assert rim > states[k].x[0, 0, U] + 0.05
    assert outs[1].robot[0, 0, K.R_SLIP] == 1.0 and outs[1].world_info()["slip_speed_max"][0] > 0.01
    accel = (states[k].x[0, 0, U] - states[1].x[0, 0, U]) / ((k - 1) * task.config.sim.control_period)
    assert accel == pytest.approx(2 * mu * ROBOT.wheel_load / ROBOT.m, rel=0.03)
    gentle, outs = run(task, world(1, [[0.0, 0.0]], [0.0], mu=mu)[1], np.array([0.002, 0.002]), 20)
    assert all(o.robot[0, 0, K.R_SLIP] == 0.0 for o in outs)
    assert gentle[-1].x[0, 0, U] == pytest.approx(ROBOT.r * gentle[-1].x[0, 0, W1], rel=1e-9)


def test_a_robot_that_turns_too_fast_skids():
    """At 0.5 m/s, a hard turn asks the wheels for more than μ N: the robot slides sideways
    (V ≠ 0) and its wheels slip; with perfect grip it turns without any sideways speed."""
    for traction in (True, False):
        task, st = world(1, [[0.0, 0.0]], [0.0], traction=traction)
        set_motion(st, 0, 0.5)
        states, outs = run(task, st, np.array([1.0, -1.0]), 30)
        lateral = np.array([abs(s.x[0, 0, V]) for s in states])
        if traction:
            assert lateral.max() > 0.02
            assert max(o.world_info()["slip_fraction"][0] for o in outs) > 0.1
        else:
            assert lateral.max() == 0.0
            assert abs(states[-1].x[0, 0, OM]) > 5.0


def _wheel_problem(h=0.005):
    """The robot's wheel matrices (:func:`wheel_matrix`) at the default parameters."""
    coef = se.make_task().config.coefficients()
    ic = float(coef.I_A - coef.md**2 / coef.mass)
    iwinv = 1.0 / float(coef.i_wheel + h * coef.b)
    return wheel_matrix(1.0 / float(coef.mass), 1.0 / ic, iwinv, ROBOT.d_c, ROBOT.r, ROBOT.l)


def _random_robot(rng, h=0.005):
    """The wheel matrices of a robot whose mass, yaw inertia, offset of C (0 included) and
    wheel inertia are drawn around the defaults."""
    coef = se.make_task().config.coefficients()
    mass = float(coef.mass) * rng.uniform(0.5, 2.0)
    ic = float(coef.I_A - coef.md**2 / coef.mass) * rng.uniform(0.5, 2.0)
    dc = ROBOT.d_c * rng.choice([0.0, rng.uniform(0.2, 3.0)])
    iwinv = 1.0 / (float(coef.i_wheel) * rng.uniform(0.3, 3.0) + h * float(coef.b))
    return wheel_matrix(1.0 / mass, 1.0 / ic, iwinv, dc, ROBOT.r, ROBOT.l)


def _random_slips(rng, n):
    """Slips ``(σ1, σ2, σt)`` from gentle to violent, some with no lateral slip."""
    sig = rng.normal(size=(n, 3)) * rng.choice([1e-3, 0.01, 0.02, 0.03, 0.05, 0.1, 1.0], size=(n, 1))
    sig[rng.random(n) < 0.2, 2] = 0.0
    return sig


def test_both_wheels_friction_meets_coulombs_law_with_maximal_dissipation():
    """The exact solve of a robot's two wheels: every impulse lies in its friction disc; a
    wheel inside its disc ends with zero slip, one on it with its impulse exactly opposing
    its slip after the impulse (the KKT conditions, which for this strictly convex problem
    single out the minimiser); over 6,000 problems, half of them on robots with other
    masses, inertias and offsets of C, all four cases (stick, one slides, both slide)
    occur."""
    rng = np.random.default_rng(0)
    seen = set()
    for k, sig in enumerate(_random_slips(rng, 6000)):
        m = _wheel_problem() if k % 2 else _random_robot(rng)
        mm = np.array([[m[0], m[1], m[2]], [m[1], m[0], -m[2]], [m[2], -m[2], m[3]]])
        c = 0.0155 * rng.choice([0.1, 1.0, 10.0])
        a1, a2, b1, b2, k1, k2 = wheel_solve(*sig, *m, c)
        post = sig + mm @ np.array([a1, a2, b1 + b2])
        scale = np.abs(sig).max() + 3 * c
        for a, b, slip, slides in ((a1, b1, post[0], k1), (a2, b2, post[1], k2)):
            assert np.hypot(a, b) <= c * (1 + 1e-12)
            if slides:
                n = np.hypot(slip, post[2])
                assert np.hypot(a, b) == pytest.approx(c, rel=1e-12)
                assert np.hypot(a + c * slip / n, b + c * post[2] / n) <= 1e-9 * c
            else:
                assert abs(slip) <= 1e-12 * scale and abs(post[2]) <= 1e-12 * scale
        seen.add((k1, k2))
    assert seen == {(False, False), (True, False), (False, True), (True, True)}


def test_both_wheels_friction_agrees_with_the_oracles_independent_solve():
    """The kernel's case analysis and Newton on the multipliers against the oracle's KKT
    solve in the four impulses (numpy least squares, scipy's fsolve): the same impulses to
    1e-12 of the disc, the same wheels sliding."""
    from oracle.contact import _friction

    m11, m12, m13, m33 = _wheel_problem()[:4]
    a4 = np.array([[m11, m13, m12, m13], [m13, m33, -m13, m33],
                   [m12, -m13, m11, -m13], [m13, m33, -m13, m33]])
    rng = np.random.default_rng(1)
    for sig in _random_slips(rng, 1500):
        c = 0.0155 * rng.choice([0.1, 1.0, 10.0])
        a1, a2, b1, b2, k1, k2 = wheel_solve(*sig, *_wheel_problem(), c)
        lam, slides = _friction(a4, np.array([sig[0], sig[2], sig[1], sig[2]]), c)
        assert [k1, k2] == slides
        assert np.abs([a1 - lam[0], a2 - lam[2], b1 + b2 - lam[1] - lam[3]]).max() <= 1e-12 * c


def test_the_gauss_seidel_fallback_reaches_the_same_impulses_as_newtons_method():
    """The fallback of :func:`wheel_solve` (projected Gauss-Seidel over the two discs, used
    where Newton's method does not converge) on 500 problems where both wheels slide:
    the same impulses to 1e-9 of the disc."""
    m = _wheel_problem()
    rng = np.random.default_rng(2)
    tried = 0
    for sig in _random_slips(rng, 2000):
        c = 0.0155
        a1, a2, b1, b2, k1, k2 = wheel_solve(*sig, *m, c)
        if not (k1 and k2):
            continue
        g1, g2, h1, h2, j1, j2 = _wheels_gauss_seidel(*sig, *m[:4], c)
        assert j1 and j2
        assert np.abs([a1 - g1, a2 - g2, b1 - h1, b2 - h2]).max() <= 1e-9 * c
        tried += 1
    assert tried >= 500


def test_disc_projection_is_the_nearest_point_of_the_friction_disc():
    """The fallback's disc step minimises ½ (λ − λ*)ᵀ K (λ − λ*) on the disc: no point of
    the disc's boundary does better (checked on 720 of them)."""
    rng = np.random.default_rng(0)
    for _ in range(20):
        a = rng.normal(size=(2, 2))
        k = a @ a.T + 0.1 * np.eye(2)
        star = rng.normal(scale=3.0, size=2)
        c = 1.0
        got = np.array(_disc_project(k[0, 0], k[0, 1], k[1, 1], star[0], star[1], c))
        ang = np.linspace(0, 2 * np.pi, 720, endpoint=False)
        ring = c * np.stack([np.cos(ang), np.sin(ang)], -1)

        def cost(p, star=star, k=k):
            d = p - star
            return 0.5 * np.einsum("...i,ij,...j->...", d, k, d)

        assert np.linalg.norm(got) <= c * (1 + 1e-12)
        assert cost(got) <= cost(ring).min() + 1e-9


def test_a_wheel_that_starts_without_slip_is_solved_without_nan():
    """Both wheels slide although one starts with no slip at all (a robot far from the
    default, light with its C behind A, where the other wheel drags it): Newton's method
    converges from its floored start (it gave NaN from a zero multiplier) to impulses
    that meet Coulomb's law."""
    from swarm_env.contact import _both_slide

    m = wheel_matrix(0.17, 14169.0, 640.0, -0.02814, ROBOT.r, ROBOT.l)
    mm = np.array([[m[0], m[1], m[2]], [m[1], m[0], -m[2]], [m[2], -m[2], m[3]]])
    c = 0.01
    sig = np.array([1.0, 0.0, 0.0])
    a1, a2, b1, b2, k1, k2 = wheel_solve(*sig, *m, c)
    assert k1 and k2 and np.all(np.isfinite([a1, a2, b1, b2]))
    assert _both_slide(*sig, *m[4:], m[0] + abs(m[1]) + 2 * abs(m[2]) + m[3], c)[4]  # converged
    post = sig + mm @ np.array([a1, a2, b1 + b2])
    for a, b, slip, slides in ((a1, b1, post[0], k1), (a2, b2, post[1], k2)):
        assert np.hypot(a, b) <= c * (1 + 1e-12)
        if slides:
            n = np.hypot(slip, post[2])
            assert np.hypot(a + c * slip / n, b + c * post[2] / n) <= 1e-9 * c
        else:
            assert abs(slip) <= 1e-12 and abs(post[2]) <= 1e-12


def test_a_sticking_robot_stops_slipping_and_a_sliding_one_is_braked_by_full_friction():
    """One block step of both wheels: with unlimited grip the contact patches stop slipping;
    on a slippery floor both slide, each with the full μ N h, and the kinetic energy drops."""
    m, ic, dc, iw, r, l = ROBOT.m, 0.0032, ROBOT.d_c, 9.4e-4, ROBOT.r, ROBOT.l
    args = (1.0, 0.0, 1.0 / m, 1.0 / ic, dc, 1.0 / iw, r, l, 0.0, 0.0, 0.0)

    def energy(vx, vy, om, w1, w2):
        return 0.5 * m * (vx**2 + vy**2) + 0.5 * ic * om**2 + 0.5 * iw * (w1**2 + w2**2)

    start = (0.3, 0.05, 0.2, 5.0, -3.0)
    vx, vy, om, w1, w2, a1, a2, b, k1, k2 = wheels(*start, *args, np.inf)
    assert not (k1 or k2)
    assert vx + l * om - r * w1 == pytest.approx(0.0, abs=1e-12)  # rolling slips (ce = 1, se = 0)
    assert vx - l * om - r * w2 == pytest.approx(0.0, abs=1e-12)
    assert vy - dc * om == pytest.approx(0.0, abs=1e-12)  # lateral slip
    cone = 1e-3
    vx, vy, om, w1, w2, a1, a2, b, k1, k2 = wheels(*start, *args, cone)
    assert k1 and k2
    assert energy(vx, vy, om, w1, w2) < energy(*start)
    assert abs(a1) <= cone and abs(a2) <= cone and abs(b) <= 2 * cone


def test_the_grip_check_balances_the_wheels_of_eq_26():
    """The forces that keep the wheels gripping close the balance of the whole robot: the
    forward forces accelerate its mass along the heading, the lateral one gives the
    centripetal and yaw terms (docs/model.md §5)."""
    from swarm_env.dynamics import wheel_acceleration

    coef = ROBOT.coefficients()
    q_dot = np.array([[4.0, 9.0]])
    u = np.array([[0.5, 0.2]])
    acc = wheel_acceleration(q_dot, u, coef)[0]
    b, f = float(coef.b), float(coef.f)
    drive = u[0] - b * q_dot[0] - f * np.tanh(q_dot[0] / ROBOT.eps_f)
    f1, f2, g = grip_forces(*q_dot[0], *acc, *drive, float(coef.i_wheel), ROBOT.m, ROBOT.md, ROBOT.r, ROBOT.l)
    r, l = ROBOT.r, ROBOT.l
    v, om = r * q_dot[0].sum() / 2, r * (q_dot[0, 0] - q_dot[0, 1]) / (2 * l)
    v_dot, om_dot = r * acc.sum() / 2, r * (acc[0] - acc[1]) / (2 * l)
    # forward: m (v̇ − d_C β̇²) = f1 + f2; yaw about A: I_A β̈ + m d_C β̇ v = l (f1 − f2)
    assert f1 + f2 == pytest.approx(ROBOT.m * v_dot - ROBOT.md * om**2, rel=1e-9)
    assert l * (f1 - f2) == pytest.approx(ROBOT.I_A * om_dot + ROBOT.md * om * v, rel=1e-9)
    assert g == pytest.approx(ROBOT.md * om_dot + ROBOT.m * om * v, rel=1e-12)


@pytest.mark.slow
def test_walls_of_the_arena_hold_the_robots():
    """Robots driven at full voltage into the arena's walls stay inside, within the slop."""
    task, st = world(3, [[0.0, 0.0], [0.5, 0.3], [-0.4, -0.5]], [0.0, 1.0, -2.0], arena_size=1.4,
                     init_radius=0.6)
    states, outs = run(task, st, np.array([1.0, 0.9]), 300)
    worst = max(np.abs(s.pos[0]).max() for s in states)
    assert worst <= 0.7 - D / 2 + 0.02 * D
    assert outs[-1].world_info()["pushing"][0] >= 1


@pytest.mark.slow
def test_no_run_overlaps_by_more_than_two_percent():
    """The paper's scenarios, random full-voltage driving and randomised dynamics with
    sensor noise: no overlap deeper than 2 % of the diameter in any physics step."""
    runs = [
        se.make_task(scenario="aggregation", episode_seconds=30.0),
        se.make_task(scenario="formation", episode_seconds=30.0),
        se.make_task(scenario="formation", init_radius=3.0, episode_seconds=30.0),  # the sparse start
        se.make_task(scenario="formation", n_robots=40, init_radius=1.5, episode_seconds=30.0),
        se.make_task(scenario="aggregation", episode_seconds=30.0, randomize=dict(mass=0.3, motor=0.3,
                     traction=(0.5, 1.5)), range_noise=0.02, bearing_noise=0.05, dropout=0.1),
    ]
    for task in runs:
        st, _ = engine.reset(task, engine.initial_state(task, [np.random.default_rng(1)]), reference=True)
        for _ in range(task.max_cycles):
            st, out = engine.control_period(task, st)
        info = out.world_info()
        assert info["overlap_max"][0] < 0.02 * D
        assert info["candidates_dropped"][0] == 0
    # random full-voltage driving, 64 robots in a 2.5 m box
    task = se.make_task(n_robots=64, init_radius=1.0, delta=0.5, arena_size=2.5, episode_seconds=20.0)
    st, _ = engine.reset(task, engine.initial_state(task, [np.random.default_rng(2)]))
    rng = np.random.default_rng(5)
    act = rng.uniform(-1, 1, (1, 64, 2))
    for k in range(task.max_cycles):
        if k % 50 == 0:
            act = rng.uniform(-1, 1, (1, 64, 2))
        st, out = engine.control_period(task, st, act)
    info = out.world_info()
    assert info["overlap_max"][0] < 0.02 * D and info["collisions"][0] > 20
    assert info["slip_fraction"][0] > 0.01


def carried(st):
    """World 0's impulses carried to the next period (``SwarmState.lam``) as
    ``{(i, j): (normal, tangential)}``."""
    out = {}
    for i, rows in enumerate(st.lam[0]):
        for j, ln, lt in rows:
            if j < 0:
                break
            out[(i, int(j))] = (ln, lt)
    return out


def _against_oracle(task, st, periods, rng, scale=1.0):
    """Each period of the kernel against the oracle's from the same state and warm start:
    the worst difference of the poses and wheels [m, rad, rad/s], and of the carried
    impulses [N·s], and the last output."""
    from oracle.contact import oracle_period

    st, _ = engine.reset(task, st)
    coef = task.config.coefficients()
    worst = worst_lam = 0.0
    for _ in range(periods):
        act = rng.uniform(-scale, scale, st.x.shape[:2] + (2,))
        u = act[0] * float(coef.u_max)
        # one period at a time: the oracle starts from the kernel's state and impulses
        x, lam = oracle_period(task, st.x[0].copy(), coef, u, carried(st))
        st, out = engine.control_period(task, st, act)
        worst = max(worst, np.abs(st.x[0, :, :7] - x[:, :7]).max())
        got = carried(st)
        assert set(got) <= set(lam)
        worst_lam = max([worst_lam] + [abs(np.subtract(lam[p], got.get(p, (0.0, 0.0)))).max() for p in lam])
    return worst, worst_lam, out


def test_the_kernel_agrees_with_a_plain_oracle_of_the_model():
    """Seven robots packed 5 mm apart under random torques (μ = 0.3: they grip, slip, push
    and collide): each period of the kernel equals the plain oracle's to rounding."""
    ang = np.arange(6) * np.pi / 3
    pos = np.concatenate([[[0.0, 0.0]], (D + 0.005) * np.stack([np.cos(ang), np.sin(ang)], -1)])
    task, st = world(7, pos, np.random.default_rng(1).uniform(-np.pi, np.pi, 7), mu=0.3)
    worst, worst_lam, out = _against_oracle(task, st, 40, np.random.default_rng(2))
    assert worst < 1e-9 and worst_lam < 1e-9
    info = out.world_info()
    assert info["collisions"][0] >= 3 and info["slip_fraction"][0] > 0.05


@pytest.mark.slow
def test_ten_thousand_robots_agree_with_the_oracle_without_an_n_by_n_array():
    """N = 10,000 at formation density, where some hundreds of robots start within a
    contact's reach of another: one period under gentle random torques (most wheels grip,
    some slip) equals the oracle's (a k-d tree, no N × N array), and the kernel's work
    space grows linearly with N."""
    n = 10_000
    task = se.make_task(n_robots=n, init_radius=1.5 * np.sqrt(n / 21), action_level="torque", mu=0.5)
    st = engine.initial_state(task, [np.random.default_rng(0)])
    worst, worst_lam, out = _against_oracle(task, st, 1, np.random.default_rng(3), scale=0.06)
    assert worst < 1e-9 and worst_lam < 1e-9
    assert 0 < out.world_info()["slip_fraction"][0] < 0.5
    assert task.engine.I[K.I_GRID] == 1  # the cell grid, not all pairs
    slots = st.nbr.shape[2] - 1
    sizes = [a.size for a in K._workspace(n, task.k_nearest, True, slots, task.scenario.k_obstacles)]
    assert max(sizes) <= n * max(K.SCRATCH_DIM, K.BODY_DIM, slots * K.PAIR_DIM)


@pytest.mark.slow
def test_the_formation_keeps_the_papers_results_with_bodies_and_traction():
    """On 12 seeds the paper's model (no bodies, perfect grip, the paper's DPD) and the
    default physics give the same lattice within noise, every run settles, and robot 5
    (index 4) enters the tolerance in each."""
    from swarm_env.metrics import convergence_time, trajectory_metrics

    base = se.SwarmConfig.scenario("formation")
    ideal = base.replace(physics=se.PhysicsParams(contacts=False, traction=False),
                         dpd=se.DPDParams(eps_p_exit=1.0, beta_acc_max=np.inf))
    seeds = list(range(200, 212))
    frac = {}
    for name, cfg in (("solid", base), ("ideal", ideal)):
        ms, trs = [], se.simulate_batch(cfg, 40.0, seeds)
        for tr in trs:
            m = trajectory_metrics(tr)
            ms.append(m)
            assert m["convergence_time"] < 40.0
            assert convergence_time(tr.t, tr.e_delta[:, 4:5], m["convergence_tol"]) < 40.0
            if name == "solid":
                assert m["overlap_max"] < 0.02 * D
        frac[name] = np.array([m["edge_fraction_within_10pct"] for m in ms])
    diff = frac["solid"] - frac["ideal"]
    half = 2.2 * diff.std(ddof=1) / np.sqrt(len(diff))  # the paired 95 % interval
    assert abs(diff.mean()) < max(half, 0.05), (diff.mean(), half)


def test_a_robot_on_or_beyond_a_wall_is_pushed_back_inside():
    """Walls are one-sided: centres placed on the left wall's line, and beyond the bottom
    wall, end inside the arena (a two-sided wall would hold them outside)."""
    task = se.make_task(n_robots=2, init_radius=0.5, delta=1.5, arena_size=1.4, action_level="torque")
    pos = np.array([[[-0.7, 0.0], [0.0, -0.75]]])
    st = engine.initial_state(task, [np.random.default_rng(0)], positions=pos, headings=np.zeros((1, 2)))
    states, outs = run(task, st, np.zeros(2), 20)
    assert np.abs(states[-1].pos[0]).max() <= 0.7 - D / 2 + 0.02 * D


def test_a_long_control_period_keeps_every_candidate():
    """At a 0.1 s control period the skin is 0.26 m; 55 robots packed in a hexagon at full
    voltage: no candidate is dropped and nothing overlaps by 2 %."""
    rows = [(i - 0.5 * (j % 2), j * np.sqrt(3) / 2) for j in range(-3, 4) for i in range(-4, 4)][:55]
    pos = (D + 0.002) * np.array(rows)
    task = se.make_task(n_robots=55, init_radius=1.0, delta=0.5, control_period=0.1, action_level="torque")
    st = engine.initial_state(task, [np.random.default_rng(0)], positions=pos[None],
                              headings=np.random.default_rng(1).uniform(-np.pi, np.pi, (1, 55)))
    assert st.nbr.shape[2] - 1 > se.contact.CMAX
    states, outs = run(task, st, np.random.default_rng(2).uniform(-1, 1, (1, 55, 2)), 30)
    info = outs[-1].world_info()
    assert info["candidates_dropped"][0] == 0 and info["overlap_max"][0] < 0.02 * D


def test_robots_the_contact_skin_was_not_sized_for_are_refused():
    task = se.make_task()
    with pytest.raises(ValueError, match="no-load speed"):
        engine.initial_state(task, [np.random.default_rng(0)], coef_scale={"motor": 0.3})
    with pytest.raises(ValueError, match="inertia"):
        se.make_task(randomize={"inertia": 0.95})


def test_the_warm_start_never_adds_kinetic_energy():
    """``kernel._warm_start`` on two bodies (one cluster) and one pair carrying a normal and a tangential
    impulse: applied whole where that lowers the kinetic energy (an approaching pair), not
    at all for a pair at rest, and in between scaled to the least energy along it (checked
    against a fine scan of the scale), never above the energy before."""
    rng = np.random.default_rng(4)

    def energy(body):
        return 0.5 * float(np.sum((body[:, K.B_VX] ** 2 + body[:, K.B_VY] ** 2) / body[:, K.B_INVM]
                                  + body[:, K.B_OM] ** 2 / body[:, K.B_INVI]))

    def setup(v_closing):
        body = np.zeros((2, K.BODY_DIM))
        body[:, K.B_INVM], body[:, K.B_INVI], body[:, K.B_DC] = 1 / 1.1, 1 / 0.004, 0.018
        b = rng.uniform(-np.pi, np.pi, 2)
        body[:, K.B_CE], body[:, K.B_SE] = np.cos(b), np.sin(b)
        body[0, K.B_VX], body[1, K.B_VX] = v_closing, -v_closing  # robot 1 lies at +x of robot 0
        body[:, K.B_OM] = rng.uniform(-1, 1, 2)
        for a, b0 in ((K.B_VX, K.B_VX0), (K.B_VY, K.B_VY0), (K.B_OM, K.B_OM0)):
            body[:, b0] = body[:, a]
        pairs = np.zeros((1, K.PAIR_DIM))
        pairs[0, K.PR_I], pairs[0, K.PR_J], pairs[0, K.PR_NX], pairs[0, K.PR_NY] = 0, 1, 1.0, 0.0
        pairs[0, K.PR_AI], pairs[0, K.PR_AJ] = 0.07, -0.08
        pairs[0, K.PR_LAM], pairs[0, K.PR_TAN] = 0.05, 0.01
        return body, pairs

    for v, whole in ((0.5, True), (0.0, False), (0.01, None)):
        body, pairs = setup(v)
        e0 = energy(body)
        K._warm_start(body, pairs, 1, np.array([0, 1]), 2, 2)
        alpha = pairs[0, K.PR_LAM] / 0.05
        assert pairs[0, K.PR_TAN] == pytest.approx(0.01 * alpha, rel=1e-12)
        assert energy(body) <= e0 + 1e-15
        if whole is True:
            assert alpha == 1.0 and energy(body) < e0
        elif whole is False:
            assert alpha == pytest.approx(0.0, abs=1e-9)
        else:
            assert 0.0 < alpha < 1.0
            start = body.copy()
            for col, c0 in ((K.B_VX, K.B_VX0), (K.B_VY, K.B_VY0), (K.B_OM, K.B_OM0)):
                start[:, col] = body[:, c0]
            full = (body - start) / alpha  # the whole warm start's velocity change
            scan = [energy(start + a * full) for a in np.linspace(0.0, 1.0, 2001)]
            assert energy(body) <= min(scan) + 1e-12
