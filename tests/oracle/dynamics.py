"""Robot dynamics and kinematics, batched over any leading shape ``(..., N)``.

The physical state of every robot is one row of a packed array ``s`` of shape
``(..., N, 7)``::

    s[..., X]  s[..., Y]  s[..., BETA]   position of A [m] and heading β [rad]
    s[..., Q]                             wheel angles q = (α1, α2) [rad]
    s[..., QDOT]                          wheel speeds q̇ = (α̇1, α̇2) [rad/s]

Wheel 1 is the right wheel, wheel 2 the left one. The wheel-space dynamics with the
servomotors is eq. (26) of the paper,

    [M + J] q̈ + [C(q̇) + B] q̇ + F(q̇) = u,

with ``C(q̇) = a4 (α̇1 − α̇2) [[0, 1], [−1, 0]]`` (skew, as §2.4 needs) and the smoothed
rolling resistance ``F(q̇) = f ⊙ tanh(q̇ / ε_F)``; the nonholonomic kinematics is

    v_A = r (α̇1 + α̇2) / 2,   β̇ = r (α̇1 − α̇2) / (2 l),   ẋ = v_A cos β,   ẏ = v_A sin β.

The wheel input ``u`` is held constant over a control period and integrated with
classical RK4 at the physics step ``dt``.
"""

from __future__ import annotations

import numpy as np

from swarm_env.params import Coefficients

X, Y, BETA = 0, 1, 2
Q = slice(3, 5)
QDOT = slice(5, 7)
POS = slice(0, 2)
STATE_DIM = 7

__all__ = [
    "X",
    "Y",
    "BETA",
    "Q",
    "QDOT",
    "POS",
    "STATE_DIM",
    "wheel_to_body",
    "body_to_wheel",
    "coriolis_matrix",
    "friction",
    "wheel_acceleration",
    "derivative",
    "rk4",
    "rk4_reference",
    "stiffness",
    "check_step",
    "clip_input",
    "kinetic_energy",
    "wrap_angle",
]


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Wrap angles to ``(−π, π]`` [rad]."""
    w = np.remainder(a + np.pi, 2.0 * np.pi) - np.pi
    return np.where(w == -np.pi, np.pi, w)


def wheel_to_body(q_dot: np.ndarray, r: float, l: float) -> tuple[np.ndarray, np.ndarray]:
    """Forward kinematics: wheel speeds ``(..., 2)`` to ``(v_A [m/s], β̇ [rad/s])``."""
    w1, w2 = q_dot[..., 0], q_dot[..., 1]
    return 0.5 * r * (w1 + w2), r * (w1 - w2) / (2.0 * l)


def body_to_wheel(u_v: np.ndarray, u_beta: np.ndarray, r: float, l: float) -> np.ndarray:
    """Eq. (21): desired wheel speeds ``(..., 2)`` [rad/s] from ``u_v`` [m/s], ``u_β`` [rad/s]."""
    a = np.asarray(u_v) / r
    b = np.asarray(u_beta) * (l / r)
    return np.stack([a + b, a - b], axis=-1)


def coriolis_matrix(q_dot: np.ndarray, a4: np.ndarray) -> np.ndarray:
    """``C(q̇) = a4 (α̇1 − α̇2) [[0, 1], [−1, 0]]``, shape ``(..., 2, 2)`` [kg·m²/s]."""
    c = np.asarray(a4) * (q_dot[..., 0] - q_dot[..., 1])
    out = np.zeros(q_dot.shape[:-1] + (2, 2))
    out[..., 0, 1] = c
    out[..., 1, 0] = -c
    return out


def friction(q_dot: np.ndarray, coef: Coefficients) -> np.ndarray:
    """Smoothed rolling resistance ``F(q̇) = f tanh(q̇/ε_F)`` [N·m]; ``F(0) = 0``."""
    return coef.f[..., None] * np.tanh(q_dot / coef.eps_f)


def wheel_acceleration(q_dot: np.ndarray, u: np.ndarray, coef: Coefficients) -> np.ndarray:
    """Solve eq. (26) for ``q̈`` [rad/s²] given ``q̇`` and ``u`` of shape ``(..., N, 2)``."""
    w1 = q_dot[..., 0]
    w2 = q_dot[..., 1]
    c = coef.a4 * (w1 - w2)
    # rhs = u − C(q̇) q̇ − B q̇ − F(q̇), with C q̇ = c (α̇2, −α̇1)
    rhs = u - coef.b[..., None] * q_dot - friction(q_dot, coef)
    rhs[..., 0] -= c * w2
    rhs[..., 1] += c * w1
    return coef.inv11[..., None] * rhs + coef.inv12[..., None] * rhs[..., ::-1]


def derivative(s: np.ndarray, u: np.ndarray, coef: Coefficients) -> np.ndarray:
    """Time derivative of the packed state ``s`` ``(..., N, 7)`` under the input ``u``."""
    q_dot = s[..., QDOT]
    v, beta_dot = wheel_to_body(q_dot, coef.r, coef.l)
    beta = s[..., BETA]
    ds = np.empty_like(s)
    ds[..., X] = v * np.cos(beta)
    ds[..., Y] = v * np.sin(beta)
    ds[..., BETA] = beta_dot
    ds[..., Q] = q_dot
    ds[..., QDOT] = wheel_acceleration(q_dot, u, coef)
    return ds


def rk4(s: np.ndarray, u: np.ndarray, coef: Coefficients, dt: float, n_steps: int) -> np.ndarray:
    """Advance ``s`` by ``n_steps`` classical RK4 steps of ``dt`` [s] with ``u`` held.

    This is RK4 on :func:`derivative`, arranged for speed: the wheel subsystem (26) does
    not depend on the pose, so its four stages are computed first on ``(..., N, 2)``
    arrays, and the pose and wheel angles are then integrated with the same stage
    values (the kinematics is linear in ``q̇`` given ``β``). The arithmetic is that of
    ``s + dt/6 (k1 + 2 k2 + 2 k3 + k4)`` with ``k_i = derivative(stage_i)``.
    """
    half = 0.5 * dt
    sixth = dt / 6.0
    kv = 0.5 * coef.r
    kb = coef.r / (2.0 * coef.l)
    for _ in range(n_steps):
        w1 = s[..., QDOT]
        a1 = wheel_acceleration(w1, u, coef)
        w2 = w1 + half * a1
        a2 = wheel_acceleration(w2, u, coef)
        w3 = w1 + half * a2
        a3 = wheel_acceleration(w3, u, coef)
        w4 = w1 + dt * a3
        a4 = wheel_acceleration(w4, u, coef)
        # body rates at the four stages: (v_A, β̇) = kinematics(q̇_i)
        ws = np.stack([w1, w2, w3, w4])  # (4, ..., N, 2)
        v = kv * (ws[..., 0] + ws[..., 1])
        bd = kb * (ws[..., 0] - ws[..., 1])
        beta = s[..., BETA]
        b2 = beta + half * bd[0]
        b3 = beta + half * bd[1]
        b4 = beta + dt * bd[2]
        betas = np.stack([beta, b2, b3, b4])
        weights = np.array([1.0, 2.0, 2.0, 1.0]).reshape((4,) + (1,) * beta.ndim)
        vw = v * weights
        out = np.empty_like(s)
        out[..., X] = s[..., X] + sixth * np.sum(vw * np.cos(betas), axis=0)
        out[..., Y] = s[..., Y] + sixth * np.sum(vw * np.sin(betas), axis=0)
        out[..., BETA] = beta + sixth * np.sum(bd * weights, axis=0)
        out[..., Q] = s[..., Q] + sixth * (w1 + 2.0 * (w2 + w3) + w4)
        out[..., QDOT] = w1 + sixth * (a1 + 2.0 * (a2 + a3) + a4)
        s = out
    return s


def rk4_reference(s: np.ndarray, u: np.ndarray, coef: Coefficients, dt: float, n_steps: int) -> np.ndarray:
    """Textbook RK4 on :func:`derivative` (the plain path that :func:`rk4` must equal)."""
    half = 0.5 * dt
    sixth = dt / 6.0
    for _ in range(n_steps):
        k1 = derivative(s, u, coef)
        k2 = derivative(s + half * k1, u, coef)
        k3 = derivative(s + half * k2, u, coef)
        k4 = derivative(s + dt * k3, u, coef)
        s = s + sixth * (k1 + 2.0 * (k2 + k3) + k4)
    return s


RK4_STEP_LIMIT = 2.0  # |h λ| allowed; RK4's real-axis stability limit is 2.785


def stiffness(coef: Coefficients) -> float:
    """Largest decay rate of the wheel dynamics, ``max λ([M+J]⁻¹ (B + F'(0)))`` [1/s].

    It bounds the physics step of explicit RK4: ``dt · stiffness ≤ RK4_STEP_LIMIT``.
    """
    slope = coef.b + coef.f / coef.eps_f
    return float(np.max(slope / (coef.m11 - np.abs(coef.m12))))


def check_step(coef: Coefficients, dt: float) -> None:
    """Raise ``ValueError`` if ``dt`` is too large for RK4 on these (possibly scaled) dynamics."""
    lam = stiffness(coef)
    if dt * lam > RK4_STEP_LIMIT:
        raise ValueError(
            f"SimParams.dt = {dt!r} is too large for these dynamics (stiffness {lam:.4g} 1/s): "
            f"allowed dt <= {RK4_STEP_LIMIT / lam:.4g} s for stable RK4"
        )


def clip_input(u: np.ndarray, coef: Coefficients) -> tuple[np.ndarray, np.ndarray]:
    """Saturate ``u`` at the voltage limit ``|V_k| ≤ V_max``, i.e. ``|u_k| ≤ u_max``.

    Returns the clipped input and a boolean array ``(..., N)`` of robots clipped.
    """
    u_max = coef.u_max[..., None]
    clipped = np.clip(u, -u_max, u_max)
    return clipped, np.any(clipped != u, axis=-1)


def kinetic_energy(q_dot: np.ndarray, coef: Coefficients) -> np.ndarray:
    """``½ q̇ᵀ [M+J] q̇`` per robot [J], the first term of the Lyapunov function (28)."""
    w1, w2 = q_dot[..., 0], q_dot[..., 1]
    return 0.5 * (coef.m11 * (w1 * w1 + w2 * w2) + 2.0 * coef.m12 * w1 * w2)
