"""The pure control period: ``control_period(task, state, action) -> (state, output)``.

This is the one implementation of a control period, used by :func:`swarm_env.sim.simulate`
(the paper's controller, ``action=None``), by :class:`swarm_env.batched.BatchedSwarm`
(behind the ParallelEnv and the SB3 VecEnv) and by the evaluator. It is a pure function:
the state is a frozen :class:`SwarmState` of arrays (robots, per-robot coefficients,
running metrics, noise keys, contact candidates and the impulses that warm start the next
contact solve, static bodies), and a new state is returned. All of it runs
in one compiled call (:mod:`swarm_env.kernel`).

Randomness: :func:`initial_state` draws world ``w`` from ``rngs[w]``: its initial swarm,
its randomised dynamics, then its noise key (one ``uint64``), in that order. The sensor
noise of every later period is a counter-based function of that key
(:mod:`swarm_env.sensing`), so a period needs no generator and a world of a batch equals
a single world seeded alike.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np

from . import kernel as K
from ._jit import announce_compile
from .contact import CONTACT_TOL, candidate_slots
from .controllers import LEADER_PATHS, path_point
from .dynamics import (
    BODY,
    CMD,
    GRIP,
    POS,
    Q_D,
    QDOT,
    QDOT_D,
    ROLE,
    ROLE_ABSENT,
    ROLE_LEADER,
    STATE_DIM,
    Q,
    check_step,
    pack_coefficients,
)
from .metrics import EDGE_BAND, convergence_tolerance
from .observation import ObsLayout
from .params import check_start_disc
from .sensing import sensing_params, uses_grid
from .threads import ThreadChooser, adaptive_enabled, keep_freed_memory, max_threads, numba_threads

__all__ = [
    "Engine", "SwarmState", "PeriodOutput", "sample_positions", "initial_state", "reset",
    "control_period", "SERIAL_MAX_AGENTS",
]

#: Below this many robots in a call the kernel runs on the calling thread: starting the
#: threads costs more than they give (measured in benchmarks/bench_step.py).
SERIAL_MAX_AGENTS = 512
#: from this many robots in a call the allocator keeps freed memory (swarm_env.threads.keep_freed_memory)
LARGE_CALL_AGENTS = 2048
#: whether the thread count of each threaded call is measured (swarm_env.threads); read at import
ADAPTIVE = adaptive_enabled()
#: Largest |x|, |y| of an initial position [m] (the cell grid sizes itself in floats).
POSITION_LIMIT = 1e7
#: With fewer worlds than this per thread, robots (not worlds) are shared out.
WORLDS_PER_THREAD = 2


@dataclass(frozen=True)
class SwarmState:
    """The state of ``E`` worlds of ``N`` robots (batch first).

    Attributes:
        x: robot state ``(E, N, STATE_DIM)``: pose, wheels, desired wheel angles and
            speeds, the command in force (columns of :mod:`swarm_env.dynamics`).
        coef: per-robot coefficients of eq. (26) ``(E, N, COEF_DIM)`` (randomised at reset).
        acc: running metrics of each world ``(E, len(kernel.ACC_COLUMNS))`` (steps first).
        keys: noise key of each world ``(E,)`` uint64.
        nbr: contact candidates of the next period ``(E, N, 1 + slots)`` int64 (count, then
            indices: a robot of higher index, or ``N + g`` for static body ``g``), found by
            the last period's sensing.
        lam: the impulses of each robot's contact pairs at the last physics step
            ``(E, N, slots, 3)``: rows ``(j, normal, tangential)`` [-, N·s, N·s] in index order,
            ``j = −1`` ending the list; the warm start of the next period's contact solve
            (``docs/model.md`` §5).
        geo: static bodies of each world ``(E, G, 5)``: rows ``(0, x, y, radius, 0)`` for a
            disc, ``(1, x1, y1, x2, y2)`` for a wall segment [m].
    """

    x: np.ndarray
    coef: np.ndarray
    acc: np.ndarray
    keys: np.ndarray
    nbr: np.ndarray
    lam: np.ndarray
    geo: np.ndarray

    @property
    def pos(self) -> np.ndarray:
        """Positions of A ``(E, N, 2)`` [m]."""
        return self.x[..., POS]

    @property
    def beta(self) -> np.ndarray:
        """Headings ``(E, N)`` [rad] (not wrapped)."""
        return self.x[..., 2]

    @property
    def q(self) -> np.ndarray:
        """Wheel angles ``(E, N, 2)`` [rad]."""
        return self.x[..., Q]

    @property
    def q_dot(self) -> np.ndarray:
        """Wheel speeds ``(E, N, 2)`` [rad/s]."""
        return self.x[..., QDOT]

    @property
    def q_d(self) -> np.ndarray:
        """Desired wheel angles ``(E, N, 2)`` [rad]."""
        return self.x[..., Q_D]

    @property
    def q_dot_d(self) -> np.ndarray:
        """Desired wheel speeds of the command in force ``(E, N, 2)`` [rad/s]."""
        return self.x[..., QDOT_D]

    @property
    def cmd(self) -> np.ndarray:
        """The shaped stage-1 command in force ``(u_v [m/s], u_β [rad/s])`` ``(E, N, 2)``."""
        return self.x[..., CMD]

    @property
    def e_t(self) -> np.ndarray:
        """Tracking error ``e_t = q_d − q`` ``(E, N, 2)`` [rad]."""
        return self.q_d - self.q

    @property
    def body_velocity(self) -> np.ndarray:
        """Velocity of A in the robot frame and yaw rate ``(U [m/s], V [m/s], β̇ [rad/s])``
        ``(E, N, 3)``; ``V = 0`` while the wheels grip."""
        return self.x[..., BODY]

    @property
    def gripping(self) -> np.ndarray:
        """Whether both wheels of each robot grip ``(E, N)`` bool."""
        return self.x[..., GRIP] != 0.0

    @property
    def steps(self) -> np.ndarray:
        """Control periods since the reset, per world ``(E,)``."""
        return self.acc[:, K.A_STEPS].astype(np.int64)


@dataclass(frozen=True)
class PeriodOutput:
    """What one period (or a reset) produced, batch first.

    Attributes:
        obs: observations ``(E, N, D)`` float32 (empty ``D = 0`` when not asked for).
        core: reward, e_δ [m] and ψ [rad] of every robot ``(E, N, 3)`` (read them as
            :attr:`reward`, :attr:`e_delta`, :attr:`psi`; the reward is 0 after a reset).
        robot: per-robot quantities ``(E, N, len(kernel.ROBOT_COLUMNS))``, read with
            :meth:`column`; ``None`` when not asked for (``info=False``).
        world: per-world metrics ``(E, len(kernel.WORLD_COLUMNS))``, read with :meth:`world_info`.
    """

    obs: np.ndarray
    core: np.ndarray
    robot: np.ndarray | None
    world: np.ndarray

    def column(self, name: str) -> np.ndarray:
        """One per-robot quantity ``(E, N)`` by its name in :data:`kernel.ROBOT_COLUMNS`."""
        return self.robot[..., K.ROBOT_COLUMNS.index(name)]

    @property
    def reward(self) -> np.ndarray:
        """Rewards ``(E, N)``."""
        return self.core[..., K.C_REWARD]

    @property
    def e_delta(self) -> np.ndarray:
        """The distance error e_δ of eq. (1) ``(E, N)`` [m]."""
        return self.core[..., K.C_E_DELTA]

    @property
    def psi(self) -> np.ndarray:
        """The heading error ψ of eq. (5) ``(E, N)`` [rad]."""
        return self.core[..., K.C_PSI]

    @property
    def u(self) -> np.ndarray:
        """The wheel input applied over the period ``(E, N, 2)`` [N·m] (0 after a reset)."""
        return self.robot[..., K.R_U1:K.R_U2 + 1]

    def world_info(self) -> dict[str, np.ndarray]:
        """The world metrics by name, each ``(E,)``."""
        return {name: self.world[:, c] for c, name in enumerate(K.WORLD_COLUMNS)}


class Engine:
    """The kernel's parameter vectors for one task, built once (``task.engine``).

    Attributes:
        P, I: the float and int parameter vectors of :mod:`swarm_env.kernel`.
        layout: the observation layout.
    """

    def __init__(self, task: Any):
        cfg = task.config
        rob, mo, dpd, pd, sw, sim, rw = (cfg.robot, cfg.robot.motor, cfg.dpd, cfg.pd, cfg.swarm, cfg.sim,
                                         task.reward)
        self.task = task
        self.n = cfg.n
        self.layout = ObsLayout(task)
        P = np.zeros(K.P_DIM)
        P[K.P_DT], P[K.P_R], P[K.P_L], P[K.P_EPS_F] = sim.dt, rob.r, rob.l, rob.eps_f
        P[K.P_V_MAX_VOLT], P[K.P_PERIOD] = mo.V_max, sim.control_period
        ph = cfg.physics
        self.v_bound = fastest_robot(task)
        self.skin = contact_skin(task, self.v_bound)
        cand = rob.diameter + self.skin if ph.contacts else 0.0
        P[K.P_SENSING] = sensing_params(sw.delta, sw.sr, rob.diameter * (1.0 + CONTACT_TOL), task.noise,
                                        EDGE_BAND, cand)
        P[K.P_K_DP], P[K.P_K_DD], P[K.P_LAM], P[K.P_V_MAX] = dpd.k_dp, dpd.k_dd, dpd.lam, dpd.v_max
        P[K.P_WS_MAX], P[K.P_ACC_MAX], P[K.P_EPS_P] = dpd.wheel_speed_max, dpd.accel_max, cfg.eps_p
        P[K.P_EPS_EXIT], P[K.P_BACC_MAX] = dpd.eps_p_exit * cfg.eps_p, dpd.beta_acc_max
        P[K.P_BD_MAX] = cfg.beta_dot_max
        P[K.P_K_P], P[K.P_K_D], P[K.P_ET_MAX] = pd.k_p, pd.k_d, pd.e_t_max
        P[K.P_CONV_TOL] = convergence_tolerance(cfg.eps_p, sw.delta)
        P[K.P_RADIUS], P[K.P_SLOP] = 0.5 * rob.diameter, ph.contact_slop * rob.diameter
        P[K.P_REST], P[K.P_SHELL_MU] = rob.restitution, rob.shell_friction
        P[K.P_W_SPEED], P[K.P_SPEED_SCALE], P[K.P_W_ANGLE] = rw.w_speed, rw.speed_scale, rw.w_angle
        P[K.P_ANGLE_SCALE], P[K.P_W_EFFORT], P[K.P_W_SLIP] = rw.angle_scale, rw.w_effort, rw.w_slip
        P[K.P_FORM_POW], P[K.P_W_EDGES] = rw.formation_power, rw.w_edges
        sc = task.scenario
        P[K.P_LEAD_A], P[K.P_LEAD_OM] = sc.leader_path_size, sc.leader_rate
        P[K.P_LEAD_KX], P[K.P_LEAD_KY], P[K.P_LEAD_KTH] = sc.leader_gains
        P[K.P_LEAD_GAIN] = sc.leader_gain
        P[K.P_GOAL_X], P[K.P_GOAL_Y], P[K.P_GOAL_R] = sc.goal_distance, 0.0, sc.goal_radius
        P[K.P_GOAL_GAIN], P[K.P_GOAL_SAT], P[K.P_GOAL_HOLD] = sc.goal_gain, sc.goal_saturation, sc.goal_hold
        P[K.P_OBS_RANGE], P[K.P_OBS_GAIN] = sc.obstacle_range, sc.obstacle_gain
        P[K.P_OBS_SWIRL] = sc.obstacle_swirl
        P[K.P_W_LEADER], P[K.P_W_GOAL], P[K.P_W_OBSTACLE] = rw.w_leader, rw.w_goal, rw.w_obstacle
        P[K.P_W_FORM], P[K.P_W_COLL], P[K.P_W_ISO], P[K.P_W_ACT] = (rw.w_formation, rw.w_collision,
                                                                    rw.w_isolated, rw.w_action)
        L = self.layout
        I = np.zeros(K.I_DIM, dtype=np.int64)
        I[K.I_SUBSTEPS], I[K.I_K] = sim.substeps, task.k_nearest
        method = cfg.sensing_method
        I[K.I_GRID] = int(uses_grid(method, self.n))
        I[K.I_NOISY] = int(task.noise.active)
        for idx, name in ((K.I_O_ET, "e_t"), (K.I_O_W, "q_dot"), (K.I_O_WD, "q_dot_d"), (K.I_O_CMD, "cmd"),
                          (K.I_O_EV, "e_vec"), (K.I_O_PSI, "psi"), (K.I_O_NB, "neighbours"),
                          (K.I_O_MASK, "neighbour_mask")):
            I[idx] = L.start(name)
        I[K.I_OBS_DIM] = L.size
        I[K.I_INFO] = 1
        I[K.I_CONTACTS] = int(ph.contacts)
        I[K.I_ITERS], I[K.I_PITERS] = ph.contact_iterations, ph.position_iterations
        I[K.I_NAV] = K.NAV_LEADER if sc.has_leader else K.NAV_GOAL if sc.has_goal else K.NAV_LATTICE
        I[K.I_PATH] = LEADER_PATHS.index(sc.leader_path)
        I[K.I_KO] = sc.k_obstacles
        I[K.I_RESIDUAL] = int(task.residual)
        for idx, name in ((K.I_O_LEAD, "leader"), (K.I_O_GOAL, "goal"), (K.I_O_OBS, "obstacles"),
                          (K.I_O_OMASK, "obstacle_mask")):
            I[idx] = L.start(name)
        self.P = P
        self._I = {}
        for observe in (False, True):
            for info in (False, True):
                v = I.copy()
                v[K.I_OBS_DIM] = L.size if observe else 0
                v[K.I_INFO] = int(info)
                self._I[observe, info] = v
        self.I = self._I[True, True]
        self.mode = K.MODE_TORQUE if task.action_level == "torque" else K.MODE_VELOCITY
        self._choosers: dict[tuple[int, int], ThreadChooser] = {}

    def run(self, mode: int, advance: bool, state: SwarmState, action: np.ndarray,
            observe: bool = True, info: bool = True) -> tuple[SwarmState, PeriodOutput]:
        """One compiled call: a period (``advance``) or a reset's sensing and command."""
        E, N = state.x.shape[:2]
        x_out = np.empty_like(state.x)
        acc_out = np.empty_like(state.acc)
        nbr_out = np.empty_like(state.nbr)
        lam_out = np.empty_like(state.lam)
        obs = np.empty((E, N, self.layout.size if observe else 0), dtype=np.float32)
        core = np.empty((E, N, K.CORE_DIM))
        robot = np.empty((E, N, K.ROBOT_DIM) if info else (1, 1, K.ROBOT_DIM))
        world = np.empty((E, K.WORLD_DIM))
        L = self.layout
        args = (mode, advance, state.x, state.coef, action, state.acc, state.keys, state.nbr, state.lam,
                state.geo, self.P, self._I[observe, info], L.entry_scale, L.entry_low, L.entry_high, x_out,
                acc_out, obs, core, robot, world, nbr_out, lam_out)
        allowed, top = numba_threads(), max_threads()
        if E * N >= LARGE_CALL_AGENTS:
            keep_freed_memory()
        if E * N <= SERIAL_MAX_AGENTS or top == 1:
            announce_compile(K.run_serial)
            K.run_serial(*args)
        else:
            # the driver follows the most threads allowed, so that the count the chooser
            # picks (1 included) never compiles another driver (swarm_env.threads)
            drive = K.run_worlds if E >= WORLDS_PER_THREAD * top else K.run_robots
            announce_compile(drive)
            chooser = self._choosers.get((E, N)) if ADAPTIVE else None
            if chooser is None and ADAPTIVE:
                chooser = self._choosers[E, N] = ThreadChooser()
            threads = chooser.count(top) if chooser is not None else top
            chunks = min(E, threads) if drive is K.run_worlds else threads
            if threads != allowed:
                numba.set_num_threads(threads)
            t0 = time.perf_counter()
            try:
                drive(*args, chunks)
            finally:
                if threads != allowed:
                    numba.set_num_threads(allowed)
            if chooser is not None:
                chooser.record(threads, time.perf_counter() - t0)
        new = SwarmState(x=x_out, coef=state.coef, acc=acc_out, keys=state.keys, nbr=nbr_out, lam=lam_out,
                         geo=state.geo)
        return new, PeriodOutput(obs=obs, core=core, robot=robot if info else None, world=world)


_NO_ACTION = np.zeros((1, 1, 2))


def fastest_robot(task: Any) -> float:
    """The largest no-load speed at ``V_max`` (:attr:`Coefficients.no_load_speed`) of any
    robot the task can draw [m/s], exact over the randomisation range.

    Only the motor factor changes it, and not monotonically: the speed peaks inside the
    range where the back-emf damping ``K_D K_M k² / R`` equals the rotor's ``B_k``
    (:meth:`MotorParams.fastest_factor`), so the range's ends are not enough.
    """
    cfg = task.config
    k = cfg.robot.motor.fastest_factor(*task.randomization.bounds("motor"))
    return float(np.max(cfg.robot.coefficients(motor=k).no_load_speed))


def contact_skin(task: Any, v_bound: float) -> float:
    """How much closer than one diameter two robots must be at the start of a period to
    be contact candidates during it [m]: twice the distance a robot at ``v_bound`` covers
    in a period, with a 50 % margin, plus 1 % of the diameter."""
    cfg = task.config
    return 2.0 * 1.5 * v_bound * cfg.sim.control_period + 0.01 * cfg.robot.diameter


def static_bodies(cfg: Any, E: int) -> np.ndarray:
    """The arena's static bodies of ``E`` worlds ``(E, G, 5)`` (``SwarmState.geo``): its four
    walls if ``arena_size`` is set (and contacts are on)."""
    a = cfg.physics.arena_size
    if a is None or not cfg.physics.contacts:
        return np.zeros((E, 0, K.GEO_DIM))
    h = 0.5 * a
    walls = np.array([[K.GEO_WALL, -h, -h, h, -h], [K.GEO_WALL, h, -h, h, h], [K.GEO_WALL, h, h, -h, h],
                      [K.GEO_WALL, -h, h, -h, -h]])
    return np.ascontiguousarray(np.broadcast_to(walls, (E, 4, K.GEO_DIM)))


#: tries per obstacle before a layout attempt gives up
PLACEMENT_TRIES = 2000
#: whole layouts a reset attempts before the placement gives up (it starts again from the
#: first obstacle, drawing on from the same generator, when one obstacle finds no room)
PLACEMENT_RESTARTS = 100
#: seeds of the trial placement at construction (:func:`check_obstacle_layout`)
PLACEMENT_TRIAL_SEEDS = 16


def _start_reach(task: Any) -> float:
    """Radius of the start region that obstacles keep clear of: the start disc grown by one
    diameter [m]."""
    return task.config.swarm.init_radius + task.config.robot.diameter


def _layout_attempt(sc: Any, start_r: float, rng: np.random.Generator) -> tuple[np.ndarray, int]:
    """One sequential placement: the rows and how many obstacles found room (all of them
    when it succeeded)."""
    x0, x1, half = sc.obstacle_field
    r_lo, r_hi = sc.obstacle_radius
    rows = np.zeros((sc.n_obstacles, K.GEO_DIM))
    for k in range(sc.n_obstacles):
        for _ in range(PLACEMENT_TRIES):
            cx, cy = rng.uniform(x0, x1), rng.uniform(-half, half)
            rad = rng.uniform(r_lo, r_hi)
            if math.hypot(cx, cy) - rad - start_r < sc.obstacle_gap:
                continue
            if math.hypot(cx - sc.goal_distance, cy) - rad - sc.goal_radius < sc.obstacle_gap:
                continue
            gaps = np.hypot(rows[:k, 1] - cx, rows[:k, 2] - cy) - rows[:k, 3] - rad
            if k and gaps.min() < sc.obstacle_gap:
                continue
            rows[k] = (K.GEO_DISC, cx, cy, rad, 0.0)
            break
        else:
            return rows, k
    return rows, sc.n_obstacles


def _no_room(sc: Any, placed: int, how: str, start_r: float) -> ValueError:
    return ValueError(
        f"ScenarioParams.n_obstacles = {sc.n_obstacles}: {how} only {placed} obstacle(s) in obstacle_field = "
        f"{sc.obstacle_field} with obstacle_radius = {sc.obstacle_radius} and obstacle_gap = "
        f"{sc.obstacle_gap}, clear of the start disc (init_radius plus a diameter, {start_r:g} m) and of "
        f"the goal region (goal_radius = {sc.goal_radius:g} m at goal_distance = {sc.goal_distance:g} m); "
        "allowed: fewer or smaller obstacles, a smaller gap or a larger field")


def place_obstacles(task: Any, rng: np.random.Generator) -> np.ndarray:
    """Seeded disc obstacles ``(n_obstacles, 5)`` (geo rows ``(0, x, y, radius, 0)``) between
    the start disc and the goal region (``ScenarioParams``).

    Centres are uniform in ``obstacle_field``, radii uniform in ``obstacle_radius``; a
    draw is kept when its free gap to every obstacle so far, to the start disc (the
    initial disc grown by one diameter) and to the goal region is at least
    ``obstacle_gap``, so the swarm always has a way through. An obstacle that finds no
    room in ``PLACEMENT_TRIES`` draws restarts the layout, up to ``PLACEMENT_RESTARTS``
    times; a task whose layout fails the trial of :func:`check_obstacle_layout` is refused
    at construction, so that a reset does not fail.
    """
    sc, start_r = task.scenario, _start_reach(task)
    placed = 0
    for _ in range(PLACEMENT_RESTARTS):
        rows, placed = _layout_attempt(sc, start_r, rng)
        if placed == sc.n_obstacles:
            return rows
    raise _no_room(sc, placed, f"{PLACEMENT_RESTARTS} layouts placed", start_r)  # pragma: no cover


@functools.lru_cache(maxsize=64)
def _trial(sc: Any, start_r: float) -> tuple[int, int]:
    """The first trial seed whose first layout attempt fails and what it placed, or ``(-1, n)``."""
    for seed in range(PLACEMENT_TRIAL_SEEDS):
        _, placed = _layout_attempt(sc, start_r, np.random.default_rng(seed))
        if placed < sc.n_obstacles:
            return seed, placed
    return -1, sc.n_obstacles


def check_obstacle_layout(task: Any) -> None:
    """Refuse, with ``ValueError`` naming the options, an obstacle layout that does not place
    at the first attempt for each of ``PLACEMENT_TRIAL_SEEDS`` fixed seeds.

    If one attempt fails with probability ``p``, a layout passes with probability
    ``(1 − p)^16`` and a reset of it then fails with ``p^100`` (``PLACEMENT_RESTARTS``):
    both together below 1e-20 for any ``p`` (at most at ``p = 100/116``). Called by
    :class:`~swarm_env.config.TaskParams` (cached; a few tens of ms for the default layout).
    """
    sc = task.scenario
    if sc.n_obstacles == 0:
        return
    start_r = _start_reach(task)
    seed, placed = _trial(sc, start_r)
    if seed >= 0:
        raise _no_room(sc, placed, f"a trial placement (seed {seed}) fitted", start_r)


def sample_positions(swarm: Any, diameter: float, rng: np.random.Generator) -> np.ndarray:
    """Uniform positions ``(N, 2)`` in a disc of ``init_radius`` about the origin.

    No two centres are closer than ``init_min_separation`` (default: one diameter):
    conflicting robots are redrawn until none conflict (seeded, deterministic). The
    density bound of :func:`~swarm_env.params.check_start_disc`, checked at construction,
    keeps that to a few hundred rounds.
    """
    from scipy.spatial import cKDTree

    n, radius = swarm.n_robots, swarm.init_radius
    sep = check_start_disc(swarm, diameter)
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
    return p


def initial_state(task: Any, rngs: list[np.random.Generator], positions: np.ndarray | None = None,
                  headings: np.ndarray | None = None,
                  coef_scale: dict[str, Any] | None = None) -> SwarmState:
    """``E = len(rngs)`` worlds at rest; world ``w`` draws from ``rngs[w]``.

    Draw order per world: positions (unless given), headings (unless given), the
    randomised dynamics of the task, the noise key. ``positions`` ``(E, N, 2)`` and
    ``headings`` ``(E, N)`` override the sampling; ``coef_scale`` (factors broadcastable to
    ``(E, N)``) overrides the task's randomisation. Wheels start at angle 0 and speed 0
    with ``q_d = q`` and no command in force.
    """
    cfg = task.config
    E, N = len(rngs), cfg.n
    if E < 1:
        raise ValueError("initial_state: at least one generator (world) is needed")
    if positions is not None:
        positions = np.asarray(positions, dtype=float)
        if positions.shape != (E, N, 2):
            raise ValueError(f"initial positions must have shape {(E, N, 2)}, got {positions.shape}")
    if headings is not None:
        headings = np.asarray(headings, dtype=float)
        if headings.shape != (E, N):
            raise ValueError(f"initial headings must have shape {(E, N)}, got {headings.shape}")
    x = np.zeros((E, N, STATE_DIM))
    keys = np.empty(E, dtype=np.uint64)
    scales: list[dict[str, np.ndarray]] = []
    sc = task.scenario
    obstacles = np.zeros((E, sc.n_obstacles, K.GEO_DIM))
    for w, g in enumerate(rngs):  # reset only, not a hot path
        n_w = N
        if sc.n_robots_min is not None:  # this episode's swarm size, drawn first
            n_w = int(g.integers(sc.n_robots_min, N + 1))
            x[w, n_w:, ROLE] = ROLE_ABSENT
        drawn = positions is None
        if drawn:
            swarm = cfg.swarm if n_w == N else dataclasses.replace(cfg.swarm, n_robots=n_w)
            p = sample_positions(swarm, cfg.robot.diameter, g)
            if sc.has_leader:  # the robot nearest the path's start leads
                lead = int(np.argmin(np.hypot(p[:, 0], p[:, 1])))
                p[[0, lead]] = p[[lead, 0]]
            x[w, :n_w, 0:2] = p
        else:
            x[w, :, 0:2] = positions[w]
        x[w, :, 2] = g.uniform(-np.pi, np.pi, size=N) if headings is None else headings[w]
        if sc.has_leader:
            x[w, 0, ROLE] = ROLE_LEADER
            if headings is None:  # along its path
                _, _, dx, dy, _, _ = path_point(0.0, LEADER_PATHS.index(sc.leader_path), sc.leader_path_size,
                                                sc.leader_rate)
                x[w, 0, 2] = math.atan2(dy, dx)
        scales.append(task.randomization.sample(g, N))
        keys[w] = g.integers(0, 2**63, dtype=np.uint64)
        if sc.n_obstacles:
            obstacles[w] = place_obstacles(task, g)
    if not np.all(np.isfinite(x)):
        raise ValueError("initial positions and headings must be finite")
    if np.abs(x[..., 0:2]).max() > POSITION_LIMIT:
        raise ValueError(f"initial positions must lie within ±{POSITION_LIMIT:g} m of the origin")
    if coef_scale is not None:
        coef = cfg.coefficients(**coef_scale)
    elif scales[0]:
        coef = cfg.coefficients(**{k: np.stack([s[k] for s in scales]) for k in scales[0]})
    else:
        coef = cfg.coefficients()
    check_step(coef, cfg.sim.dt, where="the robots drawn")
    fastest = float(np.max(coef.no_load_speed))
    if fastest > task.engine.v_bound * (1.0 + 1e-9):
        raise ValueError(
            f"coef_scale gives robots a no-load speed of {fastest:.3g} m/s, above the "
            f"{task.engine.v_bound:.3g} m/s that the contact candidates of this task allow for; "
            "draw such robots through the task's Randomization (its motor range sizes the contact skin)"
        )
    x[..., GRIP] = 1.0
    acc = np.zeros((E, K.ACC_DIM))
    acc[:, K.A_MIN_DIST] = np.inf
    acc[:, K.A_CONVERGED] = np.nan
    acc[:, K.A_ARRIVED] = np.nan
    acc[:, K.A_CLEARANCE] = np.inf
    geo = np.ascontiguousarray(np.concatenate([static_bodies(cfg, E), obstacles], axis=1))
    slots = candidate_slots(cfg.robot.diameter, task.engine.skin, geo.shape[1])
    nbr = np.zeros((E, N, 1 + slots), dtype=np.int64)
    lam = np.zeros((E, N, slots, K.LAM_DIM))
    lam[..., 0, K.L_J] = -1.0  # no impulses carried into the first period
    return SwarmState(x=x, coef=pack_coefficients(coef, (E, N)), acc=acc, keys=keys, nbr=nbr, lam=lam,
                      geo=geo)


def reset(task: Any, state: SwarmState, *, reference: bool = False, observe: bool = True,
          info: bool = True) -> tuple[SwarmState, PeriodOutput]:
    """Sense the initial swarm and, at the torque level or for the reference controller,
    set the first DPD command; returns the state and the first observations."""
    eng = task.engine
    mode = K.MODE_REFERENCE if reference else eng.mode
    return eng.run(mode, False, state, _NO_ACTION, observe, info)


def control_period(task: Any, state: SwarmState, action: np.ndarray | None = None, *, observe: bool = True,
                   info: bool = True) -> tuple[SwarmState, PeriodOutput]:
    """Advance every world by one control period (the module docstring).

    Args:
        task: the :class:`~swarm_env.config.TaskParams`.
        state: the state before the period.
        action: ``(E, N, 2)`` in the task's action level (finite; entries outside
            ``[-1, 1]`` are clipped and counted), or ``None`` for the paper's controller
            (DPD and PD inside, the reference of :func:`swarm_env.sim.simulate`).
        observe: write observations (skip them for the simulator).
        info: write the per-robot infos ``output.robot`` (skip them in training).
    """
    eng = task.engine
    if action is None:
        return eng.run(K.MODE_REFERENCE, True, state, _NO_ACTION, observe, info)
    a = np.asarray(action)
    if a.dtype.kind not in "fiu":  # bools and strings are refused, not converted
        raise TypeError(f"actions must be numeric, got dtype {a.dtype}")
    a = a.astype(np.float64, copy=False)
    E, N = state.x.shape[:2]
    if a.shape != (E, N, 2):
        raise ValueError(f"actions must have shape {(E, N, 2)}, got {a.shape}")
    if not math.isfinite(a.sum()) and not np.isfinite(a).all():  # one call when all is well
        w, i = np.argwhere(~np.all(np.isfinite(a), axis=-1))[0]
        raise ValueError(f"action of robot_{i} (world {w}) is not finite: {a[w, i].tolist()}")
    return eng.run(eng.mode, True, state, np.ascontiguousarray(a), observe, info)
