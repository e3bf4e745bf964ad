"""Figures of a trajectory: swarm paths and final formation, and a robot's time series.

Needs matplotlib (the ``plot`` extra); imported lazily with a clear message when missing.
Figures read the trajectory and never change it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["require_matplotlib", "triangle_vertices", "plot_swarm", "plot_robot_series", "save_figures"]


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
    like Figs. 8 and 10 of the paper.
    """
    plt = require_matplotlib()
    from matplotlib.collections import LineCollection, PolyCollection

    if ax is None:
        _, ax = plt.subplots(figsize=(6.5, 6.5))
    cfg = traj.config
    delta = cfg["swarm"]["delta"]
    sr = cfg["swarm"]["sensing_range"] or 1.2 * delta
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
