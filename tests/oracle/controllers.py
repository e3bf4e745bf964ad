"""The paper's two-stage controller as pure functions of arrays.

Stage 1, DPD (section 2.2): from the distance-error vector to desired velocities,

    e_δ = |e_δ⃗|,   ψ = atan2(e_δy, e_δx) − β                         (5)
    u_v = k_DP e_δ cos ψ / (1 + k_DD cos² ψ)                          (14)
    u_β = k_DP cos ψ sin ψ / (1 + k_DD cos² ψ) + λ ψ                   (16)

followed by the practical parts named in the paper's summary: a proximity zone
(``e_δ < ε_p`` commands a stop), saturation ``|u_v| ≤ v_max``, a smooth ramp (the rate
of change of the commanded ``u_v`` is limited) and a wheel-speed limit that bounds
``u_β``. The command shaping (saturation, ramp, wheel-speed limit) is applied to every
stage-1 command, the paper's or a learned policy's, by :func:`shape_command`.

Stage 2, PD tracking (sections 2.3-2.4): ``u = k_P e_t − k_D q̇`` (27) with
``e_t = q_d − q`` and ``q_d`` integrated from the desired wheel speeds of eq. (21).
"""

from __future__ import annotations

import numpy as np

from swarm_env.params import Coefficients, DPDParams, PDParams

from .dynamics import body_to_wheel, kinetic_energy, wrap_angle

__all__ = [
    "polar_error",
    "dpd_command",
    "shape_command",
    "beta_dot_max",
    "pd_torque",
    "advance_desired",
    "lyapunov_dpd",
    "lyapunov_pd",
]


def polar_error(e_vec: np.ndarray, beta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (5): ``(e_δ [m], ψ [rad])`` from the world-frame error vector ``(..., 2)``.

    ``ψ`` is wrapped to ``(−π, π]``; where ``e_δ = 0`` it is 0 (no direction).
    """
    e_delta = np.hypot(e_vec[..., 0], e_vec[..., 1])
    psi = wrap_angle(np.arctan2(e_vec[..., 1], e_vec[..., 0]) - beta)
    return e_delta, np.where(e_delta > 0, psi, 0.0)


def dpd_command(e_delta: np.ndarray, psi: np.ndarray, p: DPDParams) -> np.ndarray:
    """Eqs. (14) and (16) with the proximity zone: ``(u_v [m/s], u_β [rad/s])`` ``(..., 2)``.

    Not yet saturated: :func:`shape_command` does that for every stage-1 command.
    """
    c, s = np.cos(psi), np.sin(psi)
    den = 1.0 + p.k_dd * c * c
    u_v = p.k_dp * e_delta * c / den
    u_beta = p.k_dp * c * s / den + p.lam * psi
    stop = e_delta < p.eps_p
    return np.stack([np.where(stop, 0.0, u_v), np.where(stop, 0.0, u_beta)], axis=-1)


def beta_dot_max(p: DPDParams, r: float, l: float) -> float:
    """Largest ``|u_β|`` the wheel-speed limit allows (at ``u_v = 0``) [rad/s]."""
    return p.wheel_speed_max * r / l


def shape_command(
    cmd: np.ndarray, cmd_prev: np.ndarray, p: DPDParams, r: float, l: float, period: float
) -> np.ndarray:
    """Saturate, ramp and wheel-limit a stage-1 command ``(u_v, u_β)`` ``(..., 2)``.

    1. ``|u_v| ≤ v_max``;
    2. ramp: ``|u_v − u_v,prev| ≤ accel_max · period``;
    3. wheel-speed limit: ``|u_v|/r + |u_β| l/r ≤ wheel_speed_max``, enforced by bounding
       ``u_β`` (the linear command keeps priority). ``wheel_speed_max · r ≥ v_max`` is not
       required: if ``u_v`` alone exceeds the wheel limit it is reduced too.
    """
    u_v = np.clip(cmd[..., 0], -p.v_max, p.v_max)
    step = p.accel_max * period
    u_v = np.clip(u_v, cmd_prev[..., 0] - step, cmd_prev[..., 0] + step)
    rim = p.wheel_speed_max * r
    u_v = np.clip(u_v, -rim, rim)
    b_max = (rim - np.abs(u_v)) / l
    u_beta = np.clip(cmd[..., 1], -b_max, b_max)
    return np.stack([u_v, u_beta], axis=-1)


def advance_desired(
    q_d: np.ndarray, q: np.ndarray, cmd: np.ndarray, r: float, l: float, period: float,
    e_t_max: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Integrate the desired wheel angles over one control period.

    ``q̇_d`` from eq. (21) of the shaped command, ``q_d ← q_d + period · q̇_d``, and the
    anti-windup bound ``|q_d − q| ≤ e_t_max``. Returns ``(q_d, q̇_d)``, both ``(..., 2)``.
    """
    q_dot_d = body_to_wheel(cmd[..., 0], cmd[..., 1], r, l)
    q_d = q_d + period * q_dot_d
    q_d = q + np.clip(q_d - q, -e_t_max, e_t_max)
    return q_d, q_dot_d


def pd_torque(e_t: np.ndarray, q_dot: np.ndarray, p: PDParams) -> np.ndarray:
    """Eq. (27): ``u = k_P e_t − k_D q̇`` [N·m], ``(..., 2)``."""
    return p.k_p * e_t - p.k_d * q_dot


def lyapunov_dpd(e_delta: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """Eq. (9): ``V = ½ e_δ² + ½ ψ²``."""
    return 0.5 * e_delta**2 + 0.5 * psi**2


def lyapunov_pd(q_dot: np.ndarray, e_t: np.ndarray, coef: Coefficients, k_p: float) -> np.ndarray:
    """Eq. (28): ``V = ½ q̇ᵀ[M+J]q̇ + ½ e_tᵀ k_P e_t`` per robot [J]."""
    return kinetic_energy(q_dot, coef) + 0.5 * k_p * np.sum(e_t * e_t, axis=-1)
