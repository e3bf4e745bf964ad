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
``B`` implicit, the body force-free), after which impulses are solved by projected
Gauss-Seidel (sequential impulses, as in Box2D and Chipmunk):

* per wheel, a 2 × 2 block (rolling and lateral slip of the contact patch) whose impulse
  is confined to the friction disc of radius ``μ N h`` (:func:`wheel_block`, solved
  exactly on the disc by :func:`disc_project`): a wheel that needs less sticks, one that
  needs more slides with the full friction force opposing its slip;
* per touching pair (:func:`pair_row`), and per robot and static disc or wall, a normal
  impulse ``λ ≥ 0`` along the line of centres, equal and opposite on the two bodies; it
  passes through A, so it turns a robot only through the offset of C. The target normal
  velocity is ``min(0, v_n − gap / h)``: a pair ends the step at most touching (the
  impulse is applied as if at the start of the step, so positions move by ``h Δv``), and
  no target asks for separation, so the solve never adds kinetic energy (each block and
  row step minimises the energy along its own coordinates inside a convex set that
  contains the current impulse).

A push along the heading reaches the wheels through the rolling constraint, i.e. through
the Jacobian of eq. (21); a sideways push must overcome the wheels' lateral grip before
the robot slides. A short position pass (:func:`pair_push`) then removes any overlap left
beyond ``contact_slop`` by moving the discs apart, without touching velocities.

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
    "CONTACT_TOL", "CMAX", "SLIP_TOL", "SETTLED", "candidate_slots", "grip_forces", "grip_holds",
    "grip_split", "disc_project",
    "wheel_block", "wheel_pair", "slipping", "slip_free", "body_velocity", "finish", "pair_row", "pair_push",
    "wall_row",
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
#: Fraction of an overlap beyond the slop that one position sweep removes.
POSITION_GAIN = 0.8
#: The impulse solve stops once a sweep changes no impulse by more than this share of the
#: largest one (velocity errors near 1e-6 m/s): robots that grip and touch nothing settle
#: at once, sliding wheels in a few sweeps.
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
def grip_split(f1, f2, g, grip):
    """Shares ``(g1, g2)`` of the lateral force ``g`` in proportion to each wheel's spare grip."""
    if grip == np.inf:
        return 0.5 * g, 0.5 * g
    c1 = math.sqrt(max(grip * grip - f1 * f1, 0.0))
    c2 = math.sqrt(max(grip * grip - f2 * f2, 0.0))
    if c1 + c2 <= 0.0:
        return 0.5 * g, 0.5 * g
    return g * c1 / (c1 + c2), g * c2 / (c1 + c2)


@jit
def disc_project(k11, k12, k22, l1, l2, c):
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
def wheel_block(vx, vy, om, w, ce, se, side, invm, invi, dc, iwinv, r, l, lam_l, lam_t, cone):
    """One Gauss-Seidel step of wheel ``side`` (−1 right wheel 1, +1 left wheel 2).

    The slip of its contact patch, forward ``σ_l = v_C·ê − side·l·β̇ − r α̇`` and lateral
    ``σ_t = v_C·n̂ − d_C β̇``, is driven to zero by an impulse ``(λ_l, λ_t)`` whose
    accumulated value stays in the friction disc of radius ``cone = μ N h``. Velocities:
    ``v_C`` (world) ``(vx, vy)``, yaw rate ``om``, wheel speed ``w``; heading ``(ce, se)``.
    Returns ``(vx, vy, om, w, λ_l, λ_t, clamped)``.
    """
    sl = vx * ce + vy * se - side * l * om - r * w
    st = -vx * se + vy * ce - dc * om
    k11 = invm + l * l * invi + r * r * iwinv
    k12 = side * l * dc * invi
    k22 = invm + dc * dc * invi
    inv = 1.0 / (k11 * k22 - k12 * k12)
    nl = lam_l - (k22 * sl - k12 * st) * inv
    nt = lam_t - (k11 * st - k12 * sl) * inv
    clamped = False
    if nl * nl + nt * nt > cone * cone:
        nl, nt = disc_project(k11, k12, k22, nl, nt, cone)
        clamped = True
    dl, dt = nl - lam_l, nt - lam_t
    vx += (dl * ce - dt * se) * invm
    vy += (dl * se + dt * ce) * invm
    om += (-side * l * dl - dc * dt) * invi
    w += -r * dl * iwinv
    return vx, vy, om, w, nl, nt, clamped


@jit
def slip_speed(vx, vy, om, w, ce, se, side, dc, r, l):
    """Speed of wheel ``side``'s contact patch over the floor [m/s] (0 while it grips)."""
    sl = vx * ce + vy * se - side * l * om - r * w
    st = -vx * se + vy * ce - dc * om
    return math.sqrt(sl * sl + st * st)


@jit
def wheel_pair(vx, vy, om, w1, w2, ce, se, invm, invi, dc, iwinv, r, l, l1l, l1t, l2l, l2t, cone):
    """One Gauss-Seidel sweep over both wheels of a robot (:func:`wheel_block`, right then
    left). Returns ``(vx, vy, om, α̇1, α̇2, λ1l, λ1t, λ2l, λ2t, clamped1, clamped2)``."""
    vx, vy, om, w1, l1l, l1t, k1 = wheel_block(vx, vy, om, w1, ce, se, -1.0, invm, invi, dc, iwinv, r, l,
                                               l1l, l1t, cone)
    vx, vy, om, w2, l2l, l2t, k2 = wheel_block(vx, vy, om, w2, ce, se, 1.0, invm, invi, dc, iwinv, r, l,
                                               l2l, l2t, cone)
    return vx, vy, om, w1, w2, l1l, l1t, l2l, l2t, k1, k2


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
def slip_free(px, py, beta, ce, se, q1, q2, w1, w2, u, v, om, u1, u2, b, f, iw, dc, eps_f, h):
    """The force-free semi-implicit step of a robot whose wheels may slip.

    Wheels: ``(I_w' + h B) α̇⁺ = I_w' α̇ + h (u − F(α̇))`` (damping implicit); body: no
    force, so ``v_C`` and ``β̇`` are kept; then the pose and wheel angles move with these
    velocities (the impulses solved afterwards add ``h Δv``, :func:`finish`). ``(ce, se)``
    is ``(cos β, sin β)``. Returns ``(x, y, β, cos β, sin β, α1, α2, vx, vy, β̇, α̇1, α̇2)``
    with ``(vx, vy)`` the world velocity of C.
    """
    vx, vy = body_velocity(u, v, om, ce, se, dc)
    den = iw + h * b
    w1 = (iw * w1 + h * (u1 - f * tanh(w1 / eps_f))) / den
    w2 = (iw * w2 + h * (u2 - f * tanh(w2 / eps_f))) / den
    px += h * (vx + om * dc * se)
    py += h * (vy - om * dc * ce)
    beta += h * om
    ce, se = cos_sin_shifted(ce, se, h * om)
    q1 += h * w1
    q2 += h * w2
    return px, py, beta, ce, se, q1, q2, vx, vy, om, w1, w2


@jit
def finish(px, py, beta, q1, q2, vx, vy, om, w1, w2, vx0, vy0, om0, w10, w20, ce, se, dc, stuck, r, l, h):
    """After the impulses: move the pose by ``h Δv`` and return the robot-frame state.

    ``(vx0, …)`` are the velocities before the impulses, ``(ce, se)`` the heading
    ``(cos β, sin β)`` they were solved at. A robot whose wheels both stuck returns to the
    gripping model (``V = 0`` and ``U``, ``β̇`` from the wheels). Returns
    ``(x, y, β, cos β, sin β, α1, α2, α̇1, α̇2, U, V, β̇)``.
    """
    dom = om - om0
    px += h * ((vx - vx0) + dom * dc * se)
    py += h * ((vy - vy0) - dom * dc * ce)
    beta += h * dom
    c, s = cos_sin_shifted(ce, se, h * dom)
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
