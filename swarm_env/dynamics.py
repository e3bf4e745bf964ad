"""Robot dynamics and kinematics: eq. (26), eq. (21) and RK4, compiled.

Each equation is written once, as a scalar numba function that the kernel
(:mod:`swarm_env.kernel`) calls per robot; the array functions below (``wheel_to_body``,
``kinetic_energy``, ``integrate`` …) run the same compiled functions over numpy arrays
for Python callers, so a plot, a metric and the simulator use one implementation.

The state of every robot is one row of ``(..., N, STATE_DIM)`` float64::

    X, Y, BETA        position of A [m] and heading β [rad] (unwrapped)
    Q1, Q2            wheel angles q = (α1, α2) [rad]
    W1, W2            wheel speeds q̇ = (α̇1, α̇2) [rad/s]
    QD1, QD2          desired wheel angles q_d [rad]
    WD1, WD2          desired wheel speeds q̇_d of the command in force [rad/s]
    UV, UB            the shaped stage-1 command in force (u_v [m/s], u_β [rad/s])
    U, V, OM          velocity of A in the robot frame, forward and to the left [m/s], and
                      the yaw rate [rad/s]; while the wheels grip, U and OM follow from
                      the wheel speeds and V = 0 (the kinematics below)
    GRIP              1 while both wheels grip (eq. 26 holds), 0 while one slips
    ROLE              what the robot is (``ROLE_*``): a member of the swarm, the scripted
                      leader, stopped (failed: motors off, a body in the world), or
                      absent (not drawn this episode: neither sensed nor touched)
    RV, RB            the reference stage-1 command (the DPD's, unshaped) for the coming
                      period, kept for a residual policy (``TaskParams.residual``)

Wheel 1 is the right wheel, wheel 2 the left one. The wheel-space dynamics with the
servomotors is eq. (26) of the paper,

    [M + J] q̈ + [C(q̇) + B] q̇ + F(q̇) = u,

with ``C(q̇) = a4 (α̇1 − α̇2) [[0, 1], [−1, 0]]`` (skew, as §2.4 needs) and the smoothed
rolling resistance ``F(q̇) = f ⊙ tanh(q̇ / ε_F)``; the nonholonomic kinematics is

    v_A = r (α̇1 + α̇2) / 2,   β̇ = r (α̇1 − α̇2) / (2 l),   ẋ = v_A cos β,   ẏ = v_A sin β.

The wheel input ``u`` is held over a control period and integrated with classical RK4
at the physics step ``dt``. Per-robot coefficients (``(..., N, COEF_DIM)``, built by
:func:`pack_coefficients`) let robots differ (domain randomisation).
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import jit
from .params import Coefficients

# robot state columns
X, Y, BETA, Q1, Q2, W1, W2, QD1, QD2, WD1, WD2, UV, UB, U, V, OM, GRIP, ROLE, RV, RB = range(20)
STATE_DIM = 20
#: the robot's role (column ROLE)
ROLE_ACTIVE, ROLE_LEADER, ROLE_STOPPED, ROLE_ABSENT = 0.0, 1.0, 2.0, 3.0
POS = slice(0, 2)
Q = slice(3, 5)
QDOT = slice(5, 7)
Q_D = slice(7, 9)
QDOT_D = slice(9, 11)
CMD = slice(11, 13)
PHYS = slice(0, 7)  # the physical state (x, y, β, q, q̇)
BODY = slice(13, 16)  # the body velocity (U, V, OM)
# per-robot coefficient columns of eq. (26) and of the rigid body (docs/model.md §5)
(C_M11, C_M12, C_A4, C_B, C_F, C_UPV, C_INV11, C_INV12, C_MASS, C_MD, C_IC, C_IW, C_GRIP) = range(13)
COEF_DIM = 13

RK4_STEP_LIMIT = 2.0  # |h λ| allowed; RK4's real-axis stability limit is 2.785

__all__ = [
    "STATE_DIM", "COEF_DIM", "ROLE", "ROLE_ACTIVE", "ROLE_LEADER", "ROLE_STOPPED", "ROLE_ABSENT",
    "POS", "Q", "QDOT", "Q_D", "QDOT_D", "CMD", "PHYS", "BODY",
    "RK4_STEP_LIMIT",
    "wrap", "tanh", "cos_sin_shifted", "body_rates", "wheel_speeds", "coriolis", "wheel_acc", "wheel_drive",
    "wheel_acc_of", "rk4_step",
    "rk4_robot",
    "voltage_limit", "energy",
    "wrap_angle", "wheel_to_body", "body_to_wheel", "coriolis_matrix", "wheel_acceleration",
    "integrate", "kinetic_energy", "clip_input", "pack_coefficients", "stiffness", "check_step",
]


# ---------------------------------------------------------------- the equations (scalar)
@jit
def wrap(a):
    """Wrap an angle to ``(−π, π]`` [rad]."""
    w = (a + math.pi) % (2.0 * math.pi) - math.pi  # Python's (and numpy's) floored remainder
    return math.pi if w == -math.pi else w


@jit
def body_rates(w1, w2, r, l):
    """Forward kinematics: wheel speeds to ``(v_A [m/s], β̇ [rad/s])``."""
    return 0.5 * r * (w1 + w2), r / (2.0 * l) * (w1 - w2)


@jit
def wheel_speeds(u_v, u_beta, r, l):
    """Eq. (21): desired wheel speeds ``(α̇1d, α̇2d)`` [rad/s] from ``u_v`` [m/s], ``u_β`` [rad/s]."""
    a = u_v / r
    b = u_beta * (l / r)
    return a + b, a - b


@jit
def tanh(x):
    """``tanh x`` from ``expm1`` (accurate to a few ulp for every ``x``; about 3× faster than
    libm's ``tanh``, which is the largest cost of eq. (26) on the hot path)."""
    e = math.expm1(-2.0 * abs(x))
    t = -e / (2.0 + e)
    return t if x >= 0.0 else -t


@jit
def cos_sin_shifted(c, s, delta):
    """``(cos(β + δ), sin(β + δ))`` from ``c = cos β``, ``s = sin β`` by the addition formulas,
    with ``cos δ``, ``sin δ`` from their Taylor series for ``|δ| ≤ 0.1`` (error below 1e-17;
    an RK4 stage turns the heading by ``dt · β̇``, a few hundredths of a radian) and from
    libm beyond."""
    if abs(delta) <= 0.1:
        d2 = delta * delta
        cd = 1.0 - d2 / 2.0 * (1.0 - d2 / 12.0 * (1.0 - d2 / 30.0 * (1.0 - d2 / 56.0 * (1.0 - d2 / 90.0))))
        sd = delta * (1.0 - d2 / 6.0 * (1.0 - d2 / 20.0 * (1.0 - d2 / 42.0 * (1.0 - d2 / 72.0))))
    else:
        cd, sd = math.cos(delta), math.sin(delta)
    return c * cd - s * sd, s * cd + c * sd


@jit
def coriolis(w1, w2, a4):
    """The scalar ``c`` of ``C(q̇) = c [[0, 1], [−1, 0]]``, ``c = a4 (α̇1 − α̇2)`` [kg·m²/s]."""
    return a4 * (w1 - w2)


@jit
def wheel_acc(w1, w2, u1, u2, a4, b, f, i11, i12, eps_f):
    """Eq. (26) solved for ``q̈`` [rad/s²] (one robot's coefficients, see ``C_*``).

    ``rhs = u − C(q̇) q̇ − B q̇ − F(q̇)`` with ``C q̇ = c (α̇2, −α̇1)``, then ``[M+J]⁻¹ rhs``
    with ``[M+J]⁻¹ = [[i11, i12], [i12, i11]]``.
    """
    d1, d2 = wheel_drive(w1, w2, u1, u2, b, f, eps_f)
    return wheel_acc_of(d1, d2, w1, w2, a4, i11, i12)


@jit
def wheel_drive(w1, w2, u1, u2, b, f, eps_f):
    """The torques that drive each wheel besides inertia and Coriolis, ``u − B q̇ − F(q̇)`` [N·m]."""
    return u1 - b * w1 - f * tanh(w1 / eps_f), u2 - b * w2 - f * tanh(w2 / eps_f)


@jit
def wheel_acc_of(d1, d2, w1, w2, a4, i11, i12):
    """Eq. (26) for ``q̈`` from the drive torques of :func:`wheel_drive`:
    ``[M+J]⁻¹ (d − C(q̇) q̇)`` with ``C q̇ = c (α̇2, −α̇1)``."""
    c = coriolis(w1, w2, a4)
    rhs1 = d1 - c * w2
    rhs2 = d2 + c * w1
    return i11 * rhs1 + i12 * rhs2, i11 * rhs2 + i12 * rhs1


@jit
def rk4_step(x, y, beta, cb, sb, q1, q2, w1, w2, a11, a12, u1, u2, a4, b, f, i11, i12, r, l, eps_f, dt):
    """One classical RK4 step of eq. (26) and the kinematics with ``u`` held.

    ``(a11, a12) = wheel_acc(w1, w2, …)`` is the first stage, passed in because the
    traction check (:func:`swarm_env.contact.grip_forces`) needs it too; ``cb, sb`` are
    ``cos β, sin β``. Arranged by stages: the wheel subsystem (26) does not depend on the
    pose, so its four stages come first, and the pose and wheel angles are integrated with
    the same stage values (the kinematics is linear in ``q̇`` given ``β``). The arithmetic
    is that of ``s + dt/6 (k1 + 2k2 + 2k3 + k4)``. Returns ``(x, y, β, cos β, sin β, α1, α2,
    α̇1, α̇2)``.
    """
    half = 0.5 * dt
    sixth = dt / 6.0
    w11, w12 = w1, w2
    w21, w22 = w11 + half * a11, w12 + half * a12
    a21, a22 = wheel_acc(w21, w22, u1, u2, a4, b, f, i11, i12, eps_f)
    w31, w32 = w11 + half * a21, w12 + half * a22
    a31, a32 = wheel_acc(w31, w32, u1, u2, a4, b, f, i11, i12, eps_f)
    w41, w42 = w11 + dt * a31, w12 + dt * a32
    a41, a42 = wheel_acc(w41, w42, u1, u2, a4, b, f, i11, i12, eps_f)
    v1, d1 = body_rates(w11, w12, r, l)  # the kinematics at the four stages
    v2, d2 = body_rates(w21, w22, r, l)
    v3, d3 = body_rates(w31, w32, r, l)
    v4, d4 = body_rates(w41, w42, r, l)
    # the stage headings β, β + h/2·d1, β + h/2·d2, β + h·d3 (cosines by addition)
    c2, s2 = cos_sin_shifted(cb, sb, half * d1)
    c3, s3 = cos_sin_shifted(cb, sb, half * d2)
    c4, s4 = cos_sin_shifted(cb, sb, dt * d3)
    vw1, vw2, vw3, vw4 = v1 * 1.0, v2 * 2.0, v3 * 2.0, v4 * 1.0
    x = x + sixth * (vw1 * cb + vw2 * c2 + vw3 * c3 + vw4 * c4)
    y = y + sixth * (vw1 * sb + vw2 * s2 + vw3 * s3 + vw4 * s4)
    turn = sixth * (d1 * 1.0 + d2 * 2.0 + d3 * 2.0 + d4 * 1.0)
    beta = beta + turn
    cb, sb = cos_sin_shifted(cb, sb, turn)
    q1 = q1 + sixth * (w11 + 2.0 * (w21 + w31) + w41)
    q2 = q2 + sixth * (w12 + 2.0 * (w22 + w32) + w42)
    w1 = w11 + sixth * (a11 + 2.0 * (a21 + a31) + a41)
    w2 = w12 + sixth * (a12 + 2.0 * (a22 + a32) + a42)
    return x, y, beta, cb, sb, q1, q2, w1, w2


@jit
def rk4_robot(x, y, beta, q1, q2, w1, w2, u1, u2, a4, b, f, i11, i12, r, l, eps_f, dt, n_steps):
    """Advance one robot's physical state ``(x, y, β, α1, α2, α̇1, α̇2)`` by ``n_steps`` RK4
    steps of :func:`rk4_step` (perfect grip, no contact). Returns the new 7-tuple."""
    cb, sb = math.cos(beta), math.sin(beta)
    for _ in range(n_steps):
        a11, a12 = wheel_acc(w1, w2, u1, u2, a4, b, f, i11, i12, eps_f)
        x, y, beta, cb, sb, q1, q2, w1, w2 = rk4_step(x, y, beta, cb, sb, q1, q2, w1, w2, a11, a12, u1, u2,
                                                      a4, b, f, i11, i12, r, l, eps_f, dt)
    return x, y, beta, q1, q2, w1, w2


@jit
def voltage_limit(u1, u2, u_max):
    """The voltage limit ``|V_k| ≤ V_max`` as ``|u_k| ≤ u_max``: ``(u1, u2, clipped)``."""
    v1 = min(max(u1, -u_max), u_max)
    v2 = min(max(u2, -u_max), u_max)
    return v1, v2, v1 != u1 or v2 != u2


@jit
def _clip_many(u, u_max):
    out = np.empty_like(u)
    hit = np.empty(u.shape[0], dtype=np.bool_)
    for k in range(u.shape[0]):
        out[k, 0], out[k, 1], hit[k] = voltage_limit(u[k, 0], u[k, 1], u_max[k])
    return out, hit


@jit
def energy(w1, w2, m11, m12):
    """``½ q̇ᵀ [M+J] q̇`` of one robot [J], the first term of the Lyapunov function (28)."""
    return 0.5 * (m11 * (w1 * w1 + w2 * w2) + 2.0 * m12 * w1 * w2)


# --------------------------------------------------------- array forms for Python callers
@jit
def _wrap_many(a):
    out = np.empty_like(a)
    for k in range(a.size):
        out[k] = wrap(a[k])
    return out


@jit
def _pairs_many(fn_id, a, b, p1, p2):
    out1 = np.empty_like(a)
    out2 = np.empty_like(a)
    for k in range(a.size):
        if fn_id == 0:
            out1[k], out2[k] = body_rates(a[k], b[k], p1, p2)
        else:
            out1[k], out2[k] = wheel_speeds(a[k], b[k], p1, p2)
    return out1, out2


@jit
def _acc_many(q_dot, u, coef, eps_f):
    out = np.empty_like(q_dot)
    for k in range(q_dot.shape[0]):
        c = coef[k]
        out[k, 0], out[k, 1] = wheel_acc(q_dot[k, 0], q_dot[k, 1], u[k, 0], u[k, 1], c[C_A4], c[C_B], c[C_F],
                                         c[C_INV11], c[C_INV12], eps_f)
    return out


@jit
def _integrate_many(s, u, coef, r, l, eps_f, dt, n_steps):
    for k in range(s.shape[0]):
        s[k, 0], s[k, 1], s[k, 2], s[k, 3], s[k, 4], s[k, 5], s[k, 6] = rk4_robot(
            s[k, 0], s[k, 1], s[k, 2], s[k, 3], s[k, 4], s[k, 5], s[k, 6], u[k, 0], u[k, 1], coef[k, C_A4],
            coef[k, C_B], coef[k, C_F], coef[k, C_INV11], coef[k, C_INV12], r, l, eps_f, dt, n_steps)


@jit
def _energy_many(q_dot, coef):
    out = np.empty(q_dot.shape[0])
    for k in range(q_dot.shape[0]):
        out[k] = energy(q_dot[k, 0], q_dot[k, 1], coef[k, C_M11], coef[k, C_M12])
    return out


def _flat(a: np.ndarray, tail: int) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(a, dtype=np.float64).reshape(-1, tail))


def wrap_angle(a) -> np.ndarray:
    """Wrap angles to ``(−π, π]`` [rad], any shape."""
    a = np.asarray(a, dtype=np.float64)
    return _wrap_many(np.ascontiguousarray(a).reshape(-1)).reshape(a.shape)


def wheel_to_body(q_dot: np.ndarray, r: float, l: float) -> tuple[np.ndarray, np.ndarray]:
    """Forward kinematics: wheel speeds ``(..., 2)`` to ``(v_A [m/s], β̇ [rad/s])``, each ``(...)``."""
    q_dot = np.asarray(q_dot, dtype=np.float64)
    f = _flat(q_dot, 2)
    v, bd = _pairs_many(0, np.ascontiguousarray(f[:, 0]), np.ascontiguousarray(f[:, 1]), float(r), float(l))
    return v.reshape(q_dot.shape[:-1]), bd.reshape(q_dot.shape[:-1])


def body_to_wheel(u_v, u_beta, r: float, l: float) -> np.ndarray:
    """Eq. (21): desired wheel speeds ``(..., 2)`` [rad/s] from ``u_v`` [m/s], ``u_β`` [rad/s]."""
    u_v, u_beta = np.broadcast_arrays(np.asarray(u_v, np.float64), np.asarray(u_beta, np.float64))
    a, b = _pairs_many(1, np.ascontiguousarray(u_v).reshape(-1), np.ascontiguousarray(u_beta).reshape(-1),
                       float(r), float(l))
    return np.stack([a, b], axis=-1).reshape(u_v.shape + (2,))


def coriolis_matrix(q_dot: np.ndarray, a4) -> np.ndarray:
    """``C(q̇) = a4 (α̇1 − α̇2) [[0, 1], [−1, 0]]``, shape ``(..., 2, 2)`` [kg·m²/s]."""
    q_dot = np.asarray(q_dot, dtype=np.float64)
    c = np.vectorize(coriolis, otypes=[float])(q_dot[..., 0], q_dot[..., 1], a4)
    out = np.zeros(q_dot.shape[:-1] + (2, 2))
    out[..., 0, 1] = c
    out[..., 1, 0] = -c
    return out


def pack_coefficients(coef: Coefficients, shape: tuple[int, ...]) -> np.ndarray:
    """The per-robot coefficient rows ``(*shape, COEF_DIM)`` that the kernel reads."""
    out = np.empty(tuple(shape) + (COEF_DIM,))
    i_c = coef.I_A - coef.md**2 / coef.mass  # yaw inertia about the centre of mass C
    for col, value in ((C_M11, coef.m11), (C_M12, coef.m12), (C_A4, coef.a4), (C_B, coef.b),
                       (C_F, coef.f), (C_UPV, coef.u_per_volt), (C_INV11, coef.inv11),
                       (C_INV12, coef.inv12), (C_MASS, coef.mass), (C_MD, coef.md), (C_IC, i_c),
                       (C_IW, coef.i_wheel), (C_GRIP, coef.grip)):
        out[..., col] = np.broadcast_to(value, shape)
    return out


def _coef_rows(coef: Coefficients, shape: tuple[int, ...]) -> np.ndarray:
    return pack_coefficients(coef, shape).reshape(-1, COEF_DIM)


def wheel_acceleration(q_dot: np.ndarray, u: np.ndarray, coef: Coefficients) -> np.ndarray:
    """Eq. (26) solved for ``q̈`` [rad/s²] given ``q̇`` and ``u`` of shape ``(..., N, 2)``."""
    q_dot = np.asarray(q_dot, dtype=np.float64)
    u = np.broadcast_to(np.asarray(u, dtype=np.float64), q_dot.shape)
    rows = _coef_rows(coef, q_dot.shape[:-1])
    return _acc_many(_flat(q_dot, 2), _flat(u, 2), rows, float(coef.eps_f)).reshape(q_dot.shape)


def integrate(s: np.ndarray, u: np.ndarray, coef: Coefficients, dt: float, n_steps: int) -> np.ndarray:
    """``n_steps`` RK4 steps of ``dt`` [s] of eq. (26) and the kinematics with ``u`` held.

    ``s`` is a physical state ``(..., N, 7)`` (or a full robot state, of which columns
    0-6 advance); ``u`` ``(..., N, 2)`` [N·m]. Returns a new array.
    """
    s = np.array(s, dtype=np.float64)
    u = np.broadcast_to(np.asarray(u, dtype=np.float64), s.shape[:-1] + (2,))
    flat = np.ascontiguousarray(s.reshape(-1, s.shape[-1]))
    _integrate_many(flat, _flat(u, 2), _coef_rows(coef, s.shape[:-1]), float(coef.r), float(coef.l),
                    float(coef.eps_f), float(dt), int(n_steps))
    return flat.reshape(s.shape)


def kinetic_energy(q_dot: np.ndarray, coef: Coefficients) -> np.ndarray:
    """``½ q̇ᵀ [M+J] q̇`` per robot [J], the first term of the Lyapunov function (28)."""
    q_dot = np.asarray(q_dot, dtype=np.float64)
    return _energy_many(_flat(q_dot, 2), _coef_rows(coef, q_dot.shape[:-1])).reshape(q_dot.shape[:-1])


def clip_input(u: np.ndarray, coef: Coefficients) -> tuple[np.ndarray, np.ndarray]:
    """Saturate ``u`` at the voltage limit ``|V_k| ≤ V_max``, i.e. ``|u_k| ≤ u_max``.

    Returns the clipped input and a boolean array ``(..., N)`` of robots clipped; the kernel
    applies the same :func:`voltage_limit` per robot.
    """
    u = np.asarray(u, dtype=np.float64)
    u_max = np.ascontiguousarray(np.broadcast_to(coef.u_max, u.shape[:-1]), dtype=np.float64).reshape(-1)
    out, hit = _clip_many(_flat(u, 2), u_max)
    return out.reshape(u.shape), hit.reshape(u.shape[:-1])


def stiffness(coef: Coefficients) -> float:
    """Largest decay rate of the wheel dynamics, ``max λ([M+J]⁻¹ (B + F'(0)))`` [1/s].

    It bounds the physics step of explicit RK4: ``dt · stiffness ≤ RK4_STEP_LIMIT``.
    """
    slope = coef.b + coef.f / coef.eps_f
    return float(np.max(slope / (coef.m11 - np.abs(coef.m12))))


def check_step(coef: Coefficients, dt: float, where: str = "") -> None:
    """Raise ``ValueError`` if ``dt`` is too large for RK4 on these (possibly scaled) dynamics.

    ``where`` names the robot, e.g. the worst corner of a randomisation range.
    """
    lam = stiffness(coef)
    if dt * lam > RK4_STEP_LIMIT:
        at = f" at {where}" if where else ""
        raise ValueError(
            f"SimParams.dt = {dt!r} is too large for these dynamics{at} (stiffness {lam:.4g} 1/s): "
            f"allowed dt <= {RK4_STEP_LIMIT / lam:.4g} s for stable RK4"
        )
