"""The paper's two-stage controller, compiled: scalar equations and their array forms.

Stage 1, DPD (section 2.2): from the distance-error vector to desired velocities,

    e_δ = |e_δ⃗|,   ψ = atan2(e_δy, e_δx) − β                         (5)
    u_v = k_DP e_δ cos ψ / (1 + k_DD cos² ψ)                          (14)
    u_β = k_DP cos ψ sin ψ / (1 + k_DD cos² ψ) + λ ψ                   (16)

followed by the practical parts named in the paper's summary: a proximity zone
(``e_δ < ε_p`` commands a stop), saturation ``|u_v| ≤ v_max``, a smooth ramp (the rate
of change of the commanded ``u_v`` is limited) and a wheel-speed limit that bounds
``u_β``. The shaping (saturation, ramp, wheel-speed limit) is applied to every stage-1
command, the paper's or a learned policy's, by :func:`shape`.

Stage 2, PD tracking (sections 2.3-2.4): ``u = k_P e_t − k_D q̇`` (27) with
``e_t = q_d − q`` and ``q_d`` integrated from the desired wheel speeds of eq. (21).

The scalar functions (``polar``, ``dpd``, ``shape``, ``advance``, ``pd``) are the only
implementation: the kernel calls them per robot, the reference policy calls them on
observations (:func:`policy_torque`, :func:`policy_velocity`), and the array functions
(``polar_error``, ``dpd_command`` …) run them over numpy arrays for Python callers.
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import jit
from .dynamics import C_M11, C_M12, coriolis, energy, tanh, wheel_speeds, wrap
from .params import Coefficients, DPDParams, PDParams

__all__ = [
    "polar", "dpd", "shape", "advance", "pd", "lyapunov",
    "polar_error", "dpd_command", "shape_command", "advance_desired", "pd_torque",
    "beta_dot_max", "lyapunov_dpd", "lyapunov_pd", "policy_torque", "policy_velocity",
    "pd_ff", "computed_torque", "sliding_mode", "inverse_dynamics", "LAW_PD", "LAW_PD_FF",
    "LAW_COMPUTED_TORQUE", "LAW_SLIDING_MODE",
    "leader_term", "goal_term", "obstacle_term", "path_point", "leader_command", "PATH_LEMNISCATE",
    "PATH_CIRCLE", "LEADER_PATHS", "NAV_P", "NAV_I", "nav_arrays",
]


# ---------------------------------------------------------------- the equations (scalar)
@jit
def polar(ex, ey, beta):
    """Eq. (5): ``(e_δ [m], ψ [rad])`` from the world-frame error vector; ``ψ = 0`` where ``e_δ = 0``."""
    e = math.hypot(ex, ey)
    if e > 0.0:
        return e, wrap(math.atan2(ey, ex) - beta)
    return e, 0.0


@jit
def dpd(e_delta, psi, k_dp, k_dd, lam, eps_p, eps_exit, in_zone):
    """Eqs. (14) and (16) with the proximity zone: ``(u_v [m/s], u_β [rad/s], in_zone)``, not
    yet shaped.

    A robot enters the zone (and is commanded to stop) where ``e_δ < eps_p`` and leaves it
    once ``e_δ ≥ eps_exit`` (hysteresis, ``eps_exit ≥ eps_p``); ``in_zone`` is whether it
    stands still under a stop already (the kernel and the reference policy take it as
    "the shaped command in force is exactly zero", which a policy can observe).
    """
    if e_delta < eps_p or (in_zone and e_delta < eps_exit):
        return 0.0, 0.0, True
    c = math.cos(psi)
    s = math.sin(psi)
    den = 1.0 + k_dd * c * c
    return k_dp * e_delta * c / den, k_dp * c * s / den + lam * psi, False


@jit
def _clip(x, lo, hi):
    return min(max(x, lo), hi)


@jit
def shape(u_v, u_beta, u_v_prev, u_beta_prev, v_max, accel_max, beta_acc_max, period, wheel_speed_max, r, l):
    """Saturate, ramp and wheel-limit a stage-1 command ``(u_v, u_β)``.

    1. ``|u_v| ≤ v_max``;
    2. ramps: ``|u_v − u_v,prev| ≤ accel_max · period`` and
       ``|u_β − u_β,prev| ≤ beta_acc_max · period``;
    3. wheel-speed limit: ``|u_v|/r + |u_β| l/r ≤ wheel_speed_max``, enforced by bounding
       ``u_β`` (the linear command keeps priority); if ``u_v`` alone exceeds the wheel
       limit it is reduced too.
    """
    v = _clip(u_v, -v_max, v_max)
    step = accel_max * period
    v = _clip(v, u_v_prev - step, u_v_prev + step)
    rim = wheel_speed_max * r
    v = _clip(v, -rim, rim)
    b_max = (rim - abs(v)) / l
    turn = beta_acc_max * period
    b = _clip(u_beta, u_beta_prev - turn, u_beta_prev + turn)
    return v, _clip(b, -b_max, b_max)


@jit
def advance(qd1, qd2, q1, q2, u_v, u_beta, r, l, period, e_t_max):
    """One period of the desired wheel angles: ``q̇_d`` of eq. (21), ``q_d ← q_d + period · q̇_d``,
    and the anti-windup bound ``|q_d − q| ≤ e_t_max``. Returns ``(q_d1, q_d2, q̇_d1, q̇_d2)``."""
    wd1, wd2 = wheel_speeds(u_v, u_beta, r, l)
    qd1 = q1 + _clip(qd1 + period * wd1 - q1, -e_t_max, e_t_max)
    qd2 = q2 + _clip(qd2 + period * wd2 - q2, -e_t_max, e_t_max)
    return qd1, qd2, wd1, wd2


@jit
def pd(e1, e2, w1, w2, k_p, k_d):
    """Eq. (27): ``u = k_P e_t − k_D q̇`` [N·m]."""
    return k_p * e1 - k_d * w1, k_p * e2 - k_d * w2


@jit
def pd_ff(e1, e2, w1, w2, wd1, wd2, k_p, k_d):
    """Eq. (27) with desired-speed feed-forward: ``u = k_P e_t + k_D (q̇_d − q̇)`` [N·m]
    (the paper's PD damps ``q̇`` itself, so it lags a moving ``q_d``)."""
    return k_p * e1 + k_d * (wd1 - w1), k_p * e2 + k_d * (wd2 - w2)


@jit
def inverse_dynamics(r1, r2, w1, w2, m11, m12, a4, b, f, eps_f):
    """The wheel torques of eq. (26) that give wheel accelerations ``(r1, r2)`` at speeds
    ``q̇ = (w1, w2)`` on the model with the coefficients given:
    ``u = [M+J] r + C(q̇) q̇ + B q̇ + F(q̇)`` [N·m]."""
    c = coriolis(w1, w2, a4)
    u1 = m11 * r1 + m12 * r2 + c * w2 + b * w1 + f * tanh(w1 / eps_f)
    u2 = m12 * r1 + m11 * r2 - c * w1 + b * w2 + f * tanh(w2 / eps_f)
    return u1, u2


@jit
def computed_torque(e1, e2, w1, w2, wd1, wd2, k_p, k_d, m11, m12, a4, b, f, eps_f):
    """Inverse dynamics of eq. (26) plus PD on the errors [N·m]:

        u = [M+J] r + C(q̇) q̇ + B q̇ + F(q̇),   r = (k_P e_t + k_D (q̇_d − q̇)) / m11

    with the nominal coefficients. The gains are those of :func:`pd_ff` divided by the
    wheel's inertia ``m11`` (the same closed-loop stiffness per unit inertia); ``q̈_d`` is
    taken as 0, because the command ramp bounds it and the observation does not hold it.
    """
    r1 = (k_p * e1 + k_d * (wd1 - w1)) / m11
    r2 = (k_p * e2 + k_d * (wd2 - w2)) / m11
    return inverse_dynamics(r1, r2, w1, w2, m11, m12, a4, b, f, eps_f)


@jit
def sliding_mode(e1, e2, w1, w2, wd1, wd2, lam, k_s, phi, m11, m12, a4, b, f, eps_f):
    """Sliding-mode tracking with a boundary layer (Slotine and Li, *Applied Nonlinear
    Control*, 1991, §7.1-7.2) on the nominal model of eq. (26) [N·m]:

        s = ė + λ e,   u = [M+J] (λ ė) + C(q̇) q̇ + B q̇ + F(q̇) + K sat(s / φ)

    with ``e = e_t = q_d − q``, ``ė = q̇_d − q̇`` and ``q̈_d`` taken as 0. The switching term
    ``K sat(s/φ)`` [N·m] drives ``s`` into the layer ``|s| ≤ φ`` [rad/s] against model
    errors up to ``K`` (a heavier payload, other friction): robust where computed torque's
    exact cancellation fails."""
    de1, de2 = wd1 - w1, wd2 - w2
    u1, u2 = inverse_dynamics(lam * de1, lam * de2, w1, w2, m11, m12, a4, b, f, eps_f)
    u1 += k_s * _clip((de1 + lam * e1) / phi, -1.0, 1.0)
    u2 += k_s * _clip((de2 + lam * e2) / phi, -1.0, 1.0)
    return u1, u2


@jit
def lyapunov(e_delta, psi):
    """Eq. (9): ``V = ½ e_δ² + ½ ψ²``."""
    return 0.5 * e_delta * e_delta + 0.5 * psi * psi


# ------------------------------------------------- the navigational terms (our extension)
# Olfati-Saber's flocking framework (IEEE TAC 2006) adds a navigational feedback toward a
# γ-agent (a leader or a goal) and a repulsion from β-agents (obstacles) to the lattice
# potential. Our DPD plays that potential's part, so the terms are added to the
# distance-error vector e_δ⃗ of eq. (1) before eqs. (5), (14), (16) (docs/model.md §6).
# They are sums of vectors and so hold in any frame: the kernel calls them in the world
# frame, the reference policy on the observation's robot-frame vectors.
PATH_LEMNISCATE, PATH_CIRCLE = 0, 1
#: the leader's paths by name (``ScenarioParams.leader_path``), in the order of their kinds above
LEADER_PATHS = ("lemniscate", "circle")


@jit
def leader_term(dx, dy, delta, gain):
    """A spring of rest length ``δ`` and weight ``c_L`` to the sensed leader at ``(dx, dy)``
    from the robot: ``c_L (d − δ) d̂`` [m] (the γ-agent's position feedback)."""
    d = math.hypot(dx, dy)
    if d <= 0.0:
        return 0.0, 0.0
    k = gain * (d - delta) / d
    return k * dx, k * dy


@jit
def goal_term(gx, gy, gain, sat, hold):
    """The attraction to a goal at ``(gx, gy)`` from the robot, saturated and silent within
    ``hold`` of the goal, where the lattice alone shapes the swarm:
    ``c_G min(max(d − hold, 0), s) ĝ`` [m]."""
    d = math.hypot(gx, gy)
    if d <= hold:
        return 0.0, 0.0
    k = gain * min(d - hold, sat) / d
    return k * gx, k * gy


@jit
def obstacle_term(sx, sy, radius, reach, gain, swirl, gx, gy):
    """The repulsion from an obstacle surface point at ``(sx, sy)`` from the robot's
    centre (a β-agent): ``c_O (1 − c / reach)² (−ŝ + swirl · t̂)`` [m] at clearance
    ``c = |s| − radius`` below ``reach``, else 0; ``t̂ ⊥ ŝ`` is turned toward the goal
    direction ``(gx, gy)`` (to the left of ``ŝ`` when there is none), so that a robot slides
    round an obstacle instead of stalling in front of it."""
    d = math.hypot(sx, sy)
    if d <= 0.0:
        return 0.0, 0.0
    c = d - radius
    if c >= reach:
        return 0.0, 0.0
    z = 1.0 - max(c, 0.0) / reach
    k = gain * z * z
    ux, uy = sx / d, sy / d
    tx, ty = -uy, ux
    if tx * gx + ty * gy < 0.0:
        tx, ty = uy, -ux
    return k * (-ux + swirl * tx), k * (-uy + swirl * ty)


@jit
def path_point(t, kind, a, omega):
    """The leader's scripted path at time ``t`` [s]: ``(x, y, ẋ, ẏ, ẍ, ÿ)``, through the
    origin at ``t = 0``. :data:`PATH_LEMNISCATE`: Gerono's lemniscate ``x = a sin θ``,
    ``y = a sin θ cos θ``; :data:`PATH_CIRCLE`: ``x = a sin θ``, ``y = a (1 − cos θ)``;
    ``θ = Ω t``."""
    th = omega * t
    s1, c1 = math.sin(th), math.cos(th)
    if kind == PATH_CIRCLE:
        return (a * s1, a * (1.0 - c1), a * omega * c1, a * omega * s1, -a * omega * omega * s1,
                a * omega * omega * c1)
    s2, c2 = math.sin(2.0 * th), math.cos(2.0 * th)
    return (a * s1, 0.5 * a * s2, a * omega * c1, a * omega * c2, -a * omega * omega * s1,
            -2.0 * a * omega * omega * s2)


@jit
def leader_command(px, py, beta, t, kind, a, omega, kx, ky, kth):
    """The leader's stage-1 command ``(u_v [m/s], u_β [rad/s])``: Kanayama's tracking law
    for a unicycle (Kanayama et al., ICRA 1990) on :func:`path_point`,

        u_v = v_r cos e_θ + k_x e_x,   u_β = ω_r + v_r (k_y e_y + k_θ sin e_θ),

    with the errors ``(e_x, e_y)`` of the path point in the robot frame and ``e_θ`` of the
    path's heading. It is shaped like every stage-1 command (:func:`shape`)."""
    xr, yr, dx, dy, ddx, ddy = path_point(t, kind, a, omega)
    v2 = dx * dx + dy * dy
    vr = math.sqrt(v2)
    wr = (dx * ddy - dy * ddx) / v2 if v2 > 0.0 else 0.0
    c, s = math.cos(beta), math.sin(beta)
    ex = c * (xr - px) + s * (yr - py)
    ey = -s * (xr - px) + c * (yr - py)
    eth = wrap(math.atan2(dy, dx) - beta)
    return vr * math.cos(eth) + kx * ex, wr + vr * (ky * ey + kth * math.sin(eth))


# ----------------------------------------------------------------- the reference policy
#: the tracking laws of :func:`policy_torque`
LAW_PD, LAW_PD_FF, LAW_COMPUTED_TORQUE, LAW_SLIDING_MODE = 0, 1, 2, 3


@jit
def policy_torque(obs, o_et, s_et, o_w, s_w, o_wd, s_wd, law, k_p, k_d, m11, m12, a4, b, f, eps_f, u_max,
                  extra):
    """A tracking stage on observations ``(M, D)``: normalised voltages ``(M, 2)`` float32.

    ``law``: :data:`LAW_PD` the PD of eq. (27); :data:`LAW_PD_FF` :func:`pd_ff`;
    :data:`LAW_COMPUTED_TORQUE` :func:`computed_torque` with the coefficients given (the
    nominal robot's: the policy does not know a randomised robot's);
    :data:`LAW_SLIDING_MODE` :func:`sliding_mode` with ``extra = (λ, K, φ)``.
    ``o_*`` are the slice starts of ``e_t``, ``q̇`` and ``q̇_d`` in the layout, ``s_*`` their
    scales.
    """
    out = np.empty((obs.shape[0], 2), dtype=np.float32)
    for k in range(obs.shape[0]):
        e1 = np.float64(obs[k, o_et]) * s_et
        e2 = np.float64(obs[k, o_et + 1]) * s_et
        w1 = np.float64(obs[k, o_w]) * s_w
        w2 = np.float64(obs[k, o_w + 1]) * s_w
        wd1 = np.float64(obs[k, o_wd]) * s_wd
        wd2 = np.float64(obs[k, o_wd + 1]) * s_wd
        if law == LAW_COMPUTED_TORQUE:
            u1, u2 = computed_torque(e1, e2, w1, w2, wd1, wd2, k_p, k_d, m11, m12, a4, b, f, eps_f)
        elif law == LAW_SLIDING_MODE:
            u1, u2 = sliding_mode(e1, e2, w1, w2, wd1, wd2, extra[0], extra[1], extra[2], m11, m12, a4, b, f,
                                  eps_f)
        elif law == LAW_PD_FF:
            u1, u2 = pd_ff(e1, e2, w1, w2, wd1, wd2, k_p, k_d)
        else:
            u1, u2 = pd(e1, e2, w1, w2, k_p, k_d)
        out[k, 0] = _clip(u1 / u_max, -1.0, 1.0)
        out[k, 1] = _clip(u2 / u_max, -1.0, 1.0)
    return out


#: the float parameters ``nav_p`` of :func:`policy_velocity`, in this order
NAV_P = ("delta", "leader_gain", "goal_gain", "goal_saturation", "goal_hold", "obstacle_range",
         "obstacle_gain", "obstacle_swirl", "radius", "s_leader", "s_goal", "s_obstacles")
#: its int parameters ``nav_i``: slice starts (-1: the layout has none) and ``k_obstacles``
NAV_I = ("leader", "goal", "obstacles", "obstacle_mask", "k_obstacles")


@jit
def _nav_obs(obs, k, nav_p, nav_i):
    """The navigational terms of one robot from its observation row ``k``, robot frame [m]
    (the same :func:`leader_term`, :func:`goal_term`, :func:`obstacle_term` as the kernel's)."""
    nx = ny = 0.0
    o = nav_i[0]
    if o >= 0 and obs[k, o + 2] > 0.5:
        lx = np.float64(obs[k, o]) * nav_p[9]
        ly = np.float64(obs[k, o + 1]) * nav_p[9]
        nx, ny = leader_term(lx, ly, nav_p[0], nav_p[1])
    gx = gy = 0.0
    o = nav_i[1]
    if o >= 0:
        dg = np.float64(obs[k, o + 2]) * nav_p[10]
        gx = np.float64(obs[k, o]) * dg
        gy = np.float64(obs[k, o + 1]) * dg
        tx, ty = goal_term(gx, gy, nav_p[2], nav_p[3], nav_p[4])
        nx += tx
        ny += ty
    o, m = nav_i[2], nav_i[3]
    if o >= 0:
        for q in range(nav_i[4]):
            if obs[k, m + q] > 0.5:
                sx = np.float64(obs[k, o + 2 * q]) * nav_p[11]
                sy = np.float64(obs[k, o + 2 * q + 1]) * nav_p[11]
                tx, ty = obstacle_term(sx, sy, nav_p[8], nav_p[5], nav_p[6], nav_p[7], gx, gy)
                nx += tx
                ny += ty
    return nx, ny


@jit
def policy_velocity(obs, o_ev, s_ev, o_psi, s_psi, o_cmd, k_dp, k_dd, lam, eps_p, eps_exit, v_max, b_max,
                    nav_p, nav_i):
    """The DPD of eqs. (5), (14), (16) on observations ``(M, D)``: normalised commands ``(M, 2)``.

    The error vector is observed in the robot frame, where the heading is 0; the
    scenario's navigational terms (the leader, goal and obstacle slices, :data:`NAV_P`
    and :data:`NAV_I`) are added to it as the kernel adds them. The zone's hysteresis
    reads "stopped" from the observed command in force being exactly zero, as the
    kernel's DPD does.
    """
    out = np.empty((obs.shape[0], 2), dtype=np.float32)
    nav = nav_i[0] >= 0 or nav_i[1] >= 0 or nav_i[2] >= 0
    for k in range(obs.shape[0]):
        ex = np.float64(obs[k, o_ev]) * s_ev
        ey = np.float64(obs[k, o_ev + 1]) * s_ev
        psi = np.float64(obs[k, o_psi]) * s_psi
        e = math.hypot(ex, ey)
        if nav:
            nx, ny = _nav_obs(obs, k, nav_p, nav_i)
            e, psi = polar(ex + nx, ey + ny, 0.0)
        stopped = obs[k, o_cmd] == 0.0 and obs[k, o_cmd + 1] == 0.0
        u_v, u_b, _ = dpd(e, psi, k_dp, k_dd, lam, eps_p, eps_exit, stopped)
        out[k, 0] = _clip(u_v / v_max, -1.0, 1.0)
        out[k, 1] = _clip(u_b / b_max, -1.0, 1.0)
    return out


def nav_arrays(task, layout) -> tuple[np.ndarray, np.ndarray]:
    """``(nav_p, nav_i)`` of :func:`policy_velocity` for a task and its observation layout."""
    sc, cfg = task.scenario, task.config

    def scale(name, entry):
        return float(np.asarray(layout.scales[name]).reshape(-1)[entry]) if name in layout.slices else 1.0

    nav_p = np.array([cfg.swarm.delta, sc.leader_gain, sc.goal_gain, sc.goal_saturation, sc.goal_hold,
                      sc.obstacle_range, sc.obstacle_gain, sc.obstacle_swirl, 0.5 * cfg.robot.diameter,
                      scale("leader", 0), scale("goal", 2), scale("obstacles", 0)])
    nav_i = np.array([layout.start("leader"), layout.start("goal"), layout.start("obstacles"),
                      layout.start("obstacle_mask"), sc.k_obstacles], dtype=np.int64)
    return nav_p, nav_i


# --------------------------------------------------------- array forms for Python callers
@jit
def _polar_many(ex, ey, beta):
    e = np.empty_like(ex)
    p = np.empty_like(ex)
    for k in range(ex.size):
        e[k], p[k] = polar(ex[k], ey[k], beta[k])
    return e, p


@jit
def _dpd_many(e, psi, k_dp, k_dd, lam, eps_p, eps_exit, zone):
    out = np.empty((e.size, 2))
    stop = np.empty(e.size, dtype=np.bool_)
    for k in range(e.size):
        out[k, 0], out[k, 1], stop[k] = dpd(e[k], psi[k], k_dp, k_dd, lam, eps_p, eps_exit, zone[k])
    return out, stop


@jit
def _shape_many(cmd, prev, v_max, accel_max, beta_acc_max, period, wheel_speed_max, r, l):
    out = np.empty_like(cmd)
    for k in range(cmd.shape[0]):
        out[k, 0], out[k, 1] = shape(cmd[k, 0], cmd[k, 1], prev[k, 0], prev[k, 1], v_max, accel_max,
                                     beta_acc_max, period, wheel_speed_max, r, l)
    return out


@jit
def _advance_many(q_d, q, cmd, r, l, period, e_t_max):
    qd = np.empty_like(q_d)
    wd = np.empty_like(q_d)
    for k in range(q_d.shape[0]):
        qd[k, 0], qd[k, 1], wd[k, 0], wd[k, 1] = advance(q_d[k, 0], q_d[k, 1], q[k, 0], q[k, 1],
                                                         cmd[k, 0], cmd[k, 1], r, l, period, e_t_max)
    return qd, wd


@jit
def _pd_many(e_t, q_dot, k_p, k_d):
    out = np.empty_like(e_t)
    for k in range(e_t.shape[0]):
        out[k, 0], out[k, 1] = pd(e_t[k, 0], e_t[k, 1], q_dot[k, 0], q_dot[k, 1], k_p, k_d)
    return out


@jit
def _lyapunov_many(e, psi):
    out = np.empty_like(e)
    for k in range(e.size):
        out[k] = lyapunov(e[k], psi[k])
    return out


@jit
def _lyapunov_pd_many(q_dot, e_t, coef, k_p):
    out = np.empty(q_dot.shape[0])
    for k in range(q_dot.shape[0]):
        out[k] = (energy(q_dot[k, 0], q_dot[k, 1], coef[k, C_M11], coef[k, C_M12])
                  + 0.5 * k_p * (e_t[k, 0] * e_t[k, 0] + e_t[k, 1] * e_t[k, 1]))
    return out


def _f(a) -> np.ndarray:
    return np.asarray(a, dtype=np.float64)


def _c(a, tail: int = 0) -> np.ndarray:
    """A contiguous float64 copy or view, flattened (to ``(-1, tail)`` if given)."""
    a = np.asarray(a, dtype=np.float64)
    return np.ascontiguousarray(a.reshape(-1, tail) if tail else a.reshape(-1))


def polar_error(e_vec: np.ndarray, beta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (5) over arrays: ``(e_δ, ψ)`` ``(...)`` from ``e_δ⃗`` ``(..., 2)`` and ``β`` ``(...)``."""
    e_vec = _f(e_vec)
    beta = np.broadcast_to(_f(beta), e_vec.shape[:-1])
    e, p = _polar_many(_c(e_vec[..., 0]), _c(e_vec[..., 1]), _c(beta))
    return e.reshape(e_vec.shape[:-1]), p.reshape(e_vec.shape[:-1])


def dpd_command(e_delta: np.ndarray, psi: np.ndarray, p: DPDParams, *, delta: float = 0.0,
                in_zone: np.ndarray | None = None) -> np.ndarray:
    """Eqs. (14), (16) with the proximity zone over arrays: ``(u_v, u_β)`` ``(..., 2)``.

    ``delta`` is the desired distance (for ``DPDParams.eps_p_per_delta``); ``in_zone``
    whether each robot was stopped in the zone the period before (default: none was).
    """
    e_delta, psi = np.broadcast_arrays(_f(e_delta), _f(psi))
    zone = np.zeros(e_delta.size, dtype=np.bool_) if in_zone is None else _c(
        np.broadcast_to(in_zone, e_delta.shape)).astype(np.bool_)
    eps = p.zone(delta)
    out, _ = _dpd_many(_c(e_delta), _c(psi), p.k_dp, p.k_dd, p.lam, eps, p.eps_p_exit * eps, zone)
    return out.reshape(e_delta.shape + (2,))


def shape_command(cmd: np.ndarray, cmd_prev: np.ndarray, p: DPDParams, r: float, l: float,
                  period: float) -> np.ndarray:
    """:func:`shape` over arrays ``(..., 2)``."""
    cmd = _f(cmd)
    prev = np.broadcast_to(_f(cmd_prev), cmd.shape)
    out = _shape_many(_c(cmd, 2), _c(prev, 2), p.v_max, p.accel_max, p.beta_acc_max, float(period),
                      p.wheel_speed_max, float(r), float(l))
    return out.reshape(cmd.shape)


def advance_desired(q_d, q, cmd, r: float, l: float, period: float, e_t_max: float):
    """:func:`advance` over arrays ``(..., 2)``: returns ``(q_d, q̇_d)``."""
    q_d = _f(q_d)
    qd, wd = _advance_many(_c(q_d, 2), _c(np.broadcast_to(q, q_d.shape), 2),
                           _c(np.broadcast_to(cmd, q_d.shape), 2), float(r), float(l),
                           float(period), float(e_t_max))
    return qd.reshape(q_d.shape), wd.reshape(q_d.shape)


def pd_torque(e_t: np.ndarray, q_dot: np.ndarray, p: PDParams) -> np.ndarray:
    """Eq. (27) over arrays ``(..., 2)`` [N·m]."""
    e_t = _f(e_t)
    q_dot = _f(np.broadcast_to(q_dot, e_t.shape))
    return _pd_many(_c(e_t, 2), _c(q_dot, 2), p.k_p, p.k_d).reshape(e_t.shape)


def beta_dot_max(p: DPDParams, r: float, l: float) -> float:
    """Largest ``|u_β|`` the wheel-speed limit allows (at ``u_v = 0``) [rad/s]."""
    return p.wheel_speed_max * r / l


def lyapunov_dpd(e_delta: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """Eq. (9) over arrays: ``V = ½ e_δ² + ½ ψ²``."""
    e_delta, psi = np.broadcast_arrays(_f(e_delta), _f(psi))
    return _lyapunov_many(_c(e_delta), _c(psi)).reshape(e_delta.shape)


def lyapunov_pd(q_dot: np.ndarray, e_t: np.ndarray, coef: Coefficients, k_p: float) -> np.ndarray:
    """Eq. (28): ``V = ½ q̇ᵀ[M+J]q̇ + ½ e_tᵀ k_P e_t`` per robot [J]."""
    from .dynamics import pack_coefficients

    q_dot = _f(q_dot)
    rows = pack_coefficients(coef, q_dot.shape[:-1]).reshape(q_dot[..., 0].size, -1)
    out = _lyapunov_pd_many(_c(q_dot, 2), _c(np.broadcast_to(e_t, q_dot.shape), 2),
                            rows, float(k_p))
    return out.reshape(q_dot.shape[:-1])
