"""The learning task over a batch of worlds: observations, actions, rewards, metrics.

This is the batched engine behind both the PettingZoo ParallelEnv (one world) and the
stable-baselines3 VecEnv (``E`` worlds, one sub-env per robot): :class:`TaskParams`
fixes the task, :class:`ObsLayout` names every slice of a robot's observation, and
:class:`BatchedSwarm` owns the state of ``E`` worlds and steps them all in one numpy
call, composing the core functions of :mod:`swarm_env.core`.

Action levels (``docs/env.md``):

* ``"torque"``: a robot's action is its normalised armature voltage ``V / V_max`` in
  ``[-1, 1]²``; the wheel input is ``u = K_M/(r_k R) · V`` (eq. 26) with the robot's own
  (possibly randomised) motor constants. Stage 1 (DPD) runs inside the environment; the
  policy replaces stage 2 (PD) and must track ``q_d``.
* ``"velocity"``: the action is ``(u_v / v_max, u_β / β̇_max)`` in ``[-1, 1]²``; the
  policy replaces stage 1 and the paper's PD tracks the shaped command.

Randomness: world ``w`` draws everything (its initial swarm, its randomised dynamics,
its sensor noise) from its own generator ``rngs[w]``, in that order, so a world of a
batch equals a single-world environment seeded alike.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import controllers as ctl
from . import core
from .core import SwarmConfig, SwarmState
from .dynamics import check_step, wheel_to_body, wrap_angle
from .params import Coefficients, check_range
from .sensing import Sensed, SensorNoise

__all__ = [
    "ACTION_LEVELS",
    "Randomization",
    "RewardParams",
    "TaskParams",
    "ObsLayout",
    "BatchedSwarm",
    "StepResult",
]

ACTION_LEVELS = ("torque", "velocity")


@dataclass(frozen=True)
class Randomization:
    """Per-reset randomisation of each robot's dynamics, as multiplicative factors.

    Each field is either a ± fraction ``f`` (factor uniform in ``[1 − f, 1 + f]``) or an
    explicit ``(lo, hi)`` factor range (e.g. ``friction=(0.5, 2.0)``, drawn log-uniformly
    when ``hi / lo > 2``, else uniformly). ``0`` disables a field.

    Attributes:
        mass: all masses and inertias of the robot (``a1 .. a4``, rolling load).
        inertia: the yaw inertia ``I_A`` on top of ``mass``.
        friction: rolling resistance ``a5, a6``.
        motor: motor torque and back-emf constants ``K_M, K_D`` together.
    """

    mass: float | tuple[float, float] = 0.0
    inertia: float | tuple[float, float] = 0.0
    friction: float | tuple[float, float] = 0.0
    motor: float | tuple[float, float] = 0.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            lo, hi = self.bounds(f.name)
            check_range("Randomization", f.name, lo, 0.0, lo_open=True)
            check_range("Randomization", f.name, hi, lo)

    def bounds(self, name: str) -> tuple[float, float]:
        """The factor range ``(lo, hi)`` of a field."""
        v = getattr(self, name)
        if isinstance(v, (tuple, list)):
            if len(v) != 2:
                raise ValueError(f"Randomization.{name} = {v!r} must be a fraction or a (lo, hi) pair")
            return float(v[0]), float(v[1])
        check_range("Randomization", name, v, 0.0, 1.0, hi_open=True)
        return 1.0 - float(v), 1.0 + float(v)

    def corners(self) -> list[dict[str, float]]:
        """Every combination of the factor bounds (the extremes of the randomised robots).

        The wheel dynamics' stiffness is monotone in each factor, so its largest value over
        the ranges is reached at one of these corners (mass enters both the damping side,
        through the rolling load, and the inertia side, so either bound can be the worst).
        """
        import itertools

        names = [f.name for f in dataclasses.fields(self)]
        bounds = [sorted(set(self.bounds(n))) for n in names]
        return [dict(zip(names, combo, strict=True)) for combo in itertools.product(*bounds)]

    def sample(self, rng: np.random.Generator, n: int) -> dict[str, np.ndarray]:
        """Draw the factors of ``n`` robots, field by field in declaration order."""
        out = {}
        for f in dataclasses.fields(self):
            lo, hi = self.bounds(f.name)
            if lo == hi == 1.0:
                continue
            if hi / lo > 2.0:
                out[f.name] = np.exp(rng.uniform(math.log(lo), math.log(hi), size=n))
            else:
                out[f.name] = rng.uniform(lo, hi, size=n)
        return out


@dataclass(frozen=True)
class RewardParams:
    """Weights and scales of the per-robot rewards (``docs/env.md``).

    ``"torque"``: ``r = −(w_speed (|q̇_d − q̇| / speed_scale)² + w_angle (|e_t| / angle_scale)²
    + w_effort |a|²)``, from the state at the end of the period and the desired values
    that were in force during it.

    ``"velocity"``: ``r = −(w_formation (e_δ / SR)² + w_collision · contacts
    + w_isolated · [no neighbour sensed] + w_action |a|²)``.
    """

    w_speed: float = 1.0
    speed_scale: float = 10.0  # rad/s
    w_angle: float = 0.1
    angle_scale: float = 1.0  # rad
    w_effort: float = 0.01
    w_formation: float = 1.0
    w_collision: float = 1.0
    w_isolated: float = 1.0
    w_action: float = 0.01

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            lo_open = f.name.endswith("_scale")
            check_range("RewardParams", f.name, getattr(self, f.name), 0.0, lo_open=lo_open)


@dataclass(frozen=True)
class TaskParams:
    """Everything that defines the learning task, frozen.

    Attributes:
        config: the swarm world (robot, controller, swarm, time step).
        action_level: ``"torque"`` or ``"velocity"``.
        max_cycles: episode length in control periods; the episode is truncated then.
        k_nearest: neighbours reported in each observation.
        noise: sensor noise and dropout.
        randomization: per-reset randomisation of the robots' dynamics.
        reward: reward weights.
    """

    config: SwarmConfig = field(default_factory=SwarmConfig)
    action_level: str = "torque"
    max_cycles: int = 3000
    k_nearest: int = 6
    noise: SensorNoise = field(default_factory=SensorNoise)
    randomization: Randomization = field(default_factory=Randomization)
    reward: RewardParams = field(default_factory=RewardParams)

    def __post_init__(self) -> None:
        if self.action_level not in ACTION_LEVELS:
            raise ValueError(f"action_level = {self.action_level!r}; allowed {ACTION_LEVELS}")
        for name in ("max_cycles", "k_nearest"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
                raise ValueError(f"TaskParams.{name} must be an int, got {v!r}")
        check_range("TaskParams", "max_cycles", self.max_cycles, 1)
        check_range("TaskParams", "k_nearest", self.k_nearest, 0, 64)
        # RK4 must be stable for the stiffest robot the randomisation can draw.
        for corner in self.randomization.corners():
            check_step(self.config.robot.coefficients(**corner), self.config.sim.dt)

    @property
    def episode_seconds(self) -> float:
        return self.max_cycles * self.config.sim.control_period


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
    ========================  ====  ==================================================

    Every entry lies in ``[low, high]`` (finite; values beyond are clipped). The same
    object encodes in the environment and decodes in every policy and plot.
    """

    def __init__(self, task: TaskParams):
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
        self.slices: dict[str, slice] = {}
        self.scales: dict[str, Any] = {}
        lo, hi, start = [], [], 0
        for name, size, scale, bound in spec:
            self.slices[name] = slice(start, start + size)
            self.scales[name] = scale
            lo.append(np.full(size, 0.0 if name == "neighbour_mask" else -bound))
            hi.append(np.full(size, bound))
            start += size
        self.size = start
        self.low = np.concatenate(lo).astype(np.float32)
        self.high = np.concatenate(hi).astype(np.float32)
        self.names = tuple(self.slices)

    def encode(self, out: np.ndarray, **parts: np.ndarray) -> np.ndarray:
        """Write the physical ``parts`` (``(..., size_of_part)``) into ``out`` ``(..., size)``."""
        for name, value in parts.items():
            sl = self.slices[name]
            out[..., sl] = np.reshape(value / self.scales[name], out.shape[:-1] + (sl.stop - sl.start,))
        np.clip(out, self.low, self.high, out=out)
        return out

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


@dataclass
class StepResult:
    """Arrays returned by :meth:`BatchedSwarm.step`, batch-first ``(E, N, ...)``."""

    obs: np.ndarray
    reward: np.ndarray
    truncated: np.ndarray  # (E,) all robots of a world truncate together
    info: dict[str, dict[str, np.ndarray]] | None


class BatchedSwarm:
    """The state of ``E`` worlds of the task, stepped together.

    The object owns arrays only: the swarm state, the (possibly randomised) dynamics
    coefficients, the step counters and running metric sums. Generators are passed in.
    """

    def __init__(self, task: TaskParams, n_worlds: int = 1):
        check_range("BatchedSwarm", "n_worlds", n_worlds, 1)
        self.task = task
        self.cfg = task.config
        self.E = int(n_worlds)
        self.N = self.cfg.n
        self.layout = ObsLayout(task)
        self.nominal = self.cfg.robot.coefficients()
        self.state: SwarmState | None = None
        self.coef: Coefficients | None = None
        self.sensed: Sensed | None = None

    # ------------------------------------------------------------------ reset
    def reset(
        self,
        rngs: list[np.random.Generator],
        positions: np.ndarray | None = None,
        headings: np.ndarray | None = None,
    ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """Reset every world; world ``w`` draws from ``rngs[w]``. Returns ``(obs, info)``."""
        if len(rngs) != self.E:
            raise ValueError(f"reset: {len(rngs)} generators given for {self.E} worlds")
        state = core.initial_batch(self.cfg, rngs, positions, headings)
        scales = [self.task.randomization.sample(g, self.N) for g in rngs]
        if scales[0]:
            stacked = {k: np.stack([s[k] for s in scales]) for k in scales[0]}
            self.coef = self.cfg.robot.coefficients(**stacked)
        else:
            self.coef = self.cfg.robot.coefficients()
        check_step(self.coef, self.cfg.sim.dt)  # the robots actually drawn
        self.scale_factors = scales
        self.steps = np.zeros(self.E, dtype=np.int64)
        self._acc = {
            "sq_speed": np.zeros(self.E),
            "sq_angle": np.zeros(self.E),
            "effort": np.zeros(self.E),
            "collisions": np.zeros(self.E, dtype=np.int64),
            "min_distance": np.full(self.E, np.inf),
            "clipped_actions": np.zeros(self.E, dtype=np.int64),
            "clipped_voltage": np.zeros(self.E, dtype=np.int64),
            "converged_at": np.full(self.E, np.nan),
        }
        self.state = state
        sensed = self._sense(state, rngs)
        if self.task.action_level == "torque":
            raw, _, _ = core.reference_command(self.cfg, state, sensed)
            self.state = core.set_command(self.cfg, state, raw)
        self._post(sensed, np.zeros(0, dtype=np.int64))
        obs = self.observe()
        info = self._info(np.zeros((self.E, self.N)), {}, np.zeros((self.E, self.N), dtype=bool),
                          np.zeros((self.E, self.N), dtype=bool))
        return obs, info

    # ------------------------------------------------------------------- step
    def step(self, action: np.ndarray, rngs: list[np.random.Generator], info: bool = True) -> StepResult:
        """Advance every world by one control period under ``action`` ``(E, N, 2)``.

        Actions must be finite; values outside ``[-1, 1]`` are clipped and counted. With
        ``info=False`` the per-step metric dicts are skipped (``StepResult.info`` is
        ``None``; the running metrics are still accumulated and :meth:`world_info` gives
        them at any time).
        """
        if self.state is None:
            raise RuntimeError("step() called before reset()")
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (self.E, self.N, 2):
            raise ValueError(f"actions must have shape {(self.E, self.N, 2)}, got {a.shape}")
        if not np.all(np.isfinite(a)):
            bad = np.argwhere(~np.all(np.isfinite(a), axis=-1))
            w, i = bad[0]
            raise ValueError(f"action of robot_{i} (world {w}) is not finite: {a[w, i].tolist()}")
        clipped_a = np.clip(a, -1.0, 1.0)
        act_clipped = np.any(clipped_a != a, axis=-1)
        a = clipped_a
        cfg, state, coef = self.cfg, self.state, self.coef
        q_dot_d_prev, q_d_prev = state.q_dot_d, state.q_d
        if self.task.action_level == "torque":
            u = a * coef.u_max[..., None]  # V = a V_max, u = K_M / (r_k R) V (26)
        else:
            raw = a * np.array([cfg.dpd.v_max, cfg.beta_dot_max])
            state = core.set_command(cfg, state, raw)
            q_dot_d_prev, q_d_prev = state.q_dot_d, state.q_d
            u = core.reference_torque(cfg, state)
        # what was in force during this period (for recorders)
        self.applied = {"q_d": q_d_prev, "q_dot_d": q_dot_d_prev, "cmd": state.cmd}
        state, u_applied, volt_clipped = core.apply_torque(cfg, state, u, coef)
        self.applied["u"] = u_applied
        self.applied["clipped"] = volt_clipped
        self.steps += 1
        sensed = self._sense(state, rngs)
        self.state = state
        if self.task.action_level == "torque":
            raw, _, _ = core.reference_command(cfg, state, sensed)
            self.state = core.set_command(cfg, state, raw)
        self._post(sensed, self._contact_keys)
        # rewards from the state at the end of the period and the desired values in force
        rp = self.task.reward
        speed_err = q_dot_d_prev - state.q_dot
        angle_err = q_d_prev - state.q
        terms: dict[str, np.ndarray] = {}
        if self.task.action_level == "torque":
            terms["speed"] = -rp.w_speed * np.sum((speed_err / rp.speed_scale) ** 2, axis=-1)
            terms["angle"] = -rp.w_angle * np.sum((angle_err / rp.angle_scale) ** 2, axis=-1)
            terms["effort"] = -rp.w_effort * np.sum(a * a, axis=-1)
        else:
            terms["formation"] = -rp.w_formation * (self.e_delta / cfg.swarm.sr) ** 2
            terms["collision"] = -rp.w_collision * sensed.contacts
            terms["isolated"] = -rp.w_isolated * (sensed.count == 0)
            terms["action"] = -rp.w_action * np.sum(a * a, axis=-1)
        reward = sum(terms.values())
        # running metrics
        acc = self._acc
        acc["sq_speed"] += np.mean(speed_err**2, axis=(-1, -2))
        acc["sq_angle"] += np.mean(angle_err**2, axis=(-1, -2))
        acc["effort"] += np.mean(np.sum(u_applied**2, axis=-1), axis=-1) * cfg.sim.control_period
        acc["clipped_actions"] += act_clipped.sum(axis=-1)
        acc["clipped_voltage"] += volt_clipped.sum(axis=-1)
        out_info = self._info(reward, terms, act_clipped, volt_clipped) if info else None
        truncated = self.steps >= self.task.max_cycles
        return StepResult(self.observe(), reward, truncated, out_info)

    # -------------------------------------------------------------- internals
    def _sense(self, state: SwarmState, rngs) -> Sensed:
        noise = self.task.noise if self.task.noise.active else None
        return core.sense_swarm(self.cfg, state, k=self.task.k_nearest, noise=noise,
                                rng=rngs if noise else None)

    def _post(self, sensed: Sensed, prev_keys: np.ndarray) -> None:
        """Store what was sensed, with ``e_δ, ψ`` and the running safety metrics.

        Collisions are onsets of pair contacts: pairs in contact now that were not at
        the previous sample (as :func:`swarm_env.metrics.safety_metrics` counts them).
        """
        self.sensed = sensed
        self.e_delta, self.psi = ctl.polar_error(sensed.e_vec, self.state.beta)
        acc = self._acc
        keys = sensed.contact_keys
        new = np.setdiff1d(keys, prev_keys, assume_unique=True)
        acc["collisions"] += np.bincount(new // (self.N * self.N), minlength=self.E)
        self._contact_keys = keys
        acc["min_distance"] = np.minimum(acc["min_distance"], sensed.min_dist.min(axis=-1))
        tol = self.convergence_tol
        inside = self.e_delta.max(axis=-1) < tol
        t = self.steps * self.cfg.sim.control_period
        acc["converged_at"] = np.where(inside, np.where(np.isnan(acc["converged_at"]), t,
                                                        acc["converged_at"]), np.nan)

    @property
    def convergence_tol(self) -> float:
        """Tolerance on ``max_i e_δ`` for the convergence time (as in :mod:`metrics`) [m]."""
        eps = self.cfg.dpd.eps_p
        return 2.5 * eps if eps > 0 else 0.01 * max(self.cfg.swarm.delta, 0.1)

    def robot_frame(self, v: np.ndarray) -> np.ndarray:
        """Rotate world-frame vectors ``(E, N, ..., 2)`` into each robot's frame."""
        beta = self.state.beta
        c, s = np.cos(beta), np.sin(beta)
        extra = v.ndim - 3
        c = c.reshape(c.shape + (1,) * extra)
        s = s.reshape(s.shape + (1,) * extra)
        return np.stack([c * v[..., 0] + s * v[..., 1], -s * v[..., 0] + c * v[..., 1]], axis=-1)

    def observe(self) -> np.ndarray:
        """Each robot's local observation ``(E, N, layout.size)`` float32 (a new array)."""
        st, sn = self.state, self.sensed
        out = np.empty((self.E, self.N, self.layout.size), dtype=np.float32)
        return self.layout.encode(
            out,
            e_t=st.e_t,
            q_dot=st.q_dot,
            q_dot_d=st.q_dot_d,
            cmd=st.cmd,
            e_vec=self.robot_frame(sn.e_vec),
            psi=self.psi[..., None],
            neighbours=self.robot_frame(sn.nearest),
            neighbour_mask=sn.nearest_mask.astype(np.float64),
        )

    def global_state(self) -> np.ndarray:
        """Global state ``(E, N, STATE_COLUMNS)`` float32 for centralised critics.

        Row of robot i: ``x, y [m], β (wrapped) [rad], α̇1, α̇2 [rad/s], e_t1, e_t2 [rad],
        α̇1d, α̇2d [rad/s], u_v [m/s], u_β [rad/s], e_δ [m], ψ [rad]``.
        """
        st = self.state
        cols = [st.s[..., 0:2], wrap_angle(st.s[..., 2:3]), st.q_dot, st.e_t, st.q_dot_d, st.cmd,
                self.e_delta[..., None], self.psi[..., None]]
        return np.concatenate(cols, axis=-1).astype(np.float32)

    STATE_COLUMNS = ("x", "y", "beta", "alpha1_dot", "alpha2_dot", "e_t1", "e_t2",
                     "alpha1_dot_d", "alpha2_dot_d", "u_v", "u_beta", "e_delta", "psi")

    def _info(self, reward, terms, act_clipped, volt_clipped) -> dict[str, dict[str, np.ndarray]]:
        """Per-robot ``(E, N)`` and per-world ``(E,)`` metrics (``docs/env.md``)."""
        st, sn, cfg = self.state, self.sensed, self.cfg
        v_a, beta_dot = wheel_to_body(st.q_dot, cfg.robot.r, cfg.robot.l)
        robot = {
            "e_delta": self.e_delta,
            "psi": self.psi,
            "lyapunov": ctl.lyapunov_dpd(self.e_delta, self.psi),
            "n_neighbours": sn.true_count,
            "contacts": sn.contacts,
            "v_a": v_a,
            "beta_dot": beta_dot,
            "speed_error": np.linalg.norm(self.applied["q_dot_d"] - st.q_dot, axis=-1)
            if hasattr(self, "applied") else np.zeros(st.q_dot.shape[:-1]),
            "action_clipped": act_clipped,
            "voltage_clipped": volt_clipped,
            "reward": reward,
        }
        for k, v in terms.items():
            robot[f"reward_{k}"] = v
        return {"robot": robot, "world": self.world_info()}

    def world_info(self) -> dict[str, np.ndarray]:
        """The running swarm metrics of each world ``(E,)`` (``docs/env.md``)."""
        st, sn, acc, cfg = self.state, self.sensed, self._acc, self.cfg
        n_steps = np.maximum(self.steps, 1)
        pos = st.pos
        centre = pos.mean(axis=-2, keepdims=True)
        n_edges = sn.true_count.sum(axis=-1)
        with np.errstate(invalid="ignore", divide="ignore"):
            edge_err = sn.edge_err_sum.sum(axis=-1) / n_edges / (cfg.swarm.delta or 1.0)
            edge_frac = sn.edge_ok.sum(axis=-1) / n_edges
        return {
            "time": self.steps * cfg.sim.control_period,
            "edge_error_mean": np.where(n_edges > 0, edge_err, np.nan),
            "edge_fraction_within_10pct": np.where(n_edges > 0, edge_frac, 0.0),
            "neighbours_mean": sn.true_count.mean(axis=-1),
            "isolated_robots": (sn.true_count == 0).sum(axis=-1),
            "e_delta_max": self.e_delta.max(axis=-1),
            "convergence_time": acc["converged_at"].copy(),
            "min_distance": acc["min_distance"].copy(),
            "collisions": acc["collisions"].copy(),
            "tracking_rmse_speed": np.sqrt(acc["sq_speed"] / n_steps),
            "tracking_rmse_angle": np.sqrt(acc["sq_angle"] / n_steps),
            "effort": acc["effort"].copy(),
            "clipped_actions": acc["clipped_actions"].copy(),
            "clipped_voltage": acc["clipped_voltage"].copy(),
            "radius_of_gyration": np.sqrt(np.mean(np.sum((pos - centre) ** 2, axis=-1), axis=-1)),
        }
