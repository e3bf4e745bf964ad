"""Figures of a trajectory: swarm paths and final formation, and a robot's time series.

Also the scenarios' figures (:func:`plot_scenario`, :func:`plot_scenario_series`): paths
with the leader, obstacles and goal, and the world metrics over time.

Needs matplotlib (the ``plot`` extra); imported lazily with a clear message when missing.
Figures read the trajectory and never change it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["require_matplotlib", "triangle_vertices", "plot_swarm", "plot_robot_series", "save_figures",
           "plot_scenario", "plot_scenario_series", "save_scenario_figures", "obstacle_clearance"]


def require_matplotlib():
    """Import matplotlib with the Agg backend, or raise a clear ImportError."""
    try:
        import matplotlib

        if matplotlib.get_backend().lower() not in ("agg",) and not _has_display():
            matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise ImportError(
            "plotting needs matplotlib: pip install 'swarm_env[plot]'"
        ) from exc
    return plt


def _has_display() -> bool:
    import os

    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def triangle_vertices(x: np.ndarray, y: np.ndarray, beta: np.ndarray, size: float) -> np.ndarray:
    """Heading triangles ``(..., 3, 2)``: tip ahead of A along ``β``, base behind it [m]."""
    tip = np.array([1.0, 0.0])
    back = np.array([[-0.6, 0.5], [-0.6, -0.5]])
    local = np.concatenate([tip[None], back]) * size  # (3, 2)
    c, s = np.cos(beta)[..., None], np.sin(beta)[..., None]
    vx = x[..., None] + c * local[:, 0] - s * local[:, 1]
    vy = y[..., None] + s * local[:, 0] + c * local[:, 1]
    return np.stack([vx, vy], axis=-1)


def plot_swarm(traj: Any, ax=None, *, links: bool = True, title: str | None = None):
    """Trajectories with initial poses (red) and final poses (blue) as heading triangles,
    the final bodies as discs of the collision diameter, and the arena's walls if any.

    Grey lines join the robots that sense each other at the end (pairs within ``SR``),
    like Figs. 8 and 10 of the paper. A :class:`~swarm_env.sim.ScenarioTrajectory` is
    drawn with its scene by :func:`plot_scenario`.
    """
    if getattr(traj, "roles", None) is not None:
        return plot_scenario(traj, ax, links=links, title=title)
    plt = require_matplotlib()
    from matplotlib.collections import LineCollection, PolyCollection

    if ax is None:
        _, ax = plt.subplots(figsize=(6.5, 6.5))
    cfg = traj.config
    delta = cfg["swarm"]["delta"]
    sr = traj.swarm_config.swarm.sr  # (SwarmParams.sr: 1.2 δ unless given)
    x, y = traj.x, traj.y
    extent = max(np.ptp(x), np.ptp(y), 1e-3)
    size = max(0.5 * cfg["robot"]["diameter"], 0.025 * extent)
    ax.plot(x, y, color="0.6", lw=0.6, zorder=1)
    if links:
        from .metrics import pair_distances

        n = traj.n_robots
        i, j = np.triu_indices(n, k=1)
        d = pair_distances(traj.pos[-1])
        near = d < sr
        seg = np.stack([traj.pos[-1][i[near]], traj.pos[-1][j[near]]], axis=1)
        ax.add_collection(LineCollection(seg, colors="tab:blue", alpha=0.25, lw=1.0, zorder=2))
    from matplotlib.collections import EllipseCollection

    diam = cfg["robot"]["diameter"]  # the final bodies, discs of the collision diameter
    ax.add_collection(EllipseCollection(np.full(traj.n_robots, diam), np.full(traj.n_robots, diam),
                                        np.zeros(traj.n_robots), units="xy", offsets=traj.pos[-1],
                                        offset_transform=ax.transData, facecolors="tab:blue", alpha=0.15,
                                        edgecolors="tab:blue", lw=0.5, zorder=2))
    arena = (cfg.get("physics") or {}).get("arena_size")
    if arena:
        h = 0.5 * arena
        ax.plot([-h, h, h, -h, -h], [-h, -h, h, h, -h], color="k", lw=1.5, zorder=2)
    for k, color in [(0, "tab:red"), (-1, "tab:blue")]:
        tri = triangle_vertices(x[k], y[k], traj.beta[k], size)
        ax.add_collection(PolyCollection(tri, facecolors=color, edgecolors="k", lw=0.4, zorder=3))
    from matplotlib.patches import Patch

    ax.legend(handles=[Patch(color="tab:red", label=f"start, t = {traj.t[0]:.0f} s"),
                       Patch(color="tab:blue", label=f"end, t = {traj.t[-1]:.0f} s")],
              loc="upper right", fontsize=8, framealpha=0.8)
    idx = 4 if traj.n_robots > 4 else 0
    ax.annotate(f"{idx + 1}", (x[-1, idx], y[-1, idx]), xytext=(4, 4), textcoords="offset points",
                fontsize=8, zorder=4)
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.margins(0.08)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title or f"N = {traj.n_robots}, δ = {delta} m, SR = {sr:.3g} m, "
                 f"t = {traj.t[-1]:.0f} s")
    return ax


def plot_robot_series(traj: Any, robot: int = 4, fig=None, *, title: str | None = None):
    """The time series of Figs. 9 and 11 for one robot (``robot = 4`` is robot no. 5).

    Panels: (a) linear speed ``v_A`` with the shaped command ``u_v`` (the ramp),
    (b) frame angular speed ``β̇`` with ``u_β``, (c) distance error ``e_δ``, (d) heading
    error ``ψ``.
    """
    plt = require_matplotlib()
    if fig is None:
        fig = plt.figure(figsize=(9, 6.5))
    axs = fig.subplots(2, 2, sharex=True)
    t = traj.t
    r = robot
    axs[0, 0].plot(t, traj.v_a[:, r], label="v_A")
    axs[0, 0].plot(t, traj.cmd[:, r, 0], "--", lw=0.9, label="u_v (shaped command)")
    axs[0, 0].set_ylabel("v_A [m/s]")
    axs[0, 0].legend(fontsize=8)
    axs[0, 1].plot(t, traj.beta_dot[:, r], label="β̇")
    axs[0, 1].plot(t, traj.cmd[:, r, 1], "--", lw=0.9, label="u_β")
    axs[0, 1].set_ylabel("β̇ [rad/s]")
    axs[0, 1].legend(fontsize=8)
    axs[1, 0].plot(t, traj.e_delta[:, r])
    eps_p = traj.swarm_config.eps_p
    axs[1, 0].axhline(eps_p, color="0.5", ls=":", lw=0.8, label=f"ε_p = {eps_p} m")
    axs[1, 0].set_ylabel("e_δ [m]")
    axs[1, 0].legend(fontsize=8)
    axs[1, 1].plot(t, traj.psi[:, r])
    axs[1, 1].set_ylabel("ψ [rad]")
    for ax, lab in zip(axs.flat, "abcd", strict=True):
        ax.grid(alpha=0.3)
        ax.set_title(f"({lab})", loc="left", fontsize=9)
    for ax in axs[1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(title or f"robot no. {r + 1}")
    fig.tight_layout()
    return fig


def save_figures(traj: Any, out_dir: str | Path, robot: int = 4, dpi: int = 120) -> list[Path]:
    """Write ``swarm.png`` and ``robot_series.png`` for a trajectory into ``out_dir``."""
    plt = require_matplotlib()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(6.5, 6.5))
    plot_swarm(traj, ax)
    fig.tight_layout()
    p1 = out_dir / "swarm.png"
    fig.savefig(p1, dpi=dpi)
    plt.close(fig)
    fig = plot_robot_series(traj, robot=min(robot, traj.n_robots - 1))
    p2 = out_dir / "robot_series.png"
    fig.savefig(p2, dpi=dpi)
    plt.close(fig)
    return [p1, p2]


# ------------------------------------------------------------------ the scenarios' figures
def obstacle_clearance(traj: Any) -> np.ndarray:
    """The least gap ``(T,)`` [m] between a robot's body and a static body (obstacle disc or
    wall) at each sample of a :class:`~swarm_env.sim.ScenarioTrajectory`, over the robots
    that move (members and the leader; stopped and absent ones do not count, as in the
    kernel's ``obstacle_clearance_min``); ``inf`` where there is none."""
    from .dynamics import ROLE_ACTIVE, ROLE_LEADER
    from .render import split_geo

    walls, discs = split_geo(traj.geo)
    radius = 0.5 * traj.config["robot"]["diameter"]
    pos = traj.pos  # (T, N, 2)
    moving = (traj.roles == ROLE_ACTIVE) | (traj.roles == ROLE_LEADER)
    gap = np.full(pos.shape[:2], np.inf)
    if discs is not None:
        d = np.hypot(pos[:, :, None, 0] - discs[:, 0], pos[:, :, None, 1] - discs[:, 1])
        d -= discs[:, 2] + radius
        gap = np.minimum(gap, d.min(axis=-1))
    if walls is not None:
        a, b = walls[:, :2], walls[:, 2:]
        ab = b - a
        s = np.einsum("tnwk,wk->tnw", pos[:, :, None, :] - a, ab) / np.maximum((ab * ab).sum(-1), 1e-300)
        foot = a + np.clip(s, 0.0, 1.0)[..., None] * ab
        d = np.linalg.norm(pos[:, :, None, :] - foot, axis=-1) - radius
        gap = np.minimum(gap, d.min(axis=-1))
    return np.where(moving, gap, np.inf).min(axis=1)


def plot_scenario(traj: Any, ax=None, *, links: bool = True, title: str | None = None):
    """Paths of a :class:`~swarm_env.sim.ScenarioTrajectory` with its scene: every robot's
    path (grey), the leader's track (orange) and its scripted path (dashed, a quarter of
    the run beyond the end), obstacle
    discs (brown), walls, the goal region (green), the initial poses (red) and the final
    formation (blue; the leader orange, stopped robots grey) with its sensing links.
    Robots absent from the episode are left out."""
    plt = require_matplotlib()
    from matplotlib.collections import EllipseCollection, LineCollection, PolyCollection
    from matplotlib.lines import Line2D
    from matplotlib.patches import Circle, Patch

    from .dynamics import ROLE_LEADER, ROLE_STOPPED
    from .metrics import pair_distances
    from .render import PATH_AHEAD, leader_path, split_geo

    if ax is None:
        _, ax = plt.subplots(figsize=(6.5, 6.5))
    cfg = traj.config
    delta = cfg["swarm"]["delta"]
    sr = traj.swarm_config.swarm.sr  # (SwarmParams.sr: 1.2 δ unless given)
    diam = cfg["robot"]["diameter"]
    keep = traj.present
    x, y, beta = traj.x[:, keep], traj.y[:, keep], traj.beta[:, keep]
    role_end = traj.roles[-1, keep]
    lead = role_end == ROLE_LEADER
    stopped = role_end == ROLE_STOPPED
    n = int(keep.sum())
    walls, discs = split_geo(traj.geo)
    extent = max(np.ptp(x), np.ptp(y), 1e-3)
    size = max(0.5 * diam, 0.025 * extent)
    handles = [Patch(color="tab:red", label=f"start, t = {traj.t[0]:.0f} s"),
               Patch(color="tab:blue", label=f"end, t = {traj.t[-1]:.0f} s")]
    ax.plot(x[:, ~lead], y[:, ~lead], color="0.6", lw=0.6, zorder=1)
    if discs is not None:
        for cx, cy, r in discs:
            ax.add_patch(Circle((cx, cy), r, facecolor="tab:brown", edgecolor="0.25", alpha=0.85, lw=0.6,
                                zorder=2))
        handles.append(Patch(color="tab:brown", label="obstacles"))
    if walls is not None:
        for x1, y1, x2, y2 in walls:
            ax.plot([x1, x2], [y1, y2], color="k", lw=1.5, zorder=2)
    goal = traj.goal
    if goal is not None:
        ax.add_patch(Circle(goal[:2], goal[2], facecolor="tab:green", alpha=0.08, zorder=0))
        ax.add_patch(Circle(goal[:2], goal[2], fill=False, edgecolor="tab:green", lw=1.6, zorder=2))
        handles.append(Line2D([], [], color="tab:green", lw=1.6, label="goal region"))
    if lead.any():
        ax.plot(x[:, lead], y[:, lead], color="tab:orange", lw=3.0, alpha=0.8, zorder=2)
        handles.append(Line2D([], [], color="tab:orange", lw=3.0, alpha=0.8, label="leader's track"))
    if traj.leader_ref is not None:  # over the track, and a quarter of the run beyond its end
        t_end = float(traj.t[-1])
        ref = leader_path(traj.scenario, 0.0, t_end + PATH_AHEAD * max(t_end, 1.0))
        ax.plot(ref[:, 0], ref[:, 1], "--", color="k", lw=1.0, zorder=2.5)
        handles.append(Line2D([], [], color="k", ls="--", lw=1.0, label="scripted path"))
    end = np.stack([x[-1], y[-1]], axis=-1)
    if links and n > 1:
        i, j = np.triu_indices(n, k=1)
        near = pair_distances(end) < sr
        seg = np.stack([end[i[near]], end[j[near]]], axis=1)
        ax.add_collection(LineCollection(seg, colors="tab:blue", alpha=0.25, lw=1.0, zorder=2))
    ax.add_collection(EllipseCollection(np.full(n, diam), np.full(n, diam), np.zeros(n), units="xy",
                                        offsets=end, offset_transform=ax.transData, facecolors="tab:blue",
                                        alpha=0.15, edgecolors="tab:blue", lw=0.5, zorder=2))
    tri0 = triangle_vertices(x[0], y[0], beta[0], size)
    ax.add_collection(PolyCollection(tri0, facecolors="tab:red", edgecolors="k", lw=0.4, zorder=3))
    colours = np.array(["tab:blue"] * n, dtype=object)
    colours[stopped] = "0.5"
    colours[lead] = "tab:orange"
    tri1 = triangle_vertices(x[-1], y[-1], beta[-1], size)
    ax.add_collection(PolyCollection(tri1, facecolors=list(colours), edgecolors="k", lw=0.4, zorder=3))
    if lead.any():
        handles.append(Patch(color="tab:orange", label="leader"))
    if stopped.any():
        handles.append(Patch(color="0.5", label="stopped"))
    ax.legend(handles=handles, loc="best", fontsize=8, framealpha=0.8)
    ax.set_aspect("equal")
    ax.autoscale_view()
    ax.margins(0.08)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title or f"{traj.kind}: N = {n}, δ = {delta} m, SR = {sr:.3g} m, t = {traj.t[-1]:.0f} s")
    return ax


def plot_scenario_series(traj: Any, fig=None, *, title: str | None = None):
    """Time series of a :class:`~swarm_env.sim.ScenarioTrajectory`'s world metrics
    (``kernel.WORLD_COLUMNS``, one value per control period).

    "leader": ``leader_distance`` (the followers' centroid to the leader), ``robots_lost``
    and ``edge_fraction_within_10pct``; "obstacles": ``goal_reached_fraction`` (with the
    arrival share and time) and the least obstacle clearance at each sample
    (:func:`obstacle_clearance`) beside its running minimum ``obstacle_clearance_min``;
    otherwise ``edge_fraction_within_10pct`` and ``edge_error_mean``.
    """
    plt = require_matplotlib()
    from .kernel import ARRIVED_FRACTION

    t = traj.t
    kind = traj.kind
    if kind == "leader":
        panels = ["leader_distance", "robots_lost", "edge_fraction_within_10pct"]
    elif kind == "obstacles":
        panels = ["goal_reached_fraction", "clearance"]
    else:
        panels = ["edge_fraction_within_10pct", "edge_error_mean"]
    if fig is None:
        fig = plt.figure(figsize=(8, 1.0 + 2.1 * len(panels)))
    axs = np.atleast_1d(fig.subplots(len(panels), 1, sharex=True))
    labels = {"leader_distance": "leader distance [m]", "robots_lost": "robots lost [-]",
              "edge_fraction_within_10pct": "edges within 10 % of δ [-]",
              "edge_error_mean": "mean |l − δ| / δ [-]", "goal_reached_fraction": "in the goal region [-]"}
    for ax, name in zip(axs, panels, strict=True):
        if name == "clearance":
            clear = obstacle_clearance(traj)
            ax.plot(t, np.where(np.isfinite(clear), clear, np.nan), label="least clearance now")
            run = traj.world_series("obstacle_clearance_min")
            ax.plot(t, np.where(np.isfinite(run), run, np.nan), "--", lw=1.0, label="running minimum")
            ax.axhline(0.0, color="0.5", ls=":", lw=0.8)
            ax.set_ylabel("obstacle clearance [m]")
            ax.legend(fontsize=8)
        else:
            ax.plot(t, traj.world_series(name))
            ax.set_ylabel(labels[name])
        if name == "leader_distance":
            delta = traj.config["swarm"]["delta"]
            ax.axhline(delta, color="0.5", ls=":", lw=0.8, label=f"δ = {delta} m")
            ax.legend(fontsize=8)
        if name == "goal_reached_fraction":
            ax.axhline(ARRIVED_FRACTION, color="0.5", ls=":", lw=0.8,
                       label=f"arrived: {ARRIVED_FRACTION:.0%}")
            arrival = traj.world_series("arrival_time")[-1]
            if np.isfinite(arrival):
                ax.axvline(arrival, color="tab:green", ls="--", lw=0.8, label=f"arrival, t = {arrival:.1f} s")
            ax.set_ylim(-0.05, 1.05)
            ax.legend(fontsize=8, loc="lower right")
        ax.grid(alpha=0.3)
    axs[-1].set_xlabel("t [s]")
    fig.suptitle(title or f"{traj.kind}: N = {int(traj.present.sum())}, reference controller, {t[-1]:.0f} s")
    fig.tight_layout()
    return fig


def save_scenario_figures(traj: Any, out_dir: str | Path, name: str, dpi: int = 120) -> list[Path]:
    """Write ``<name>_paths.png`` (:func:`plot_scenario`) and ``<name>_series.png``
    (:func:`plot_scenario_series`) for a :class:`~swarm_env.sim.ScenarioTrajectory`."""
    plt = require_matplotlib()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(6.5, 6.5))
    plot_scenario(traj, ax)
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    if (y1 - y0) < 0.8 * (x1 - x0):  # a wide scene (the obstacle course): a wide figure
        fig.set_size_inches(9.0, max(3.6, 9.0 * (y1 - y0) / (x1 - x0) + 1.4))
    fig.tight_layout()
    p1 = out_dir / f"{name}_paths.png"
    fig.savefig(p1, dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    fig = plot_scenario_series(traj)
    p2 = out_dir / f"{name}_series.png"
    fig.savefig(p2, dpi=dpi)
    plt.close(fig)
    return [p1, p2]
