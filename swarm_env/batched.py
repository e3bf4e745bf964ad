"""``E`` worlds of the learning task held together: the state behind both environments.

:class:`BatchedSwarm` owns a :class:`~swarm_env.engine.SwarmState` and the last
:class:`~swarm_env.engine.PeriodOutput` and advances them with the pure
:func:`~swarm_env.engine.control_period`; the PettingZoo ParallelEnv holds one world, the
SB3 VecEnv many. Generators are passed in at reset (world ``w`` draws from ``rngs[w]``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from . import engine
from . import kernel as K
from .config import TaskParams
from .dynamics import ROLE, ROLE_ACTIVE, ROLE_STOPPED, wrap_angle
from .engine import PeriodOutput, SwarmState
from .params import check_range
from .rewards import TERMS

__all__ = ["BatchedSwarm", "StepResult", "STATE_COLUMNS"]

#: Columns of the global state (:meth:`BatchedSwarm.global_state`).
STATE_COLUMNS = ("x", "y", "beta", "alpha1_dot", "alpha2_dot", "e_t1", "e_t2", "alpha1_dot_d",
                 "alpha2_dot_d", "u_v", "u_beta", "e_delta", "psi", "role")


@dataclass(frozen=True)
class StepResult:
    """What :meth:`BatchedSwarm.step` returns, batch first.

    Attributes:
        obs: observations ``(E, N, D)`` float32.
        reward: rewards ``(E, N)``.
        truncated: ``(E,)``; all robots of a world truncate together.
        stopped: ``(E, N)`` bool, the robots that failed in this step (``failure_rate``):
            they are terminated and stay in the world as obstacles.
    """

    obs: np.ndarray
    reward: np.ndarray
    truncated: np.ndarray
    stopped: np.ndarray


class BatchedSwarm:
    """The state of ``E`` worlds of a task, stepped together in one compiled call.

    Attributes:
        task: the task.
        E, N: worlds and robots per world.
        layout: the observation layout.
        state: the state now (``None`` before the first reset).
        previous: the state before the last period (what was in force during it).
        out: what the last period (or reset) produced.
    """

    def __init__(self, task: TaskParams, n_worlds: int = 1):
        check_range("BatchedSwarm", "n_worlds", n_worlds, 1)
        self.task = task
        self.cfg = task.config
        self.E = int(n_worlds)
        self.N = self.cfg.n
        self.layout = task.engine.layout
        self.state: SwarmState | None = None
        self.previous: SwarmState | None = None
        self.out: PeriodOutput | None = None
        self.rngs: list[np.random.Generator] = []
        sc = task.scenario
        #: chance that one robot of a world fails in one policy period (Poisson, ``failure_rate``)
        self.failure_chance = -math.expm1(-sc.failure_rate / 60.0 * task.policy_period)
        self.reward_terms = TERMS[task.action_level]
        #: the per-robot infos: names and their columns in ``out.robot``
        keys = list(K.ROBOT_COLUMNS[:K.R_REWARD + 1])
        cols = [K.ROBOT_COLUMNS.index(k) for k in keys]
        keys += [f"reward_{t}" for t in self.reward_terms]
        cols += [K.R_T0 + q for q in range(len(self.reward_terms))]
        self.info_keys: tuple[str, ...] = tuple(keys)
        self.info_cols = np.array(cols)
        if cols != list(range(len(cols))):  # pragma: no cover - kernel.ROBOT_COLUMNS puts them first
            raise RuntimeError("the info columns must lead kernel.ROBOT_COLUMNS")
        self.info_width = len(cols)

    def reset(self, rngs: list[np.random.Generator], positions: np.ndarray | None = None,
              headings: np.ndarray | None = None) -> np.ndarray:
        """Reset every world; world ``w`` draws from ``rngs[w]``. Returns the observations."""
        if len(rngs) != self.E:
            raise ValueError(f"reset: {len(rngs)} generators given for {self.E} worlds")
        state = engine.initial_state(self.task, rngs, positions, headings)
        self.state, self.out = engine.reset(self.task, state)
        self.previous = self.state
        self.rngs = list(rngs)
        return self.out.obs

    def reset_worlds(self, worlds: np.ndarray, rngs: list[np.random.Generator]) -> np.ndarray:
        """Reset the worlds ``worlds`` (indices into ``E``) alone, world ``worlds[k]`` drawing
        from ``rngs[k]`` as :meth:`reset` draws it; every other world keeps its state, its
        last output and its generator. Returns the observations of all worlds ``(E, N, D)``.

        A world reset here equals the same world of a full :meth:`reset` with the same
        generator: the worlds of a batch are independent (``swarm_env.engine``)."""
        if self.state is None:
            raise RuntimeError("reset_worlds() called before reset()")
        worlds = np.asarray(worlds, dtype=np.intp).reshape(-1)
        if len(rngs) != worlds.size:
            raise ValueError(f"reset_worlds: {len(rngs)} generators given for {worlds.size} worlds")
        if worlds.size and (worlds.min() < 0 or worlds.max() >= self.E
                            or np.unique(worlds).size != worlds.size):
            raise ValueError(f"reset_worlds: worlds {worlds.tolist()} must be distinct indices below "
                             f"{self.E}")
        if worlds.size == 0:
            return self.out.obs
        state, out = engine.reset(self.task, engine.initial_state(self.task, list(rngs)))

        def splice(old, new):
            if old is None or new is None:
                return None
            a = old.copy()
            a[worlds] = new
            return a

        fields = [f.name for f in dataclasses.fields(SwarmState)]
        self.state = SwarmState(**{f: splice(getattr(self.state, f), getattr(state, f)) for f in fields})
        self.previous = SwarmState(**{f: splice(getattr(self.previous, f), getattr(state, f))
                                      for f in fields})
        self.out = PeriodOutput(**{f: splice(getattr(self.out, f), getattr(out, f))
                                   for f in ("obs", "core", "robot", "world")})
        for k, w in enumerate(worlds):
            self.rngs[w] = rngs[k]
        return self.out.obs

    def members(self) -> np.ndarray:
        """``(E, N)`` bool: the robots that are agents now (not the leader, not stopped, not
        absent this episode)."""
        return self.state.x[..., ROLE] == ROLE_ACTIVE

    def step(self, action: np.ndarray, info: bool = True, periods: int | None = None) -> StepResult:
        """Advance every world by one policy period under ``action`` ``(E, N, 2)``.

        A policy period is ``periods`` control periods (default: the task's
        ``policy_repeat``, 1 unless ``policy_period`` says otherwise) with the action held;
        the rewards are summed over them (``TaskParams`` makes ``max_cycles`` a whole number
        of policy periods). Actions must be finite; values outside ``[-1, 1]`` are
        clipped and counted once. With ``info=False`` the per-robot infos are not written
        (``out.robot`` is ``None``); the world metrics always are. The per-robot infos are
        those of the last control period.
        """
        if self.state is None:
            raise RuntimeError("step() called before reset()")
        n = self.task.policy_repeat if periods is None else int(periods)
        reward = None
        for k in range(n):
            self.previous = self.state
            last = k == n - 1
            self.state, self.out = engine.control_period(self.task, self.state, action, info=info and last)
            reward = self.out.reward if reward is None else reward + self.out.reward
            if k == 0 and n > 1 and action is not None:
                action = np.clip(action, -1.0, 1.0)  # checked and counted by the first period
        truncated = self.state.acc[:, K.A_STEPS] >= self.task.max_cycles
        stopped = np.zeros(reward.shape, dtype=bool)
        if self.failure_chance > 0.0:
            self._fail(stopped)
        return StepResult(self.out.obs, reward, truncated, stopped)

    def _fail(self, stopped: np.ndarray) -> None:
        """Stop one active robot per world with chance ``failure_chance``, drawn from the
        world's own generator (one uniform, then the robot if one fails): its role becomes
        ``ROLE_STOPPED`` for the rest of the episode (motors off, a body in the world)."""
        role = self.state.x[..., ROLE]  # the state's own new array: no earlier state shares it
        for w, g in enumerate(self.rngs):  # per world, only with failures on
            if g.random() < self.failure_chance:
                active = np.flatnonzero(role[w] == ROLE_ACTIVE)
                if active.size:
                    i = active[g.integers(active.size)]
                    role[w, i] = ROLE_STOPPED
                    stopped[w, i] = True
                    self.out.world[w, K.W_ACTIVE] -= 1.0  # the infos of this step count it out

    # ------------------------------------------------------------------ readers
    def in_force(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(q_d, q̇_d, cmd)`` that were in force during the last period, each ``(E, N, 2)``.

        At the torque level they were set at the end of the period before; at the velocity
        level by the action at its start.
        """
        st = self.state if self.task.action_level == "velocity" else self.previous
        return st.q_d, st.q_dot_d, st.cmd

    @property
    def steps(self) -> np.ndarray:
        return self.state.steps

    def world_info(self) -> dict[str, np.ndarray]:
        """The running swarm metrics of each world ``(E,)`` (``docs/env.md``)."""
        return self.out.world_info()

    def robot_info(self) -> dict[str, np.ndarray]:
        """The per-robot infos ``(E, N)`` by name (:attr:`info_keys`) of the last period."""
        if self.out is None or self.out.robot is None:
            raise RuntimeError("robot_info(): the last period was stepped with info=False")
        return {k: self.out.robot[..., c] for k, c in zip(self.info_keys, self.info_cols, strict=True)}

    def global_state(self) -> np.ndarray:
        """Global state ``(E, N, len(STATE_COLUMNS))`` float32 for centralised critics.

        Row of robot i: ``x, y [m], β (wrapped) [rad], α̇1, α̇2 [rad/s], e_t1, e_t2 [rad],
        α̇1d, α̇2d [rad/s], u_v [m/s], u_β [rad/s], e_δ [m], ψ [rad]``, then its role
        (0 a member, 1 the leader, 2 stopped, 3 absent: :data:`swarm_env.dynamics.ROLE_ACTIVE` …).
        """
        st, out = self.state, self.out
        cols = [st.x[..., 0:2], wrap_angle(st.x[..., 2:3]), st.q_dot, st.e_t, st.q_dot_d, st.cmd,
                out.e_delta[..., None], out.psi[..., None], st.x[..., ROLE:ROLE + 1]]
        return np.concatenate(cols, axis=-1).astype(np.float32)
