"""The paper's DPD + PD control period composed from the numpy oracle (old ``core``/``sim``)."""

from __future__ import annotations

import numpy as np

from . import controllers as ctl
from .dynamics import clip_input, rk4
from .sensing import sense


def oracle_simulate(cfg, positions: np.ndarray, headings: np.ndarray, periods: int,
                    coef=None, k: int = 0) -> dict[str, np.ndarray]:
    """Run ``periods`` control periods from rest; returns arrays ``(T, E, N, ...)``.

    Order of one period (as the paper's controller acts): sense, DPD (5, 14, 16), shaping
    and ``q_d`` (21), PD (27), voltage limit, RK4 of eq. (26) over the period.
    Also returns ``obs_parts`` of the last sample: the sensed quantities at the end.
    """
    positions = np.asarray(positions, float)
    E, N = positions.shape[:2]
    s = np.zeros((E, N, 7))
    s[..., 0:2] = positions
    s[..., 2] = headings
    q_d = np.zeros((E, N, 2))
    cmd = np.zeros((E, N, 2))
    coef = coef if coef is not None else cfg.robot.coefficients()
    r, l, period = cfg.robot.r, cfg.robot.l, cfg.sim.control_period
    rec: dict[str, list] = {k_: [] for k_ in ("s", "q_d", "q_dot_d", "cmd", "u", "e_delta", "psi",
                                             "count", "contacts", "e_vec")}
    for step in range(periods + 1):
        sensed = sense(s[..., 0:2], cfg.swarm.delta, cfg.swarm.sr, k=k, diameter=cfg.robot.diameter,
                       method="dense")
        e_delta, psi = ctl.polar_error(sensed.e_vec, s[..., 2])
        raw = ctl.dpd_command(e_delta, psi, cfg.dpd)
        cmd = ctl.shape_command(raw, cmd, cfg.dpd, r, l, period)
        q_d, q_dot_d = ctl.advance_desired(q_d, s[..., 3:5], cmd, r, l, period, cfg.pd.e_t_max)
        u = ctl.pd_torque(q_d - s[..., 3:5], s[..., 5:7], cfg.pd)
        u, _ = clip_input(u, coef)
        for name, v in (("s", s), ("q_d", q_d), ("q_dot_d", q_dot_d), ("cmd", cmd), ("u", u),
                        ("e_delta", e_delta), ("psi", psi), ("count", sensed.count),
                        ("contacts", sensed.contacts), ("e_vec", sensed.e_vec)):
            rec[name].append(np.array(v))
        if step < periods:
            s = rk4(s, u, coef, cfg.sim.dt, cfg.sim.substeps)
    out = {name: np.stack(v) for name, v in rec.items()}
    out["last_sensed"] = sensed
    return out
