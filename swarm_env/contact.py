"""Solid bodies and wheel traction, compiled (``docs/model.md`` §5; our extension of the paper).

The paper's robots are points with perfect grip. Here each robot is also a rigid disc of
the collision diameter ``D`` centred at A (the wheels sit on the disc's diameter, as on an
e-puck), with its centre of mass C a distance ``d_C = m_c d / m`` ahead of A, and each
wheel grips the floor only up to the Coulomb limit ``μ N``.

**While both wheels grip and nothing touches the robot**, eq. (26) holds and is integrated
by RK4 exactly as in the paper's model (:func:`swarm_env.dynamics.rk4_step`). Before each
step, :func:`grip_forces` computes the ground forces that the step needs: the longitudinal
force of wheel k from its spin balance ``I_w' α̈_k = u_k − B α̇_k − F_k − r f_k``
(``I_w' = I_w + J``), and the lateral force ``g = m (d_C β̈ + β̇ v_A)`` that keeps the
velocity of A along the heading. :func:`grip_holds` checks them against the friction disc
of each wheel, ``f_k² + g_k² ≤ (μ N)²``, with ``g`` shared between the wheels in the most
favourable way (the split is statically indeterminate).

**Otherwise** the robot is a free rigid body (velocity of C in the world frame, yaw rate)
plus two wheels, advanced by one semi-implicit step (:func:`slip_free`: the wheel damping
``B`` implicit, the body force-free), after which impulses are solved:

* per robot, the friction impulses of both wheels at once (:func:`wheels`): the forward
  impulse of each wheel and the lateral one, each wheel's confined to its friction disc
  of radius ``μ N h``, that leave the least kinetic energy. :func:`wheel_solve` finds this
  minimiser exactly, by cases: both wheels stick, one sticks, or both slide with the full
  friction force opposing their slip (Newton's method on the two discs' multipliers). For a robot
  that touches nothing this is the whole solve;
* per touching pair (:func:`pair_row`), and per robot and static disc or wall, a normal
  impulse ``λ ≥ 0`` along the line of centres, equal and opposite on the two bodies; it
  passes through A, so it turns a robot only through the offset of C. The target normal
  velocity is ``min(0, v_n − gap / h)``: a pair ends the step at most touching (the
  impulse is applied as if at the start of the step, so positions move by ``h Δv``); a
  pair that touched at the step's start and closes faster than :data:`RESTITUTION_SPEED`
  bounces, its target at least ``−e v_n`` (``RobotParams.restitution``). A tangential
  impulse at the contact point on the rim, within ``±μ_s λ`` (``RobotParams.shell_friction``),
  is the shells' friction. Robots in contact and their rows are swept by projected
  Gauss-Seidel (sequential impulses with accumulated impulses, as in Box2D and Chipmunk)
  with the robots' wheel blocks, warm started from the last physics step's impulses
  (scaled down per cluster where they would add kinetic energy), so the solve never adds kinetic
  energy beyond a bounce's (each block and row step minimises the energy along its own
  coordinates inside a convex set that contains the current impulse).

A push along the heading reaches the wheels through the rolling constraint, i.e. through
the Jacobian of eq. (21); a sideways push must overcome the wheels' lateral grip before
the robot slides. A position pass (:func:`pair_push`) then removes overlap left beyond
``contact_slop`` by moving the discs apart, without touching velocities. A free body's
pose moves exactly (:func:`free_pose`).

The kernel (:mod:`swarm_env.kernel`) runs robots with no contact candidate on their own
(the fast path, all substeps in registers) and the others together, substep by
substep, per world.
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import jit
from .dynamics import cos_sin_shifted, tanh

__all__ = [
    "CONTACT_TOL", "CMAX", "RESTITUTION_SPEED", "SLIP_TOL", "SETTLED", "candidate_slots", "grip_forces",
    "grip_holds",
    "wheel_matrix", "wheel_solve", "robot_slips", "wheels", "slip_speed", "slipping", "slip_free",
    "body_velocity", "free_pose", "finish", "pair_row", "pair_push", "wall_row",
]

#: Pairs whose centres are closer than ``D (1 + CONTACT_TOL)`` are reported in contact.
CONTACT_TOL = 1e-3
#: Contact candidates (robots of higher index, obstacles, walls) kept per robot and period,
#: at least (:func:`candidate_slots` makes room for as many discs as fit within reach).
CMAX = 16


def candidate_slots(diameter: float, skin: float, n_static: int) -> int:
    """Slots for the contact candidates of one robot: every disc of ``diameter`` (at most
    2 % overlapped) whose centre can lie within ``diameter + skin`` of the robot's, by the
    hexagonal packing density, plus the static bodies; at least :data:`CMAX`."""
    reach = diameter + skin + 0.5 * diameter
    discs = 0.9069 * (reach / (0.49 * diameter)) ** 2
    return max(CMAX, int(math.ceil(discs)) + n_static)
#: Contacts that close slower than this are inelastic whatever the restitution: resting and
#: pushing contacts (a robot at full voltage closes by at most ~0.03 m/s per physics step
#: against what it pushes) do not bounce, as in Box2D [m/s].
RESTITUTION_SPEED = 0.1
#: Fraction of an overlap beyond the slop that one position sweep removes.
POSITION_GAIN = 0.8
#: The coupled robots' Gauss-Seidel (wheel blocks and contact rows) stops once a sweep
#: changes no impulse by more than this share of the largest one (velocity errors near
#: 1e-6 m/s). A robot that touches nothing needs no sweeps: its wheels are solved exactly.
SETTLED = 1e-4
#: A wheel whose contact patch moves faster than this over the floor after the solve
#: slips [m/s]; one at its friction limit that another wheel helps hold does not.
SLIP_TOL = 1e-4


# ------------------------------------------------------------------------------ traction
@jit
def grip_forces(w1, w2, acc1, acc2, d1, d2, iw, mass, md, r, l):
    """Ground forces on the robot that keep both wheels gripping, ``(f1, f2, g)`` [N].

    ``f_k`` is the forward force at wheel k, from its spin balance
    ``I_w' α̈_k = d_k − r f_k`` with the wheel accelerations ``acc_k`` of eq. (26) and the
    drive torques ``d_k = u_k − B α̇_k − F_k`` (:func:`swarm_env.dynamics.wheel_drive`);
    ``g`` the total lateral force, ``m (d_C β̈ + β̇ v_A) = md β̈ + m β̇ v_A``.
    """
    f1 = (d1 - iw * acc1) / r
    f2 = (d2 - iw * acc2) / r
    k = r / (2.0 * l)
    g = md * k * (acc1 - acc2) + mass * k * (w1 - w2) * 0.5 * r * (w1 + w2)
    return f1, f2, g


@jit
def grip_holds(f1, f2, g, grip):
    """Whether forces ``(f1, f2, g)`` fit both friction discs of radius ``grip = μ N``."""
    if grip == np.inf:
        return True
    c1, c2 = grip * grip - f1 * f1, grip * grip - f2 * f2
    if c1 < 0.0 or c2 < 0.0:
        return False
    if 0.25 * g * g <= min(c1, c2):  # an equal split fits (the usual case, no square root)
        return True
    return abs(g) <= math.sqrt(c1) + math.sqrt(c2)


@jit
def wheel_matrix(invm, invi, iwinv, dc, r, l):
    """``M = J M⁻¹ Jᵀ`` of both wheels of a robot and its inverse ``Q``.

    Coordinates: the slips ``(σ1, σ2, σt)`` (rolling slip of wheel 1 and 2, the lateral slip
    of A, which both wheels share) and the impulses ``(a1, a2, b)`` (forward at wheel 1 and
    2, the total lateral one). ``M = [[m11, m12, m13], [m12, m11, −m13], [m13, −m13, m33]]``
    and ``Q`` has the same pattern. Returns ``(m11, m12, m13, m33, q11, q12, q13, q33)``.
    """
    il2 = l * l * invi
    m11 = invm + il2 + r * r * iwinv
    m12 = invm - il2
    m13 = -l * dc * invi
    m33 = invm + dc * dc * invi
    # the sum of the rolling slips decouples: M (z1 + z2) = (m11 + m12) (z1 + z2)
    # and their difference couples with the lateral slip through a 2 × 2 block
    hs = 0.5 / (m11 + m12)
    det = (m11 - m12) * m33 - 2.0 * m13 * m13
    return m11, m12, m13, m33, hs + 0.5 * m33 / det, hs - 0.5 * m33 / det, -m13 / det, (m11 - m12) / det


@jit
def _q_form(d1, d2, dt, q11, q12, q13, q33):
    """``z = Q d`` and ``½ dᵀ Q d`` for the pattern of :func:`wheel_matrix`."""
    z1 = q11 * d1 + q12 * d2 + q13 * dt
    z2 = q12 * d1 + q11 * d2 - q13 * dt
    zt = q13 * (d1 - d2) + q33 * dt
    return z1, z2, zt, 0.5 * (d1 * z1 + d2 * z2 + dt * zt)


@jit
def _disc_project(k11, k12, k22, l1, l2, c):
    """The point of the disc ``|λ| ≤ c`` nearest to ``λ* = (l1, l2)`` in the metric ``K``.

    Minimises ``½ (λ − λ*)ᵀ K (λ − λ*)`` on the disc: ``λ = (K + νI)⁻¹ K λ*`` with the
    multiplier ``ν ≥ 0`` found by Newton's method on ``1/|λ(ν)| − 1/c`` (monotone from
    ``ν = 0``, as in trust-region solvers). This is the impulse of a sliding wheel: the
    most energy-dissipating one that friction allows.
    """
    if c <= 0.0:
        return 0.0, 0.0
    b1 = k11 * l1 + k12 * l2
    b2 = k12 * l1 + k22 * l2
    # start at the root for K = k_min I, which lies left of the true root (|λ(ν)| shrinks
    # more slowly along K's larger eigenvalue), so Newton climbs to it monotonically
    half_tr = 0.5 * (k11 + k22)
    k_min = half_tr - math.sqrt(0.25 * (k11 - k22) ** 2 + k12 * k12)
    nu = max(k_min * (math.sqrt(l1 * l1 + l2 * l2) / c - 1.0), 0.0)
    x1, x2 = l1, l2
    for _ in range(30):
        a11, a22 = k11 + nu, k22 + nu
        inv = 1.0 / (a11 * a22 - k12 * k12)
        x1 = (a22 * b1 - k12 * b2) * inv
        x2 = (a11 * b2 - k12 * b1) * inv
        n2 = x1 * x1 + x2 * x2
        norm = math.sqrt(n2)
        if abs(norm - c) <= 1e-10 * c:  # (Newton converges quadratically: the next step is ~1e-20)
            break
        # y = (K + νI)⁻¹ x; φ = 1/|x| − 1/c, φ' = xᵀ y / |x|³, so φ/φ' = |x|² (1 − |x|/c) / xᵀy
        y1 = (a22 * x1 - k12 * x2) * inv
        y2 = (a11 * x2 - k12 * x1) * inv
        nu = max(nu - n2 * (1.0 - norm / c) / (x1 * y1 + x2 * y2), 0.0)
    norm = math.sqrt(x1 * x1 + x2 * x2)
    s = c / norm if norm > c else 1.0
    return x1 * s, x2 * s


@jit
def _disc_block(xk, xt, a, b, k11, k12, k22, c):
    """One projected Gauss-Seidel step of one wheel's impulse ``(a, b)`` given its slips
    ``(xk, xt)`` after all impulses, with the wheel's block ``K = [[k11, k12], [k12, k22]]``
    of ``J M⁻¹ Jᵀ``: the unconstrained step, projected onto the disc ``|λ| ≤ c`` in ``K``'s
    metric. Returns ``(a, b, clamped)``."""
    inv = 1.0 / (k11 * k22 - k12 * k12)
    na = a - (k22 * xk - k12 * xt) * inv
    nb = b - (k11 * xt - k12 * xk) * inv
    if na * na + nb * nb > c * c:
        na, nb = _disc_project(k11, k12, k22, na, nb, c)
        return na, nb, True
    return na, nb, False


@jit
def _wheels_gauss_seidel(s1, s2, st, m11, m12, m13, m33, c):
    """The impulses of :func:`wheel_solve` by projected Gauss-Seidel over the two wheels'
    discs to a relative change of 1e-14: the fallback where Newton's method does not
    converge (both wheels barely slide, or one starts without slip on a robot whose wheel
    matrix is far from the default's). Returns ``(a1, a2, b1, b2, slides1, slides2)``."""
    a1 = b1 = a2 = b2 = 0.0
    x1, x2, xt = s1, s2, st  # the slips after the impulses so far
    k1 = k2 = False
    for _ in range(5000):
        na, nb, k1 = _disc_block(x1, xt, a1, b1, m11, m13, m33, c)
        da, db = na - a1, nb - b1
        x1, x2, xt = x1 + m11 * da + m13 * db, x2 + m12 * da - m13 * db, xt + m13 * da + m33 * db
        a1, b1 = na, nb
        change = max(abs(da), abs(db))
        na, nb, k2 = _disc_block(x2, xt, a2, b2, m11, -m13, m33, c)
        da, db = na - a2, nb - b2
        x1, x2, xt = x1 + m12 * da + m13 * db, x2 + m11 * da - m13 * db, xt - m13 * da + m33 * db
        a2, b2 = na, nb
        change = max(change, abs(da), abs(db))
        if change <= 1e-14 * c:
            break
    return a1, a2, b1, b2, k1, k2


@jit
def _both_slide(s1, s2, st, q11, q12, q13, q33, m_top, c):
    """The impulses when both wheels slide: ``λ_k = −ρ_k (σ⁺_k, σ⁺_t)`` with the compliances
    ``ρ_k = 1/μ_k`` (the multipliers of the discs) such that ``|λ_k| = c``, where the post
    slips solve ``(Q + W) σ⁺ = Q σ``, ``W = diag(ρ1, ρ2, ρ1 + ρ2)``. Newton's method on the
    secular equations ``1/|λ_k(μ)| − 1/c = 0`` (nearly linear in μ, as in trust-region
    solvers), from ``μ_k = |σ_k|/c − m_top / 2`` (``m_top`` a bound on ``M``'s eigenvalues).
    Returns ``(a1, a2, b1, b2, converged)`` [N·s]."""
    y1, y2, yt, _ = _q_form(s1, s2, st, q11, q12, q13, q33)  # Q σ
    k1, k2 = math.sqrt(s1 * s1 + st * st) / c, math.sqrt(s2 * s2 + st * st) / c
    floor = 1e-3 * max(k1, k2)  # (> 0: a wheel that starts without slip slides through the other)
    mu1, mu2 = max(k1 - 0.5 * m_top, floor), max(k2 - 0.5 * m_top, floor)
    x1 = x2 = xt = r1 = r2 = 0.0
    converged = False
    for _ in range(40):
        r1, r2 = 1.0 / mu1, 1.0 / mu2
        h11, h22, h33 = q11 + r1, q11 + r2, q33 + r1 + r2
        h12, h13, h23 = q12, q13, -q13
        g11, g22, g33 = h22 * h33 - h23 * h23, h11 * h33 - h13 * h13, h11 * h22 - h12 * h12
        g12, g13, g23 = h13 * h23 - h12 * h33, h12 * h23 - h13 * h22, h12 * h13 - h11 * h23
        inv = 1.0 / (h11 * g11 + h12 * g12 + h13 * g13)
        g11, g22, g33, g12, g13, g23 = g11 * inv, g22 * inv, g33 * inv, g12 * inv, g13 * inv, g23 * inv
        x1 = g11 * y1 + g12 * y2 + g13 * yt
        x2 = g12 * y1 + g22 * y2 + g23 * yt
        xt = g13 * y1 + g23 * y2 + g33 * yt
        n1, n2 = math.sqrt(x1 * x1 + xt * xt), math.sqrt(x2 * x2 + xt * xt)
        l1, l2 = r1 * n1, r2 * n2  # |λ_k|
        f1, f2 = 1.0 / l1 - 1.0 / c, 1.0 / l2 - 1.0 / c
        if abs(f1) * c <= 1e-13 and abs(f2) * c <= 1e-13:  # (false for a NaN: then the fallback)
            converged = True
            break
        # ∂σ⁺/∂ρ1 = −G (σ1⁺, 0, σt⁺), ∂σ⁺/∂ρ2 = −G (0, σ2⁺, σt⁺), G = (Q + W)⁻¹
        u1, u2, ut = -(g11 * x1 + g13 * xt), -(g12 * x1 + g23 * xt), -(g13 * x1 + g33 * xt)
        v1, v2, vt = -(g12 * x2 + g13 * xt), -(g22 * x2 + g23 * xt), -(g23 * x2 + g33 * xt)
        # ∂|λ_k|/∂ρ_j, then ∂f_k/∂μ_j = ρ_j² ∂|λ_k|/∂ρ_j / |λ_k|²
        d11 = n1 + r1 * (x1 * u1 + xt * ut) / n1
        d12 = r1 * (x1 * v1 + xt * vt) / n1
        d21 = r2 * (x2 * u2 + xt * ut) / n2
        d22 = n2 + r2 * (x2 * v2 + xt * vt) / n2
        j11, j12 = r1 * r1 * d11 / (l1 * l1), r2 * r2 * d12 / (l1 * l1)
        j21, j22 = r1 * r1 * d21 / (l2 * l2), r2 * r2 * d22 / (l2 * l2)
        det = j11 * j22 - j12 * j21
        e1, e2 = -(j22 * f1 - j12 * f2) / det, -(j11 * f2 - j21 * f1) / det
        mu1, mu2 = max(mu1 + e1, 0.1 * mu1), max(mu2 + e2, 0.1 * mu2)  # (kept positive)
    s1, s2 = c / (r1 * math.sqrt(x1 * x1 + xt * xt)), c / (r2 * math.sqrt(x2 * x2 + xt * xt))
    return -r1 * x1 * s1, -r2 * x2 * s2, -r1 * xt * s1, -r2 * xt * s2, converged


@jit
def wheel_solve(s1, s2, st, m11, m12, m13, m33, q11, q12, q13, q33, c):
    """The friction impulses of both wheels of a robot, exactly (docs/model.md §5).

    Minimises the kinetic energy after the impulse, ``½ zᵀ M z + σᵀ z`` over the wheel
    impulses ``λ_k = (a_k, b_k)`` with ``|λ_k| ≤ c = μ N h`` and ``b = b1 + b2`` (both wheels
    share the lateral slip ``σt``), given the slips ``σ`` without them and the matrices of
    :func:`wheel_matrix`. The minimiser is unique and is the one point that meets the
    conditions of Coulomb's law with maximal dissipation: a wheel inside its disc sticks
    (its slip ends at zero), a wheel on it slides with its impulse opposing its slip
    after the impulse, ``λ_k = −c σ⁺_k / |σ⁺_k|``. The cases are tried in turn, each only
    where the bounds ``|z| ≤ c`` allow it: both stick (one 3 × 3 solve), one sticks and
    the other slides forward only (a 2 × 2 solve; the shared lateral slip is then zero), both
    slide (:func:`_both_slide`; where its Newton iteration does not converge, projected
    Gauss-Seidel over the two discs, :func:`_wheels_gauss_seidel`).
    Returns ``(a1, a2, b1, b2, slides1, slides2)`` [N·s].
    """
    if c <= 0.0:  # a frictionless floor
        return 0.0, 0.0, 0.0, 0.0, s1 * s1 + st * st > 0.0, s2 * s2 + st * st > 0.0
    # a wheel can stick only if its slip can be cancelled by impulses within the discs
    can1 = abs(s1) <= c * (abs(m11) + abs(m12) + 2.0 * abs(m13))
    can2 = abs(s2) <= c * (abs(m11) + abs(m12) + 2.0 * abs(m13))
    if abs(st) <= c * (2.0 * abs(m13) + 2.0 * m33) and (can1 or can2):
        if can1 and can2:  # both stick: σ⁺ = 0
            a1 = -(q11 * s1 + q12 * s2 + q13 * st)
            a2 = -(q12 * s1 + q11 * s2 - q13 * st)
            b = -(q13 * (s1 - s2) + q33 * st)
            r1, r2 = c * c - a1 * a1, c * c - a2 * a2
            if r1 >= 0.0 and r2 >= 0.0:
                r1, r2 = math.sqrt(r1), math.sqrt(r2)
                if abs(b) <= r1 + r2:  # a split of b fits both discs: in proportion to their room
                    f = 0.5 if r1 + r2 == 0.0 or r1 == np.inf or r2 == np.inf else r1 / (r1 + r2)
                    return a1, a2, b * f, b * (1.0 - f), False, False
        det = m11 * m33 - m13 * m13
        if can2:  # wheel 2 sticks, wheel 1 slides forward: σ2⁺ = σt⁺ = 0, a1 = −c sgn σ1⁺
            # (a2, b) = base + a1 dir, σ1⁺ = σ10 + S a1 with S > 0 (a Schur complement of M)
            p2, pb = (-m33 * s2 - m13 * st) / det, (-m13 * s2 - m11 * st) / det
            d2, db = (-m33 * m12 - m13 * m13) / det, (-m13 * m12 - m11 * m13) / det
            s10 = s1 + m12 * p2 + m13 * pb
            schur = m11 + m12 * d2 + m13 * db
            if abs(s10) > schur * c:
                a1 = -c if s10 > 0.0 else c
                a2, b = p2 + a1 * d2, pb + a1 * db
                if a2 * a2 + b * b <= c * c:
                    return a1, a2, 0.0, b, True, False
        if can1:  # wheel 1 sticks, wheel 2 slides forward
            p1, pb = (-m33 * s1 + m13 * st) / det, (m13 * s1 - m11 * st) / det
            d1, db = (-m33 * m12 - m13 * m13) / det, (m13 * m12 + m11 * m13) / det
            s20 = s2 + m12 * p1 - m13 * pb
            schur = m11 + m12 * d1 - m13 * db
            if abs(s20) > schur * c:
                a2 = -c if s20 > 0.0 else c
                a1, b = p1 + a2 * d1, pb + a2 * db
                if a1 * a1 + b * b <= c * c:
                    return a1, a2, b, 0.0, False, True
    a1, a2, b1, b2, converged = _both_slide(s1, s2, st, q11, q12, q13, q33,
                                            m11 + abs(m12) + 2.0 * abs(m13) + m33, c)
    if converged:
        return a1, a2, b1, b2, True, True
    return _wheels_gauss_seidel(s1, s2, st, m11, m12, m13, m33, c)


@jit
def robot_slips(vx, vy, om, w1, w2, ce, se, dc, r, l):
    """Slips of a robot's wheels ``(σ1, σ2, σt)`` [m/s]: the rolling slip of each contact
    patch, ``v_C·ê − side·l β̇ − r α̇_k`` (side −1 for the right wheel 1, +1 for the left
    wheel 2), and the lateral slip of A, ``v_C·n̂ − d_C β̇``, that both share."""
    fwd = vx * ce + vy * se
    return fwd + l * om - r * w1, fwd - l * om - r * w2, -vx * se + vy * ce - dc * om


@jit
def wheels(vx, vy, om, w1, w2, ce, se, invm, invi, dc, iwinv, r, l, a1, a2, b, cone):
    """One block step of both wheels of a robot: their impulse ``(a1, a2, b)`` (forward at
    each wheel, total lateral [N·s]) solved exactly (:func:`wheel_solve`) given everything
    else that acts on the robot, with ``cone = μ N h``. Velocities: ``v_C`` (world)
    ``(vx, vy)``, yaw rate ``om``, wheel speeds; heading ``(ce, se)``.
    Returns ``(vx, vy, om, α̇1, α̇2, a1, a2, b, slides1, slides2)``."""
    m11, m12, m13, m33, q11, q12, q13, q33 = wheel_matrix(invm, invi, iwinv, dc, r, l)
    s1, s2, st = robot_slips(vx, vy, om, w1, w2, ce, se, dc, r, l)
    # the slips without this block's own impulse
    s1 -= m11 * a1 + m12 * a2 + m13 * b
    s2 -= m12 * a1 + m11 * a2 - m13 * b
    st -= m13 * (a1 - a2) + m33 * b
    n1, n2, nb1, nb2, k1, k2 = wheel_solve(s1, s2, st, m11, m12, m13, m33, q11, q12, q13, q33, cone)
    d1, d2, db = n1 - a1, n2 - a2, nb1 + nb2 - b
    fwd = d1 + d2
    vx += (fwd * ce - db * se) * invm
    vy += (fwd * se + db * ce) * invm
    om += (l * (d1 - d2) - dc * db) * invi
    w1 -= r * d1 * iwinv
    w2 -= r * d2 * iwinv
    return vx, vy, om, w1, w2, n1, n2, nb1 + nb2, k1, k2


@jit
def slip_speed(vx, vy, om, w, ce, se, side, dc, r, l):
    """Speed of wheel ``side``'s contact patch over the floor [m/s] (0 while it grips)."""
    sl = vx * ce + vy * se - side * l * om - r * w
    st = -vx * se + vy * ce - dc * om
    return math.sqrt(sl * sl + st * st)


@jit
def slipping(vx, vy, om, w1, w2, ce, se, dc, r, l, k1, k2):
    """After the solve: the slip speed of each wheel at its friction limit (0 for one
    inside it) and whether both grip (``≤ SLIP_TOL``): ``(s1, s2, stuck)`` [m/s]."""
    s1 = slip_speed(vx, vy, om, w1, ce, se, -1.0, dc, r, l) if k1 else 0.0
    s2 = slip_speed(vx, vy, om, w2, ce, se, 1.0, dc, r, l) if k2 else 0.0
    return s1, s2, s1 <= SLIP_TOL and s2 <= SLIP_TOL


@jit
def body_velocity(u, v, om, ce, se, dc):
    """World velocity of C from the robot-frame velocity of A ``(U, V)`` and yaw rate."""
    vt = v + om * dc
    return u * ce - vt * se, u * se + vt * ce


@jit
def free_pose(px, py, vx, vy, c0, s0, c1, s1, dc, h):
    """Where A goes in a step ``h`` of a free rigid body [m]: C moves with its velocity
    ``(vx, vy)`` and the heading turns from ``(c0, s0)`` to ``(c1, s1)``, so A, a distance
    ``d_C`` behind C, moves by ``h v_C + d_C (ê(β0) − ê(β1))`` (exact: a body spinning
    while it slides keeps its centre of mass on a straight line and its angular momentum)."""
    return px + h * vx + dc * (c0 - c1), py + h * vy + dc * (s0 - s1)


@jit
def slip_free(px, py, beta, ce, se, q1, q2, w1, w2, u, v, om, u1, u2, b, f, iw, dc, eps_f, h):
    """The force-free semi-implicit step of a robot whose wheels may slip.

    Wheels: ``(I_w' + h B) α̇⁺ = I_w' α̇ + h (u − F(α̇))`` (damping implicit); body: no
    force, so ``v_C`` and ``β̇`` are kept; then the pose moves exactly as a free rigid body
    does with these velocities (:func:`free_pose`) and the wheel angles with theirs (the
    impulses solved afterwards correct both, :func:`finish`). ``(ce, se)``
    is ``(cos β, sin β)``. Returns ``(x, y, β, cos β, sin β, α1, α2, vx, vy, β̇, α̇1, α̇2)``
    with ``(vx, vy)`` the world velocity of C.
    """
    vx, vy = body_velocity(u, v, om, ce, se, dc)
    den = iw + h * b
    w1 = (iw * w1 + h * (u1 - f * tanh(w1 / eps_f))) / den
    w2 = (iw * w2 + h * (u2 - f * tanh(w2 / eps_f))) / den
    c, s = cos_sin_shifted(ce, se, h * om)
    px, py = free_pose(px, py, vx, vy, ce, se, c, s, dc, h)
    beta += h * om
    ce, se = c, s
    q1 += h * w1
    q2 += h * w2
    return px, py, beta, ce, se, q1, q2, vx, vy, om, w1, w2


@jit
def finish(px, py, beta, q1, q2, vx, vy, om, w1, w2, vx0, vy0, om0, w10, w20, ce, se, dc, stuck, r, l, h):
    """After the impulses: move the pose as the free rigid body with the velocities after
    them (:func:`free_pose` from the start of the step) and return the robot-frame state.

    ``(vx0, …)`` are the velocities before the impulses (those the free step moved the pose
    with), ``(ce, se)`` the heading ``(cos β, sin β)`` after the free step, at which they
    were solved. A robot whose wheels both stuck returns to the
    gripping model (``V = 0`` and ``U``, ``β̇`` from the wheels). Returns
    ``(x, y, β, cos β, sin β, α1, α2, α̇1, α̇2, U, V, β̇)``.
    """
    dom = om - om0
    c, s = cos_sin_shifted(ce, se, h * dom)
    # the free step put A at A0 + h v0 + d_C (ê(β0) − ê(β)); now A0 + h v + d_C (ê(β0) − ê(β'))
    px += h * (vx - vx0) + dc * (ce - c)
    py += h * (vy - vy0) + dc * (se - s)
    beta += h * dom
    q1 += h * (w1 - w10)
    q2 += h * (w2 - w20)
    if stuck:
        return px, py, beta, c, s, q1, q2, w1, w2, 0.5 * r * (w1 + w2), 0.0, r / (2.0 * l) * (w1 - w2)
    return px, py, beta, c, s, q1, q2, w1, w2, vx * c + vy * s, -vx * s + vy * c - om * dc, om


# ------------------------------------------------------------------------------ contacts
@jit
def wall_row(px, py, x1, y1, x2, y2, radius):
    """Unit normal from a disc at ``(px, py)`` toward the wall ``(x1, y1)-(x2, y2)``, and
    the gap [m].

    Walls are one-sided: the free side is on the left of the direction ``x1 → x2`` (the
    arena's walls run counter-clockwise), so a disc whose centre has crossed the wall's line
    is pushed back to the free side, never through. Beyond the segment's ends the wall is
    its end point.
    """
    ex, ey = x2 - x1, y2 - y1
    ll = ex * ex + ey * ey
    t = 0.0 if ll <= 0.0 else ((px - x1) * ex + (py - y1) * ey) / ll
    if 0.0 < t < 1.0:
        norm = math.sqrt(ll)
        side = (ex * (py - y1) - ey * (px - x1)) / norm  # signed distance, > 0 on the free side
        return ey / norm, -ex / norm, side - radius
    qx, qy = (x1, y1) if t <= 0.0 else (x2, y2)
    return pair_row(qx - px, qy - py, radius)


@jit
def pair_row(dx, dy, radius_sum):
    """Unit normal from body i to body j and their gap, from ``(dx, dy) = p_j − p_i`` [m]."""
    d = math.sqrt(dx * dx + dy * dy)
    if d > 0.0:
        return dx / d, dy / d, d - radius_sum
    return 1.0, 0.0, -radius_sum


@jit
def pair_push(gap, slop, invm_i, invm_j):
    """Position correction of one overlapping pair: how far to push each disc apart along
    the normal, ``(s_i, s_j)`` [m] (``POSITION_GAIN`` of the overlap beyond ``slop``, shared
    by inverse mass; 0 when within the slop)."""
    c = gap + slop
    if c >= 0.0:
        return 0.0, 0.0
    corr = -POSITION_GAIN * c / (invm_i + invm_j)
    return corr * invm_i, corr * invm_j
