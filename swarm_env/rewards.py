"""The per-robot reward terms of the two action levels (``docs/env.md``), compiled.

``"torque"`` (the policy replaces the PD): from the wheel state at the end of the period
and the desired values in force during it,

    r = −w_speed (|q̇_d − q̇| / speed_scale)² − w_angle (|e_t| / angle_scale)² − w_effort |a|²
        − w_slip · slip,

where ``slip`` is the share of the robot's wheel-substeps in the period whose wheel slipped
(``docs/model.md`` §5; ``w_slip`` is 0 by default, the paper's tracking task).

``"velocity"`` (the policy replaces the DPD):

    r = −w_formation (e_δ / SR)^p − w_edges · bad_edges − w_collision · contacts
        − w_isolated · [no neighbour sensed] − w_action |a|² + navigation,

with ``p = formation_power`` (2 by default; 1 keeps the pull on ``e_δ`` as it nears zero);
``bad_edges``, the share of the robot's true edges (robots within ``SR``) whose length is
off ``δ`` by 10 % or more (``swarm_env.metrics.EDGE_BAND``: the robot's part of the tables'
"edges within 10 %"; 0 without an edge), joins the formation column (``w_edges`` 0 by
default); and the scenario's navigation term (0 in the paper's scenarios):

* "leader": ``−w_leader min(d_L / (δ √N), 4)``, the robot's distance to the leader in
  units of the lattice's radius (N: the robots in this episode);
* "obstacles": ``w_goal · clip((d_g,prev − d_g) / (v_max T), −1, 1) − w_obstacle ·
  [touching an obstacle]``, the progress toward the goal over the period ``T`` as a share
  of the fastest possible (a potential-based shaping: its sum is the distance gained).

The kernel calls these functions once per robot; the weights live in
:class:`swarm_env.config.RewardParams`.
"""

from __future__ import annotations

from ._jit import jit

__all__ = ["TERMS", "torque_terms", "velocity_terms", "leader_reward", "goal_reward"]

#: Names of the reward terms per action level, in the order of the kernel's columns.
TERMS = {
    "torque": ("speed", "angle", "effort", "slip"),
    "velocity": ("formation", "collision", "isolated", "action", "navigation"),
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
                   power, edges, edges_ok, w_edges):
    """Formation, collision, isolation and action terms of the velocity level; ``edges`` and
    ``edges_ok`` count the robot's true edges and those within the band (the formation
    column holds both the ``e_δ`` and the bad-edge terms)."""
    z = e_delta / sr
    form = z * z if power == 2.0 else z**power
    bad = (edges - edges_ok) / edges if edges > 0.0 else 0.0
    return (-w_formation * form - w_edges * bad, -w_collision * contacts,
            -w_isolated * (1.0 if sensed == 0.0 else 0.0), -w_action * a_sq)


@jit
def leader_reward(d_leader, delta, n, w_leader):
    """The "leader" navigation term: ``−w_leader min(d_L / (δ √N), 4)``."""
    return -w_leader * min(d_leader / (delta * n**0.5), 4.0)


@jit
def goal_reward(d_prev, d_now, v_max, period, touching, w_goal, w_obstacle):
    """The "obstacles" navigation term: progress toward the goal as a share of the fastest
    possible, clipped to ``[−1, 1]``, less ``w_obstacle`` while touching an obstacle."""
    p = (d_prev - d_now) / (v_max * period)
    p = min(max(p, -1.0), 1.0)
    return w_goal * p - (w_obstacle if touching else 0.0)
