"""The per-robot reward terms of the two action levels (``docs/env.md``), compiled.

``"torque"`` (the policy replaces the PD): from the wheel state at the end of the period
and the desired values in force during it,

    r = −w_speed (|q̇_d − q̇| / speed_scale)² − w_angle (|e_t| / angle_scale)² − w_effort |a|²
        − w_slip · slip,

where ``slip`` is the share of the robot's wheel-substeps in the period whose wheel slipped
(``docs/model.md`` §5; ``w_slip`` is 0 by default, the paper's tracking task).

``"velocity"`` (the policy replaces the DPD):

    r = −w_formation (e_δ / SR)^p − w_collision · contacts − w_isolated · [no neighbour
    sensed] − w_action |a|²,

with ``p = formation_power`` (2 by default; 1 keeps the pull on ``e_δ`` as it nears zero).

The kernel calls these functions once per robot; the weights live in
:class:`swarm_env.config.RewardParams`.
"""

from __future__ import annotations

from ._jit import jit

__all__ = ["TERMS", "torque_terms", "velocity_terms"]

#: Names of the reward terms per action level, in the order of the kernel's columns.
TERMS = {
    "torque": ("speed", "angle", "effort", "slip"),
    "velocity": ("formation", "collision", "isolated", "action"),
}


@jit
def torque_terms(se1, se2, ae1, ae2, a_sq, w_speed, speed_scale, w_angle, angle_scale, w_effort, slip,
                 w_slip):
    """Speed, angle, effort and slip terms of the torque level."""
    x1, x2 = se1 / speed_scale, se2 / speed_scale
    y1, y2 = ae1 / angle_scale, ae2 / angle_scale
    return -w_speed * (x1 * x1 + x2 * x2), -w_angle * (y1 * y1 + y2 * y2), -w_effort * a_sq, -w_slip * slip


@jit
def velocity_terms(e_delta, contacts, sensed, a_sq, sr, w_formation, w_collision, w_isolated, w_action,
                   power):
    """Formation, collision, isolation and action terms of the velocity level."""
    z = e_delta / sr
    form = z * z if power == 2.0 else z**power
    return (-w_formation * form, -w_collision * contacts, -w_isolated * (1.0 if sensed == 0.0 else 0.0),
            -w_action * a_sq)
