"""Metrics of ``docs/model.md`` §4, computed from a :class:`~swarm_env.sim.Trajectory`.

Everything is computed from the recorded arrays alone (positions, wheel states, inputs),
so a trajectory recorded by the simulator and one recorded from an environment rollout
are scored by the same code.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from .controllers import lyapunov_dpd
from .params import check_range

__all__ = [
    "EDGE_BAND",
    "convergence_tolerance",
    "pair_distances",
    "formation_metrics",
    "safety_metrics",
    "body_metrics",
    "tracking_metrics",
    "aggregation_metrics",
    "convergence_time",
    "check_finite",
    "trajectory_metrics",
]


#: An edge is good when ``|l − δ| < EDGE_BAND · δ`` (the "within 10 %" of every table).
EDGE_BAND = 0.1


def convergence_tolerance(eps_p: float, delta: float) -> float:
    """Tolerance on ``max_i e_δ`` for the convergence time [m].

    2.5 × the proximity-zone radius ``ε_p`` (the zone stops robots just inside ``ε_p``, and
    the sampled ramp lets them coast a little beyond it); without a zone, 1 % of
    ``max(δ, 0.1 m)``. The online metrics of the environment use the same value.
    """
    return 2.5 * eps_p if eps_p > 0 else 0.01 * max(delta, 0.1)


def pair_distances(pos: np.ndarray) -> np.ndarray:
    """Distances of all unordered pairs ``(..., N(N−1)/2)`` for positions ``(..., N, 2)``."""
    n = pos.shape[-2]
    i, j = np.triu_indices(n, k=1)
    d = pos[..., j, :] - pos[..., i, :]
    return np.hypot(d[..., 0], d[..., 1])


def formation_metrics(pos: np.ndarray, delta: float, sr: float) -> dict[str, float]:
    """Final-formation quality for positions ``(N, 2)``.

    For the pairs closer than ``SR``: mean relative edge error ``|l − δ| / δ``, the
    fraction of pairs with error under ``EDGE_BAND``, and the sensed neighbours per robot (6 inside
    a perfect triangular lattice). ``δ = 0`` uses the absolute error ``|l|`` [m] instead.
    """
    n = pos.shape[0]
    i, j = np.triu_indices(n, k=1)
    d = pair_distances(pos)
    near = d < sr
    counts = np.bincount(i[near], minlength=n) + np.bincount(j[near], minlength=n)
    if near.any():
        err = np.abs(d[near] - delta) / (delta if delta > 0 else 1.0)
        mean_err, frac = float(err.mean()), float(np.mean(err < EDGE_BAND))
    else:
        mean_err, frac = float("nan"), 0.0
    return {
        "edge_error_mean": mean_err,
        "edge_fraction_within_10pct": frac,
        "n_edges": int(near.sum()),
        "neighbours_mean": float(counts.mean()),
        "neighbours_max": int(counts.max()) if n else 0,
        "isolated_robots": int(np.sum(counts == 0)),
    }


def safety_metrics(pos: np.ndarray, diameter: float, period: float = 0.0) -> dict[str, float]:
    """Least centre distance, collisions, the deepest overlap and the time in contact.

    ``pos`` is ``(T, N, 2)``. Two robots are in contact when their centres are closer than
    ``diameter · (1 + CONTACT_TOL)`` (solid bodies rest touching, at a centre distance of
    one diameter up to rounding; :mod:`swarm_env.contact`). A collision is the onset of a
    contact: a pair in contact at sample ``k`` that was not at ``k − 1`` (a contact already
    present at ``t = 0`` counts once). The deepest overlap is ``max(diameter − d, 0)`` over
    every sample [m]; the contact time sums the pairs in contact over the samples times
    ``period`` [pair·s].
    """
    from .contact import CONTACT_TOL

    T, n = pos.shape[:2]
    touch = diameter * (1.0 + CONTACT_TOL)
    if n < 2:
        return {"min_distance": float("inf"), "collisions": 0, "contact_fraction": 0.0, "overlap_max": 0.0,
                "contact_time": 0.0}
    if n <= 200:
        d = pair_distances(pos)  # (T, P)
        contact = d < touch
        onset = contact[0].sum() + np.sum(contact[1:] & ~contact[:-1])
        return {
            "min_distance": float(d.min()),
            "collisions": int(onset),
            "contact_fraction": float(contact.any(axis=1).mean()),
            "overlap_max": float(max(diameter - d.min(), 0.0)),
            "contact_time": float(contact.sum() * period),
        }
    from scipy.spatial import cKDTree  # large swarms: no N² arrays

    prev: set = set()
    onset, dmin, frames_in_contact, pair_frames = 0, np.inf, 0, 0
    for k in range(T):
        tree = cKDTree(pos[k])
        dd, _ = tree.query(pos[k], k=2)
        dmin = min(dmin, float(dd[:, 1].min()))
        cur = tree.query_pairs(touch)
        onset += len(cur - prev)
        frames_in_contact += bool(cur)
        pair_frames += len(cur)
        prev = cur
    return {"min_distance": dmin, "collisions": int(onset), "contact_fraction": frames_in_contact / T,
            "overlap_max": float(max(diameter - dmin, 0.0)), "contact_time": float(pair_frames * period)}


def body_metrics(traj: Any) -> dict[str, float]:
    """Contact forces and wheel slip from what the kernel recorded per period.

    ``contact_force_max`` [N]; ``slip_fraction``, the share of wheel-time slipping;
    ``slip_speed_max`` [m/s]; ``pushing_final``, the robots pressing on a contact in the
    last applied period. NaN where the trajectory holds no such record.
    """
    if traj.slip is None:
        nan = float("nan")
        return {"contact_force_max": nan, "slip_fraction": nan, "slip_speed_max": nan, "pushing_final": nan}
    applied = slice(0, max(len(traj.t) - 1, 1))  # the last sample's input is not applied
    force = traj.contact_force[applied]
    return {
        "contact_force_max": float(force.max()),
        "slip_fraction": float(traj.slip[applied].mean()),
        "slip_speed_max": float(traj.slip_speed[applied].max()),
        "pushing_final": int(np.sum(force[-1] > 0.0)),
    }


def tracking_metrics(traj: Any) -> dict[str, float]:
    """RMS of ``q̇_d − q̇`` [rad/s] and of ``e_t = q_d − q`` [rad]; effort ``∫|u|² dt`` per robot.

    Each period compares the desired values in force during it with the wheel state at
    its end (what the tracking controller achieved), averaged over robots, wheels and
    periods. The effort integrates the held input over each period and is averaged over
    robots [N²·m²·s]. The environment's running ``infos`` use the same definitions.
    """
    dt = float(traj.t[1] - traj.t[0]) if traj.t.size > 1 else 0.0
    w_err = traj.q_dot_d[:-1] - traj.q_dot[1:]
    e_t = traj.q_d[:-1] - traj.q[1:]
    effort = float(np.sum(traj.u[:-1] ** 2) * dt / traj.n_robots)
    return {
        "tracking_rmse_speed": float(np.sqrt(np.mean(w_err**2))),
        "tracking_rmse_angle": float(np.sqrt(np.mean(e_t**2))),
        "effort": effort,
        "clipped_fraction": float(np.mean(traj.clipped)),
    }


def aggregation_metrics(pos: np.ndarray) -> dict[str, float]:
    """Radius of gyration of the swarm and mean nearest-neighbour distance, ``pos (N, 2)`` [m]."""
    c = pos.mean(axis=0)
    rg = float(np.sqrt(np.mean(np.sum((pos - c) ** 2, axis=1))))
    n = pos.shape[0]
    if n < 2:
        return {"radius_of_gyration": rg, "nearest_neighbour_mean": float("nan")}
    from scipy.spatial import cKDTree

    dd, _ = cKDTree(pos).query(pos, k=2)
    return {"radius_of_gyration": rg, "nearest_neighbour_mean": float(dd[:, 1].mean())}


def convergence_time(t: np.ndarray, e_delta: np.ndarray, tol: float) -> float:
    """First time after which ``max_i e_δ,i < tol`` holds to the end; ``nan`` if never."""
    ok = e_delta.max(axis=1) < tol
    if not ok[-1]:
        return float("nan")
    bad = np.flatnonzero(~ok)
    return float(t[0] if bad.size == 0 else t[bad[-1] + 1])


def check_finite(traj: Any) -> None:
    """Raise ``ValueError`` naming the first array of ``traj`` that holds a NaN or an
    infinity, with the index of its first such entry.

    Every recorded quantity of a trajectory is finite (none uses inf as a sentinel), so
    either value means a broken recording or file; the metrics would turn it into
    plausible-looking numbers (a NaN distance is never "below" a threshold).
    """
    if dataclasses.is_dataclass(traj):
        names = [f.name for f in dataclasses.fields(traj)]
    else:
        names = list(vars(traj))
    for name in names:
        a = getattr(traj, name)
        if name == "config" or a is None:
            continue
        a = np.asarray(a)
        if a.dtype.kind not in "fc":  # integers and bools are finite
            continue
        bad = ~np.isfinite(a)
        if bad.any():
            idx = tuple(int(i) for i in np.argwhere(bad)[0])
            raise ValueError(f"trajectory_metrics: array {name!r} holds {a[idx].item()!r} at index {idx} "
                             f"(shape {a.shape}); the metrics need finite arrays")


def trajectory_metrics(traj: Any, tol: float | None = None) -> dict[str, Any]:
    """Every metric of ``docs/model.md`` §4 for one trajectory, as a flat JSON-ready dict.

    ``tol`` is the convergence tolerance on ``max_i e_δ`` [m]; default: 2.5 × the
    proximity-zone radius (the zone stops robots just inside ``eps_p``, and the sampled
    ramp lets them coast a little beyond it). A NaN or infinity in any array of the
    trajectory raises ``ValueError`` naming it (:func:`check_finite`) before anything is
    computed.
    """
    check_finite(traj)
    if tol is not None:
        check_range("trajectory_metrics", "tol", tol, 0.0, lo_open=True)
    cfg = traj.config
    delta = cfg["swarm"]["delta"]
    sr = traj.swarm_config.swarm.sr  # (SwarmParams.sr: 1.2 δ unless given)
    if tol is None:
        tol = convergence_tolerance(traj.swarm_config.eps_p, delta)
    pos = traj.pos
    V = lyapunov_dpd(traj.e_delta, traj.psi)
    out: dict[str, Any] = {
        "n_robots": int(traj.n_robots),
        "duration": float(traj.t[-1]),
        "e_delta_final_mean": float(traj.e_delta[-1].mean()),
        "e_delta_final_max": float(traj.e_delta[-1].max()),
        "psi_final_abs_mean": float(np.abs(traj.psi[-1]).mean()),
        "lyapunov_initial_mean": float(V[0].mean()),
        "lyapunov_final_mean": float(V[-1].mean()),
        "convergence_tol": float(tol),
        "convergence_time": convergence_time(traj.t, traj.e_delta, tol),
    }
    out.update(formation_metrics(pos[-1], delta, sr))
    period = float(traj.t[1] - traj.t[0]) if len(traj.t) > 1 else 0.0
    out.update(safety_metrics(pos, cfg["robot"]["diameter"], period))
    out.update(body_metrics(traj))
    out.update(tracking_metrics(traj))
    out.update(aggregation_metrics(pos[-1]))
    return out
