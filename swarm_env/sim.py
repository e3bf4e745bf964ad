"""Run the paper's controller on the full dynamics and record a trajectory.

:func:`simulate` composes the core functions of :mod:`swarm_env.core` period by period;
:class:`Trajectory` holds what it recorded, one sample per control period including the
initial one, and saves to / loads from ``.npz``.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from . import core
from .core import SwarmConfig, SwarmState
from .dynamics import check_step, wheel_to_body

__all__ = ["Trajectory", "simulate", "simulate_batch", "new_record", "trajectories_from_record"]


@dataclass
class Trajectory:
    """A recorded run of one world: ``T`` samples (one per control period) of ``N`` robots.

    Arrays (saved under these names in ``.npz``):

    ============  =============  =====================================================
    name          shape          meaning [unit]
    ============  =============  =====================================================
    t             (T,)           time [s]
    x, y          (T, N)         position of A [m]
    beta          (T, N)         heading, unwrapped [rad]
    q             (T, N, 2)      wheel angles [rad]
    q_dot         (T, N, 2)      wheel speeds [rad/s]
    q_d           (T, N, 2)      desired wheel angles [rad]
    q_dot_d       (T, N, 2)      desired wheel speeds [rad/s]
    cmd           (T, N, 2)      shaped stage-1 command (u_v [m/s], u_β [rad/s])
    u             (T, N, 2)      wheel input applied over the next period [N·m]
    e_delta       (T, N)         distance error e_δ of eq. (1) [m]
    psi           (T, N)         heading error ψ of eq. (5) [rad]
    n_neighbours  (T, N)         robots sensed within SR [-]
    clipped       (T, N)         input clipped at the voltage limit [bool]
    ============  =============  =====================================================

    Sample ``k`` is the state at ``t[k]`` with the quantities the controller computed
    there; ``u[k]`` is held over ``[t[k], t[k+1])`` (the last one is computed but not
    applied). ``config`` is the :class:`SwarmConfig` as a dict (saved as JSON).
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    beta: np.ndarray
    q: np.ndarray
    q_dot: np.ndarray
    q_d: np.ndarray
    q_dot_d: np.ndarray
    cmd: np.ndarray
    u: np.ndarray
    e_delta: np.ndarray
    psi: np.ndarray
    n_neighbours: np.ndarray
    clipped: np.ndarray
    config: dict[str, Any]

    @property
    def n_robots(self) -> int:
        return self.x.shape[1]

    @property
    def pos(self) -> np.ndarray:
        """Positions ``(T, N, 2)`` [m]."""
        return np.stack([self.x, self.y], axis=-1)

    @property
    def v_a(self) -> np.ndarray:
        """Linear speed of A ``(T, N)`` [m/s]."""
        return wheel_to_body(self.q_dot, self.config["robot"]["r"], self.config["robot"]["l"])[0]

    @property
    def beta_dot(self) -> np.ndarray:
        """Frame angular speed ``(T, N)`` [rad/s]."""
        return wheel_to_body(self.q_dot, self.config["robot"]["r"], self.config["robot"]["l"])[1]

    @property
    def swarm_config(self) -> SwarmConfig:
        return SwarmConfig.from_dict(self.config)

    def save(self, path: str | Path) -> Path:
        """Write a compressed ``.npz`` with the named arrays and ``config`` as JSON."""
        path = Path(path)
        arrays = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "config"}
        np.savez_compressed(path, config=np.array(json.dumps(self.config)), **arrays)
        return path

    @classmethod
    def load(cls, path: str | Path) -> Trajectory:
        with np.load(path, allow_pickle=False) as z:
            kw = {f.name: z[f.name] for f in fields(cls) if f.name != "config"}
            kw["config"] = json.loads(str(z["config"]))
        return cls(**kw)


RECORDED = [
    ("s", (7,), float), ("q_d", (2,), float), ("q_dot_d", (2,), float), ("cmd", (2,), float),
    ("u", (2,), float), ("e_delta", (), float), ("psi", (), float), ("n_neighbours", (), int),
    ("clipped", (), bool),
]


def new_record(T: int, E: int, N: int) -> dict[str, np.ndarray]:
    """Empty recording buffers ``(T, E, N, ...)`` for :func:`trajectories_from_record`."""
    return {name: np.zeros((T, E, N) + tail, dtype=dt) for name, tail, dt in RECORDED}


def trajectories_from_record(rec: dict[str, np.ndarray], period: float,
                             config: SwarmConfig) -> list[Trajectory]:
    """One :class:`Trajectory` per world of a recording made with :func:`new_record`."""
    if not np.all(np.isfinite(rec["s"])):
        raise FloatingPointError("the recorded state became non-finite")
    T, E = rec["s"].shape[:2]
    t = np.arange(T) * period
    cfg_dict = config.to_dict()
    out = []
    for e in range(E):
        s = rec["s"][:, e]
        out.append(Trajectory(
            t=t, x=s[..., 0].copy(), y=s[..., 1].copy(), beta=s[..., 2].copy(),
            q=s[..., 3:5].copy(), q_dot=s[..., 5:7].copy(),
            **{k: rec[k][:, e].copy() for k in ("q_d", "q_dot_d", "cmd", "u", "e_delta", "psi",
                                                "n_neighbours", "clipped")},
            config=cfg_dict,
        ))
    return out


def simulate_batch(
    config: SwarmConfig,
    seconds: float,
    seeds: list[int],
    *,
    initial: SwarmState | None = None,
    coef_scale: dict[str, Any] | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> list[Trajectory]:
    """Run the paper's DPD + PD controller on ``E = len(seeds)`` worlds at once.

    Each world's initial swarm is drawn from its own ``numpy.random.default_rng(seed)``,
    so world ``k`` here equals ``simulate(config, seconds, seeds[k])``.

    Args:
        config: the swarm world.
        seconds: simulated duration [s].
        seeds: one seed per world.
        initial: optional initial state with batch shape ``(E,)`` (overrides sampling).
        coef_scale: optional per-robot scale factors for
            :meth:`RobotParams.coefficients` (arrays broadcastable to ``(E, N)``).
        progress: optional callback ``progress(k, K)`` after each period.
    """
    if not np.isfinite(seconds) or seconds <= 0:
        raise ValueError(f"simulate: seconds = {seconds!r} must be positive and finite")
    n_periods = int(round(seconds / config.sim.control_period))
    E, N = len(seeds), config.n
    if initial is None:
        state = core.initial_batch(config, [np.random.default_rng(s) for s in seeds])
    else:
        state = initial
        if state.s.shape[:2] != (E, N):
            raise ValueError(f"initial state must have batch shape ({E}, {N}), got {state.s.shape[:2]}")
    coef = config.robot.coefficients(**(coef_scale or {}))
    check_step(coef, config.sim.dt)
    T = n_periods + 1
    rec = new_record(T, E, N)
    for k in range(T):
        sensed = core.sense_swarm(config, state)
        raw, e_delta, psi = core.reference_command(config, state, sensed)
        state = core.set_command(config, state, raw)
        u = core.reference_torque(config, state)
        rec["s"][k] = state.s
        rec["q_d"][k] = state.q_d
        rec["q_dot_d"][k] = state.q_dot_d
        rec["cmd"][k] = state.cmd
        rec["e_delta"][k] = e_delta
        rec["psi"][k] = psi
        rec["n_neighbours"][k] = sensed.count
        if k < n_periods:
            state, u_applied, clipped = core.apply_torque(config, state, u, coef)
        else:
            u_applied, clipped = u, np.zeros((E, N), dtype=bool)
        rec["u"][k] = u_applied
        rec["clipped"][k] = clipped
        if progress is not None:
            progress(k, T)
    return trajectories_from_record(rec, config.sim.control_period, config)


def simulate(
    config: SwarmConfig,
    seconds: float,
    seed: int,
    *,
    initial: SwarmState | None = None,
    coef_scale: dict[str, Any] | None = None,
) -> Trajectory:
    """Run the paper's controller on one world; see :func:`simulate_batch`.

    ``initial``, if given, is a single-world state (batch shape ``()``).
    """
    init = None
    if initial is not None:
        init = SwarmState(s=initial.s[None], q_d=initial.q_d[None],
                          q_dot_d=initial.q_dot_d[None], cmd=initial.cmd[None], t=initial.t)
    scale = None
    if coef_scale is not None:
        scale = {k: np.asarray(v)[None] if np.ndim(v) else v for k, v in coef_scale.items()}
    return simulate_batch(config, seconds, [seed], initial=init, coef_scale=scale)[0]
