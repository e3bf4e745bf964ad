"""The batched numerical core: swarm configuration, state, and one control period.

Everything here is a pure function of arrays, a frozen configuration and, where random,
an explicit ``numpy.random.Generator``. The same functions serve one world ``(N, ...)``
and a batch of worlds ``(E, N, ...)``; the simulator (:mod:`swarm_env.sim`), the
ParallelEnv and the batched trainer compose them.

One control period of the paper's controller, in order:

1. :func:`sense_swarm` — neighbours within ``SR`` and the error vector ``e_δ⃗`` (1)-(3);
2. :func:`reference_command` — stage 1, DPD: ``(u_v, u_β)`` of eqs. (5), (14), (16);
3. :func:`set_command` — shaping (saturation, ramp, wheel limit) and ``q_d`` from (21);
4. :func:`reference_torque` — stage 2, PD: ``u`` of eq. (27);
5. :func:`apply_torque` — voltage limit and RK4 of eq. (26) over the period, ``u`` held.

A learned policy replaces step 4 (action level "torque") or steps 2 (action level
"velocity").
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import controllers as ctl
from .dynamics import POS, QDOT, STATE_DIM, Q, clip_input, rk4
from .params import (
    Coefficients,
    DPDParams,
    MotorParams,
    PDParams,
    RobotParams,
    SimParams,
    SwarmParams,
    from_kwargs,
)
from .sensing import Sensed, SensorNoise, sense

__all__ = [
    "SwarmConfig",
    "SwarmState",
    "SCENARIOS",
    "sample_positions",
    "initial_state",
    "initial_batch",
    "stack_states",
    "sense_swarm",
    "reference_command",
    "set_command",
    "reference_torque",
    "apply_torque",
    "SensorNoise",
]

# Scenario presets of the paper's section 3 (see docs/model.md for the choices).
SCENARIOS: dict[str, dict[str, Any]] = {
    # 21 robots, δ = 1.5 m, SR = 1.2 δ, a dense random start near the centre.
    "formation": dict(n_robots=21, delta=1.5, sensing_range=None, init_radius=1.5),
    # δ = 0.15 m, the robot diameter; SR = 1.2 δ would see nobody, so SR = 3 m.
    "aggregation": dict(
        n_robots=21, delta=0.15, sensing_range=3.0, allow_any_range=True, init_radius=2.0
    ),
}


@dataclass(frozen=True)
class SwarmConfig:
    """Everything that defines a swarm world, frozen.

    Attributes:
        robot: the robot and its motors.
        dpd: stage 1 of the paper's controller.
        pd: stage 2 of the paper's controller.
        swarm: size, desired distance, sensing range and initial distribution.
        sim: physics step and control period.
        sensing_method: ``"auto"``, ``"dense"`` or ``"pairs"`` (see :mod:`swarm_env.sensing`).
    """

    robot: RobotParams = field(default_factory=RobotParams)
    dpd: DPDParams = field(default_factory=DPDParams)
    pd: PDParams = field(default_factory=PDParams)
    swarm: SwarmParams = field(default_factory=SwarmParams)
    sim: SimParams = field(default_factory=SimParams)
    sensing_method: str = "auto"

    def __post_init__(self) -> None:
        for name, cls in [("robot", RobotParams), ("dpd", DPDParams), ("pd", PDParams),
                          ("swarm", SwarmParams), ("sim", SimParams)]:
            if not isinstance(getattr(self, name), cls):
                raise ValueError(f"SwarmConfig.{name} must be a {cls.__name__}, "
                                 f"got {type(getattr(self, name)).__name__}")
        if self.sensing_method not in ("auto", "dense", "pairs"):
            raise ValueError(f"SwarmConfig.sensing_method = {self.sensing_method!r}; "
                             "allowed 'auto', 'dense', 'pairs'")

    @classmethod
    def scenario(cls, name: str, **swarm_overrides: Any) -> SwarmConfig:
        """A preset of section 3 (``"formation"`` or ``"aggregation"``) with overrides of
        :class:`SwarmParams` fields."""
        if name not in SCENARIOS:
            raise ValueError(f"scenario = {name!r}; allowed {sorted(SCENARIOS)}")
        kw = {**SCENARIOS[name], **swarm_overrides}
        return cls(swarm=from_kwargs(SwarmParams, **kw))

    def replace(self, **changes: Any) -> SwarmConfig:
        """``dataclasses.replace`` for the nested configuration."""
        return dataclasses.replace(self, **changes)

    @property
    def n(self) -> int:
        """Number of robots per world."""
        return self.swarm.n_robots

    @property
    def beta_dot_max(self) -> float:
        """Largest commanded ``|u_β|`` (wheel-speed limit at ``u_v = 0``) [rad/s]."""
        return ctl.beta_dot_max(self.dpd, self.robot.r, self.robot.l)

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready nested dict of every parameter."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SwarmConfig:
        """Inverse of :meth:`to_dict`; unknown keys raise ``TypeError``."""
        d = dict(d)
        robot = dict(d.pop("robot", {}))
        motor = from_kwargs(MotorParams, **robot.pop("motor", {}))
        return cls(
            robot=from_kwargs(RobotParams, motor=motor, **robot),
            dpd=from_kwargs(DPDParams, **d.pop("dpd", {})),
            pd=from_kwargs(PDParams, **d.pop("pd", {})),
            swarm=from_kwargs(SwarmParams, **d.pop("swarm", {})),
            sim=from_kwargs(SimParams, **d.pop("sim", {})),
            **d,
        )


@dataclass(frozen=True)
class SwarmState:
    """The state of one or many worlds.

    Attributes:
        s: packed physical state ``(..., N, 7)`` (see :mod:`swarm_env.dynamics`).
        q_d: desired wheel angles ``(..., N, 2)`` [rad].
        q_dot_d: desired wheel speeds of the command in force ``(..., N, 2)`` [rad/s].
        cmd: the shaped stage-1 command in force, ``(u_v [m/s], u_β [rad/s])``
            ``(..., N, 2)``; the ramp limits its change.
        t: time [s].
    """

    s: np.ndarray
    q_d: np.ndarray
    q_dot_d: np.ndarray
    cmd: np.ndarray
    t: float = 0.0

    @property
    def pos(self) -> np.ndarray:
        """Positions of A ``(..., N, 2)`` [m]."""
        return self.s[..., POS]

    @property
    def beta(self) -> np.ndarray:
        """Headings ``(..., N)`` [rad] (not wrapped)."""
        return self.s[..., 2]

    @property
    def q(self) -> np.ndarray:
        """Wheel angles ``(..., N, 2)`` [rad]."""
        return self.s[..., Q]

    @property
    def q_dot(self) -> np.ndarray:
        """Wheel speeds ``(..., N, 2)`` [rad/s]."""
        return self.s[..., QDOT]

    @property
    def e_t(self) -> np.ndarray:
        """Tracking error ``e_t = q_d − q`` ``(..., N, 2)`` [rad]."""
        return self.q_d - self.q

    def replace(self, **changes: Any) -> SwarmState:
        return dataclasses.replace(self, **changes)


def sample_positions(
    swarm: SwarmParams, diameter: float, rng: np.random.Generator, batch: tuple[int, ...] = ()
) -> np.ndarray:
    """Uniform positions in a disc of ``init_radius`` about the origin, ``(*batch, N, 2)``.

    No two centres are closer than ``init_min_separation`` (default: one diameter):
    conflicting robots are redrawn until none conflict (seeded, deterministic).
    """
    from scipy.spatial import cKDTree

    n, radius = swarm.n_robots, swarm.init_radius
    sep = diameter if swarm.init_min_separation is None else swarm.init_min_separation
    if n * (0.5 * sep) ** 2 > 0.5 * radius**2:
        raise ValueError(
            f"SwarmParams.init_radius = {radius!r} is too small for n_robots = {n} at a minimum "
            f"separation of {sep} m; allowed init_radius >= {sep * np.sqrt(n / 2):.4g}"
        )
    n_worlds = int(np.prod(batch)) if batch else 1
    out = np.empty((n_worlds, n, 2))
    for w in range(n_worlds):  # initial sampling only, not a hot path
        rho = radius * np.sqrt(rng.random(n))
        phi = 2.0 * np.pi * rng.random(n)
        p = np.stack([rho * np.cos(phi), rho * np.sin(phi)], -1)
        for _ in range(10_000):
            if sep <= 0 or n < 2:
                break
            pairs = cKDTree(p).query_pairs(sep, output_type="ndarray")
            if pairs.size == 0:
                break
            redo = np.unique(pairs.max(axis=1))
            rho = radius * np.sqrt(rng.random(redo.size))
            phi = 2.0 * np.pi * rng.random(redo.size)
            p[redo] = np.stack([rho * np.cos(phi), rho * np.sin(phi)], -1)
        else:  # pragma: no cover - guarded by the density check above
            raise RuntimeError("sample_positions did not find a separated start")
        out[w] = p
    return out.reshape(tuple(batch) + (n, 2))


def initial_state(
    cfg: SwarmConfig,
    rng: np.random.Generator,
    batch: tuple[int, ...] = (),
    positions: np.ndarray | None = None,
    headings: np.ndarray | None = None,
) -> SwarmState:
    """A swarm at rest: sampled (or given) positions ``(*batch, N, 2)`` and headings.

    Wheels start at angle 0 and speed 0, with ``q_d = q`` and no command in force.
    """
    n = cfg.n
    shape = tuple(batch) + (n,)
    if positions is None:
        positions = sample_positions(cfg.swarm, cfg.robot.diameter, rng, tuple(batch))
    positions = np.asarray(positions, dtype=float)
    if positions.shape != shape + (2,):
        raise ValueError(f"initial positions must have shape {shape + (2,)}, got {positions.shape}")
    if headings is None:
        headings = rng.uniform(-np.pi, np.pi, size=shape)
    headings = np.asarray(headings, dtype=float)
    if headings.shape != shape:
        raise ValueError(f"initial headings must have shape {shape}, got {headings.shape}")
    if not (np.all(np.isfinite(positions)) and np.all(np.isfinite(headings))):
        raise ValueError("initial positions and headings must be finite")
    s = np.zeros(shape + (STATE_DIM,))
    s[..., POS] = positions
    s[..., 2] = headings
    zeros = np.zeros(shape + (2,))
    return SwarmState(s=s, q_d=zeros.copy(), q_dot_d=zeros.copy(), cmd=zeros.copy(), t=0.0)


def stack_states(states: list[SwarmState]) -> SwarmState:
    """Stack single-world states into one batch of shape ``(E, N, ...)``."""
    return SwarmState(
        s=np.stack([st.s for st in states]),
        q_d=np.stack([st.q_d for st in states]),
        q_dot_d=np.stack([st.q_dot_d for st in states]),
        cmd=np.stack([st.cmd for st in states]),
        t=states[0].t,
    )


def initial_batch(
    cfg: SwarmConfig,
    rngs: list[np.random.Generator],
    positions: np.ndarray | None = None,
    headings: np.ndarray | None = None,
) -> SwarmState:
    """One world per generator: world ``w`` is ``initial_state(cfg, rngs[w])``.

    ``positions`` ``(E, N, 2)`` and ``headings`` ``(E, N)`` override the sampling.
    """
    return stack_states([
        initial_state(cfg, g, positions=None if positions is None else positions[w],
                      headings=None if headings is None else headings[w])
        for w, g in enumerate(rngs)
    ])


def sense_swarm(
    cfg: SwarmConfig,
    state: SwarmState,
    k: int = 0,
    noise: SensorNoise | None = None,
    rng: np.random.Generator | None = None,
) -> Sensed:
    """Sense every robot's neighbours (world frame); see :func:`swarm_env.sensing.sense`."""
    return sense(
        state.pos, cfg.swarm.delta, cfg.swarm.sr, k=k, diameter=cfg.robot.diameter,
        noise=noise, rng=rng, method=cfg.sensing_method,
    )


def reference_command(
    cfg: SwarmConfig, state: SwarmState, sensed: Sensed
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Stage 1 of the paper: ``(cmd (..., N, 2), e_δ (..., N), ψ (..., N))``, eqs. (5)-(16)."""
    e_delta, psi = ctl.polar_error(sensed.e_vec, state.beta)
    return ctl.dpd_command(e_delta, psi, cfg.dpd), e_delta, psi


def set_command(cfg: SwarmConfig, state: SwarmState, raw_cmd: np.ndarray) -> SwarmState:
    """Shape a stage-1 command and advance the desired wheel angles by one period."""
    period = cfg.sim.control_period
    r, l = cfg.robot.r, cfg.robot.l
    cmd = ctl.shape_command(raw_cmd, state.cmd, cfg.dpd, r, l, period)
    q_d, q_dot_d = ctl.advance_desired(state.q_d, state.q, cmd, r, l, period, cfg.pd.e_t_max)
    return state.replace(cmd=cmd, q_d=q_d, q_dot_d=q_dot_d)


def reference_torque(cfg: SwarmConfig, state: SwarmState) -> np.ndarray:
    """Stage 2 of the paper: the PD input ``u`` of eq. (27), ``(..., N, 2)`` [N·m]."""
    return ctl.pd_torque(state.e_t, state.q_dot, cfg.pd)


def apply_torque(
    cfg: SwarmConfig, state: SwarmState, u: np.ndarray, coef: Coefficients
) -> tuple[SwarmState, np.ndarray, np.ndarray]:
    """Hold ``u`` over one control period: voltage limit, then RK4 of eq. (26).

    Returns ``(new state, u actually applied, mask of robots whose input was clipped)``.
    """
    u = np.asarray(u, dtype=float)
    if u.shape != state.q.shape:
        raise ValueError(f"wheel input must have shape {state.q.shape}, got {u.shape}")
    if not np.all(np.isfinite(u)):
        raise ValueError("wheel input contains NaN or infinity")
    u, clipped = clip_input(u, coef)
    s = rk4(state.s, u, coef, cfg.sim.dt, cfg.sim.substeps)
    # q_d keeps its value; time advances by one period.
    new = state.replace(s=s, t=state.t + cfg.sim.control_period)
    return new, u, clipped

