"""The PettingZoo ParallelEnv: one swarm world, one agent per robot.

``swarm_env.parallel_env(**options)`` builds it, ``swarm_env.env(**options)`` gives the AEC
view through PettingZoo's conversion; both are registered in PettingZoo's registry as
``swarm_env/Formation-v0`` and ``swarm_env/Aggregation-v0`` (see :func:`register_envs`).
The environment is a thin shell over :class:`swarm_env.batched.BatchedSwarm` with one
world: it owns the generator and converts dicts to arrays at its edges. The options are
those of :func:`swarm_env.config.make_task`.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from .batched import STATE_COLUMNS, BatchedSwarm
from .config import _flag, make_task

__all__ = ["SwarmParallelEnv", "UNDEFINED", "INFO_MODES", "info_keys", "parallel_env", "env", "raw_env",
           "register_envs"]

#: the value of a metric that is undefined (no edges yet, not converged, no robot within
#: reach) in the flat infos and in JSON: every such metric is non-negative when defined
UNDEFINED = -1.0
#: what each agent's info dict holds (``SwarmParallelEnv(infos=...)``)
INFO_MODES = ("robot", "full")
_NO_SWARM = np.zeros(0)


def info_keys(robot_keys: tuple[str, ...]) -> tuple[str, ...]:
    """The flat info keys: the robot's ``robot_keys``, then ``swarm_<metric>`` for each of
    :data:`swarm_env.kernel.WORLD_COLUMNS`."""
    from .kernel import WORLD_COLUMNS

    return tuple(robot_keys) + tuple(f"swarm_{k}" for k in WORLD_COLUMNS)

_NUMERIC = frozenset(np.dtype(t) for t in ("float16", "float32", "float64", "int8", "int16", "int32", "int64",
                                           "uint8", "uint16", "uint32", "uint64"))


class SwarmParallelEnv(ParallelEnv):
    """A swarm of differential-drive robots under the paper's DPD + PD controller, where
    a learned policy replaces one stage.

    Agents are ``robot_0 … robot_{N-1}``, all acting every policy period; in "leader" robot
    0 is the scripted leader and not an agent. With ``n_robots = (lo, hi)``,
    ``possible_agents`` holds ``hi`` robots and each reset draws the ``agents``; with
    ``failure_rate`` a robot that fails is terminated, leaves ``agents`` and stays in the
    world as an obstacle (PettingZoo's semantics). With ``black_death=True`` every possible
    agent stays in ``agents`` for the whole episode instead, and those that are not acting
    are masked (below): the one way to train on changing sizes with wrappers that need a
    fixed set of agents (TorchRL, SuperSuit's vector envs).

    Keyword options (units SI; defaults in brackets):

    - ``scenario`` ["formation"]: preset of section 3, "formation" (N = 21, δ = 1.5 m,
      SR = 1.2 δ, start in a 1.5 m disc) or "aggregation" (δ = 0.15 m, SR = 3 m,
      start in a 2 m disc); or of the paper's future work (``docs/env.md``, Scenarios):
      "leader" (21 robots, δ = 1 m, robot 0 a scripted leader) or "obstacles" (12 robots,
      δ = 0.5 m, seeded disc obstacles before a goal region).
    - the scenario's fields of :class:`~swarm_env.config.ScenarioParams`: ``leader_path``
      ["lemniscate"], ``leader_path_size`` [5 m], ``leader_speed`` [0.08 m/s],
      ``leader_gain`` [1], ``leader_gains``; ``goal_distance`` [9 m], ``goal_radius``
      [1.5 m], ``goal_gain``, ``goal_saturation``, ``goal_hold``; ``n_obstacles`` [6 in
      "obstacles"], ``obstacle_radius``, ``obstacle_gap``, ``obstacle_field``,
      ``obstacle_range``, ``obstacle_gain``, ``obstacle_swirl``, ``k_obstacles`` [3 in
      "obstacles"]; ``failure_rate`` [0 robots/min].
    - ``n_robots`` (a number, or a range ``(lo, hi)`` drawn at each reset), ``delta`` [m],
      ``sensing_range`` [m], ``allow_any_range``,
      ``init_radius`` [m], ``init_min_separation`` [m]: override the preset
      (:class:`~swarm_env.params.SwarmParams`). Changing ``delta`` in "formation" keeps
      ``SR = 1.2 δ`` unless ``sensing_range`` is given.
    - ``action_level`` ["torque"]: "torque" (the action is the normalised armature
      voltage ``V/V_max`` of both wheels, in [-1, 1]²; the DPD runs inside and the policy
      replaces the PD) or "velocity" (the action is ``(u_v/v_max, u_β/β̇_max)`` in [-1, 1]²;
      the policy replaces the DPD and the PD runs inside).
    - ``episode_seconds`` [30 s; 60 s in "leader" and "obstacles"] or ``max_cycles``
      [None]: episode length; the episode is truncated after ``max_cycles`` control
      periods (only a failed robot terminates).
    - ``control_period`` [0.01 s], ``dt`` [0.005 s, at least 1e-4 s]: policy period and
      physics step (:class:`~swarm_env.params.SimParams`).
    - ``policy_period`` [None s: the control period]: the policy acts every policy period,
      a whole number of control periods, and its action is held in between while the
      stages inside run every control period (e.g. 0.1 s: a 10 Hz policy over the 100 Hz
      PD). One env step is one policy period; its reward is the sum over its control
      periods, and its per-robot infos are those of its last control period.
    - ``k_nearest`` [6]: neighbours in each observation.
    - ``range_noise`` [0 m], ``bearing_noise`` [0 rad]: Gaussian sensor noise (std);
      ``dropout`` [0]: probability of missing one neighbour in one period
      (:class:`~swarm_env.config.SensorNoise`).
    - ``randomize`` [None]: per-reset randomisation of each robot's dynamics, a dict of
      ± fractions or ``(lo, hi)`` factor ranges for ``mass``, ``inertia``, ``friction``,
      ``motor``, ``traction`` (μ) (:class:`~swarm_env.config.Randomization`), e.g.
      ``{"mass": 0.3, "friction": (0.5, 2.0), "motor": 0.2}``.
    - ``contacts`` [True]: robots are solid discs that touch, push and slide (False: they
      pass through each other, the paper's model); ``traction`` [True]: each wheel grips
      only up to ``μ N`` (False: perfect grip); ``mu`` [0.8]: wheel–floor friction
      coefficient; ``arena_size`` [None m]: side of a square arena of walls;
      ``contact_iterations`` [16], ``position_iterations`` [4], ``contact_slop`` [0.002 of
      the diameter]: the contact solver (:class:`~swarm_env.params.PhysicsParams`).
    - ``paper_model`` [False]: the paper's model exactly, contacts and traction off and the
      DPD without our hysteresis and angular ramp (``eps_p_exit = 1``, ``beta_acc_max =
      inf``; :data:`~swarm_env.config.PAPER_MODEL`); an option that contradicts it raises.
    - ``reward`` [None]: weights overriding :class:`~swarm_env.config.RewardParams`.
    - ``robot``, ``dpd``, ``pd``: parameter objects (or dicts for ``dpd`` and ``pd``).
    - ``sensing_method`` ["auto"]: "all_pairs", "grid" (a cell grid, for large swarms) or
      "auto" (all pairs up to 64 robots).
    - ``render_mode`` [None]: "rgb_array" or "human".
    - ``infos`` ["robot"]: each agent's info dict holds that robot's own quantities
      (``env.info_keys``); "full" adds the swarm's running metrics as
      ``swarm_<metric>`` (the same in every agent's dict), which :meth:`swarm_metrics` also
      gives once per step.
    - ``black_death`` [False]: keep every possible agent in ``agents`` from reset to the
      episode's end (PettingZoo's "black death", done inside the env): a robot absent from
      the draw (``n_robots = (lo, hi)``) or failed (``failure_rate``) observes zeros, earns
      0, is not terminated (the episode ends for all agents at once: truncated at the time
      limit, or terminated when no robot is left acting), and its action, still required,
      is ignored; each agent's info holds ``active`` (1.0 while the robot
      acts, 0.0 from the step at which it failed or for a whole episode it is absent), the
      mask a learner uses. The present robots observe and earn bit for bit what they do
      without the option; a failing robot's last observation (of the step it failed) is
      its real one, as without the option.

    ``reset(seed, options)``: ``options`` may hold ``positions`` ``(N, 2)`` and
    ``headings`` ``(N,)`` to start every policy from the same swarm.
    """

    metadata = {
        "name": "swarm_formation_v0",
        "render_modes": ["rgb_array", "human"],
        "render_fps": 25,
        "is_parallelizable": True,
    }

    def __init__(self, render_mode: str | None = None, infos: str = "robot", black_death: bool = False,
                 **options: Any):
        if not isinstance(infos, str) or infos not in INFO_MODES:
            raise ValueError(f"infos = {infos!r}; allowed {list(INFO_MODES)}")
        _flag("swarm_env", "black_death", black_death)
        self.task = make_task(**options)
        #: every possible agent stays an agent all episode; absent and failed robots masked
        self.black_death = black_death
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode = {render_mode!r}; allowed {self.metadata['render_modes']}")
        #: "robot": each agent's info holds its own quantities; "full": and the swarm's
        #: running metrics ``swarm_<metric>`` (the same in every agent's dict)
        self.infos = infos
        self.metadata = dict(self.metadata)
        self.metadata["name"] = f"swarm_{options.get('scenario', 'formation')}_v0"
        self.render_mode = render_mode
        self.options = dict(options)
        self.world = BatchedSwarm(self.task, 1)

        #: the keys of every agent's info dict, the same at reset and at every step: the
        #: robot's own quantities (with ``black_death``, ``active`` last), then the swarm's
        #: running metrics prefixed ``swarm_``
        own_keys = tuple(self.world.info_keys) + (("active",) if black_death else ())
        self.info_keys: tuple[str, ...] = info_keys(own_keys) if infos == "full" else own_keys
        # the hot path builds each agent's dict as a copy of one dict that already holds the
        # swarm's part (a copy of a dict is one C-level clone), then stores the robot's own
        # values under constant keys: about half the time of a dict display and an update
        n_own = len(own_keys)
        stores = "".join(f"        d[{k!r}] = row[{c}]\n" for c, k in enumerate(own_keys))
        base = ", ".join([f"{k!r}: None" for k in self.info_keys[:n_own]]
                         + [f"{k!r}: s[{c}]" for c, k in enumerate(self.info_keys[n_own:])])
        own = ", ".join(f"{k!r}: row[{c}]" for c, k in enumerate(own_keys))
        code = (f"def fill(s, rows):\n    base = {{{base}}}\n    out = []\n    for row in rows:\n"
                f"        d = base.copy()\n{stores}        out.append(d)\n    return out\n"
                if infos == "full" else  # the robot's own keys alone: one dict display each
                f"def fill(s, rows):\n    return [{{{own}}} for row in rows]\n")
        namespace: dict[str, Any] = {}
        exec(compile(code, "<swarm_env infos>", "exec"), namespace)  # noqa: S102
        self._fill_infos = namespace["fill"]
        self.layout = self.world.layout
        n = self.task.config.n
        sc = self.task.scenario
        #: the robots that can be agents: all but the scripted leader (robot 0 in "leader")
        self._rows = np.arange(1 if sc.has_leader else 0, n)
        self.possible_agents = [f"robot_{i}" for i in self._rows]
        self.agents: list[str] = []
        self._index = {a: i for a, i in zip(self.possible_agents, self._rows, strict=True)}
        self._agent_set = frozenset(self.possible_agents)
        self._all = False  # whether every possible agent is an agent now (the fast path)
        self._finished: set[str] = set()
        self._masked = np.zeros(0, dtype=bool)  # black death: the possible agents' rows not acting now
        self._obs_space = spaces.Box(self.layout.low, self.layout.high, dtype=np.float32)
        self._act_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.state_space = spaces.Box(-np.inf, np.inf, shape=(n, len(STATE_COLUMNS)), dtype=np.float32)
        self.np_random, self.np_random_seed = seeding.np_random(None)
        self._renderer = None

    @property
    def max_cycles(self) -> int:
        """Episode length in control periods."""
        return self.task.max_cycles

    @max_cycles.setter
    def max_cycles(self, value: int) -> None:
        import dataclasses

        self.task = dataclasses.replace(self.task, max_cycles=int(value))
        self.world.task = self.task

    def observation_space(self, agent: str) -> spaces.Box:
        """The same Box object for every robot and every call (PettingZoo checks ``is``)."""
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Box:
        """The same Box object for every robot and every call."""
        return self._act_space

    # --------------------------------------------------------------- PettingZoo API
    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            self.np_random, self.np_random_seed = seeding.np_random(seed)
        positions = headings = None
        options = options or {}
        unknown = set(options) - {"positions", "headings"}
        if unknown:
            warnings.warn(f"reset: ignoring unknown option(s) {sorted(unknown)}; "
                          "known: 'positions', 'headings'", stacklevel=2)
        if "positions" in options:
            positions = np.asarray(options["positions"], dtype=float)[None]
        if "headings" in options:
            headings = np.asarray(options["headings"], dtype=float)[None]
        obs = self.world.reset([self.np_random], positions, headings)
        members = self.world.members()[0]
        if self.black_death:
            self.agents = list(self.possible_agents)
            self._masked = ~members
        else:
            self.agents = [a for a, i in zip(self.possible_agents, self._rows, strict=True) if members[i]]
        self._all = len(self.agents) == len(self.possible_agents)
        self._finished: set[str] = set()  # agents terminated this episode: their actions are ignored
        if self._renderer is not None:
            self._renderer.reset()
        self._record_frame()
        return self._obs_dict(obs[0]), self._info_dict()

    def step(self, actions: dict[str, Any]):
        if not self.agents:
            raise RuntimeError("step() called on a finished episode; call reset() first")
        if not isinstance(actions, dict):
            raise TypeError(f"actions must be a dict agent -> action, got {type(actions).__name__}")
        agents = self.agents
        if actions.keys() != (self._agent_set if self._all else set(agents)):  # one C-level comparison
            # actions of agents that have finished (a policy keyed on the last observations
            # holds them) are ignored; a missing agent or an unknown name is an error
            live = set(agents)
            missing = [a for a in agents if a not in actions]
            extra = [a for a in actions if a not in live and a not in self._finished]
            if missing or extra:
                raise ValueError(f"actions: missing agents {missing}, unknown agents or agents not in this "
                                 f"episode {extra}")
        a = self._action_array(agents, [actions[agent] for agent in agents])
        if self.black_death and self._masked.any():  # ignored, as a non-agent's is without the option
            a = np.where(self._masked[:, None], 0.0, a)
        res = self.world.step(a[None])
        obs = self._obs_dict(res.obs[0])
        rewards = self._values(res.reward[0])
        trunc = bool(res.truncated[0])
        stopped = res.stopped[0]
        any_stopped = bool(stopped.any())
        terminations = dict.fromkeys(agents, False)
        for agent in agents if any_stopped else ():
            if stopped[self._index[agent]]:
                terminations[agent] = True
        truncations = dict.fromkeys(agents, trunc)
        if self.black_death:  # a failed robot stays an agent, masked, until every robot has failed
            if any_stopped:
                self._masked = self._masked | stopped
            ended = any_stopped and self._masked[self._rows].all()
            terminations = dict.fromkeys(agents, bool(ended and not trunc))
        infos = self._info_dict()
        if trunc or (self.black_death and any(terminations.values())):
            self.agents = []
        elif any_stopped and not self.black_death:
            self.agents = [agent for agent in agents if not terminations[agent]]
            self._finished.update(a for a, t in terminations.items() if t)
            self._all = False
        self._record_frame()
        if self.render_mode == "human":
            self.render()
        return obs, rewards, terminations, truncations, infos

    def state(self) -> np.ndarray:
        """Global state ``(N, 14)`` float32; row i begins with ``x, y, β`` of robot i and ends
        with its role (0 a member, 1 the leader, 2 stopped, 3 absent).

        Columns: :data:`swarm_env.batched.STATE_COLUMNS`.
        """
        if self.world.state is None:
            raise RuntimeError("state() called before reset()")
        return self.world.global_state()[0]

    def render(self):
        if self.render_mode is None:
            warnings.warn("render() called without a render_mode; pass render_mode='rgb_array'",
                          stacklevel=2)
            return None
        if self.world.state is None:
            raise RuntimeError("render() called before reset()")
        frame = self._get_renderer().frame()
        if self.render_mode == "rgb_array":
            return frame
        self._get_renderer().show(frame)
        return None

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ------------------------------------------------------------------ helpers
    def _action_array(self, agents: list[str], acts: list[Any]) -> np.ndarray:
        """The actions as one ``(N, 2)`` float64 array (zeros for the robots that are not
        agents: the kernel does not read theirs); one numpy call when they are well formed."""
        numeric = _NUMERIC
        for agent, act in zip(agents, acts, strict=True):
            if getattr(act, "dtype", None) not in numeric and np.asarray(act).dtype.kind not in "fiu":
                raise TypeError(f"action of {agent} is not numeric: {act!r}")  # bools, strings: refused
        try:
            a = np.asarray(acts)
        except (TypeError, ValueError):  # ragged
            a = None
        if a is None or a.shape != (len(acts), 2) or a.dtype.kind not in "fiu":  # find the culprit
            for agent, act in zip(agents, acts, strict=True):
                v = np.asarray(act)
                if v.dtype.kind not in "fiu":  # bools and strings are refused, not converted
                    raise TypeError(f"action of {agent} is not numeric: {act!r} (dtype {v.dtype})")
                if v.shape != (2,):
                    raise ValueError(f"action of {agent} must have shape (2,), got {v.shape}")
        a = a.astype(np.float64)
        if self._all and self._rows.size == self.task.config.n:
            return a
        full = np.zeros((self.task.config.n, 2))
        full[[self._index[agent] for agent in agents]] = a
        return full

    def _obs_dict(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        if self._all:
            return dict(zip(self.possible_agents, obs[self._rows[0]:], strict=True))
        return {agent: obs[self._index[agent]] for agent in self.agents}

    def _values(self, v: np.ndarray) -> dict[str, float]:
        if self._all:
            return dict(zip(self.possible_agents, v[self._rows[0]:].tolist(), strict=True))
        return {agent: float(v[self._index[agent]]) for agent in self.agents}

    def _swarm_values(self) -> np.ndarray:
        world = self.world.out.world[0]
        if not np.isfinite(world).all():
            world = np.where(np.isfinite(world), world, UNDEFINED)
        return world

    def swarm_metrics(self) -> dict[str, float]:
        """The swarm's running metrics of the last reset or step (``docs/model.md`` §4), by
        name without the ``swarm_`` prefix; an undefined one is :data:`UNDEFINED`. The same
        values that ``infos="full"`` puts in every agent's info."""
        from .kernel import WORLD_COLUMNS

        if self.world.out is None:
            raise RuntimeError("swarm_metrics() before reset()")
        return dict(zip(WORLD_COLUMNS, self._swarm_values().tolist(), strict=True))

    def _info_dict(self) -> dict[str, dict[str, float]]:
        # flat and numeric, the same keys at reset and at every step; an undefined metric
        # (NaN: not converged yet, no edges; inf: no robot within reach) is UNDEFINED = -1.0
        w = self.world
        world = self._swarm_values() if self.infos == "full" else _NO_SWARM
        # one tolist() for all robots and quantities, then per agent a copy of one dict that
        # holds the swarm's part and the stores of its own values (the robot's keys first)
        robot = w.out.robot[0, :, :w.info_width]
        if self.black_death:  # the mask as the last of the robot's own columns
            robot = np.concatenate([robot, (~self._masked)[:, None].astype(robot.dtype)], axis=1)
        rows = robot[self._rows[0]:] if self._all else robot[[self._index[a] for a in self.agents]]
        return dict(zip(self.agents, self._fill_infos(world.tolist(), rows.tolist()), strict=True))

    def _get_renderer(self):
        if self._renderer is None:
            from .render import SwarmRenderer

            # the task: the goal region and the leader's path; record: roles and static bodies
            self._renderer = SwarmRenderer(self.task, human=self.render_mode == "human")
            self._record_frame()
        return self._renderer

    def _record_frame(self) -> None:
        if self.render_mode is not None:
            from .dynamics import ROLE

            st = self.world.state
            self._get_renderer().record(st.pos[0], st.beta[0], roles=st.x[0, :, ROLE], geo=st.geo[0])


def parallel_env(**options: Any) -> SwarmParallelEnv:
    """The ParallelEnv; see :class:`SwarmParallelEnv` for the options."""
    return SwarmParallelEnv(**options)


def raw_env(**options: Any):
    """The AEC view of :func:`parallel_env` through PettingZoo's conversion."""
    from pettingzoo.utils.conversions import parallel_to_aec

    return parallel_to_aec(parallel_env(**options))


def env(**options: Any):
    """The AEC view: :func:`raw_env` (``parallel_to_aec`` already adds PettingZoo's
    order-enforcing wrapper)."""
    return raw_env(**options)


ENV_IDS = {
    "swarm_env/Formation-v0": {"scenario": "formation"},
    "swarm_env/Aggregation-v0": {"scenario": "aggregation"},
    "swarm_env/Leader-v0": {"scenario": "leader"},
    "swarm_env/Obstacles-v0": {"scenario": "obstacles"},
}


def register_envs() -> None:
    """Register the scenarios in PettingZoo's registry (both the parallel and AEC views)."""
    try:
        from pettingzoo.env_registry import registration as reg
    except ImportError:  # pragma: no cover - pettingzoo < 1.27 has no registry
        return
    for env_id, kw in ENV_IDS.items():
        if env_id not in reg.parallel_registry:
            reg.register("parallel", env_id, "swarm_env.parallel:parallel_env", kwargs=dict(kw))
        if env_id not in reg.aec_registry:
            reg.register("aec", env_id, "swarm_env.parallel:env", kwargs=dict(kw))
