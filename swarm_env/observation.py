"""The named layout of one robot's observation vector, shared by encoder and decoders.

The kernel (:mod:`swarm_env.kernel`) writes observations in this layout, reading the
slice starts and per-entry scales from :class:`ObsLayout`; the reference policy, the
plots and the tests decode them through the same object.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["ObsLayout"]


class ObsLayout:
    """The named layout of one robot's observation vector (float32, normalised).

    ========================  ====  ==================================================
    slice                     size  content (robot frame; divided by ``scale``)
    ========================  ====  ==================================================
    ``e_t``                   2     tracking error ``q_d − q`` / ``e_t_max`` [rad]
    ``q_dot``                 2     wheel speeds ``q̇`` / no-load speed [rad/s]
    ``q_dot_d``               2     desired wheel speeds ``q̇_d`` / wheel-speed limit
    ``cmd``                   2     shaped command ``(u_v / v_max, u_β / β̇_max)``
    ``e_vec``                 2     error vector ``e_δ⃗`` in the robot frame / ``SR`` [m]
    ``psi``                   1     heading error ``ψ / π`` of eq. (5)
    ``neighbours``            2K    K nearest sensed neighbours, robot frame / ``SR``
    ``neighbour_mask``        K     1 where a neighbour slot is filled
    ``leader``                3     "leader" only: the leader's position, robot frame / SR
                                    (its range and bearing), then 1 if it is sensed
                                    (within SR), else all three 0
    ``goal``                  3     "obstacles" only: the goal's bearing ``(cos γ_g,
                                    sin γ_g)`` in the robot frame, then its distance /
                                    ``2 goal_distance`` (at most 1)
    ``obstacles``             2K_o  K_o nearest obstacle surface points (discs, walls)
                                    within ``obstacle_range`` of the robot's edge, robot
                                    frame / (``obstacle_range`` + radius)
    ``obstacle_mask``         K_o   1 where an obstacle slot is filled
    ========================  ====  ==================================================

    The last four slices exist only in the scenarios that use them, so the paper's
    scenarios keep their layout. Every entry lies in ``[low, high]`` (finite; values
    beyond are clipped).

    Args:
        task: a :class:`~swarm_env.config.TaskParams`.
    """

    NAMES = ("e_t", "q_dot", "q_dot_d", "cmd", "e_vec", "psi", "neighbours", "neighbour_mask", "leader",
             "goal", "obstacles", "obstacle_mask")

    def __init__(self, task: Any):
        cfg = task.config
        k = task.k_nearest
        self.k = k
        e_max = max(1.0, cfg.n - 1)
        spec = [
            ("e_t", 2, cfg.pd.e_t_max, 1.0),
            ("q_dot", 2, cfg.robot.wheel_speed_no_load, 2.0),
            ("q_dot_d", 2, cfg.dpd.wheel_speed_max, 1.0),
            ("cmd", 2, np.array([cfg.dpd.v_max, cfg.beta_dot_max]), 1.0),
            ("e_vec", 2, cfg.swarm.sr, e_max),
            ("psi", 1, math.pi, 1.0),
            ("neighbours", 2 * k, cfg.swarm.sr, 1.0),
            ("neighbour_mask", k, 1.0, 1.0),
        ]
        sc = task.scenario
        if sc.has_leader:
            spec.append(("leader", 3, np.array([cfg.swarm.sr, cfg.swarm.sr, 1.0]), 1.0))
        if sc.has_goal:
            spec.append(("goal", 3, np.array([1.0, 1.0, 2.0 * sc.goal_distance]), 1.0))
        if sc.k_obstacles > 0:
            reach = sc.obstacle_range + 0.5 * cfg.robot.diameter
            spec.append(("obstacles", 2 * sc.k_obstacles, reach, 1.0))
            spec.append(("obstacle_mask", sc.k_obstacles, 1.0, 1.0))
        self.slices: dict[str, slice] = {}
        self.scales: dict[str, Any] = {}
        lo, hi, sc, start = [], [], [], 0
        for name, size, scale, bound in spec:
            self.slices[name] = slice(start, start + size)
            self.scales[name] = scale
            lo.append(np.full(size, 0.0 if name.endswith("_mask") else -bound))
            hi.append(np.full(size, bound))
            sc.append(np.broadcast_to(np.asarray(scale, dtype=float), (size,)) if size else np.zeros(0))
            start += size
        self.size = start
        self.low = np.concatenate(lo).astype(np.float32)
        self.high = np.concatenate(hi).astype(np.float32)
        #: per-entry scale, bounds (float64) and slice starts, as the kernel reads them
        self.entry_scale = np.concatenate(sc).astype(np.float64)
        self.entry_low = self.low.astype(np.float64)
        self.entry_high = self.high.astype(np.float64)
        self.names = tuple(self.slices)

    def start(self, name: str) -> int:
        """The index of the first entry of slice ``name``; -1 if the layout has no such slice."""
        return self.slices[name].start if name in self.slices else -1

    def decode(self, obs: np.ndarray, name: str) -> np.ndarray:
        """The physical value of slice ``name`` (float64), e.g. ``e_t`` in rad."""
        return np.asarray(obs[..., self.slices[name]], dtype=np.float64) * self.scales[name]

    def describe(self) -> dict[str, Any]:
        """A JSON-ready description (names, slices, scales), saved with trained models."""
        return {
            "size": self.size,
            "slices": {n: [s.start, s.stop] for n, s in self.slices.items()},
            "scales": {n: np.asarray(v).tolist() for n, v in self.scales.items()},
        }
