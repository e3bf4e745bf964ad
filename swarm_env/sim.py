"""Run the paper's controller on the full dynamics and record a trajectory.

:func:`simulate` advances the pure :func:`swarm_env.engine.control_period` with the
paper's controller inside (``action=None``), the same compiled period the environments run;
:class:`Trajectory` holds what it recorded, one sample per control period including the
initial one, and saves to / loads from ``.npz``.
"""

from __future__ import annotations

import dataclasses
import errno
import json
import zipfile
import zlib
from collections.abc import Callable
from dataclasses import MISSING, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from . import engine
from . import kernel as K
from .config import Randomization, SwarmConfig, TaskParams
from .dynamics import BODY, PHYS, wheel_to_body
from .engine import SwarmState

__all__ = ["Trajectory", "simulate", "simulate_batch", "new_record", "trajectories_from_record",
           "ScenarioTrajectory", "simulate_task"]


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
    body          (T, N, 3)      velocity of A in the robot frame (U, V) [m/s] and yaw
                                 rate [rad/s]; V ≠ 0 only while a wheel slips
    slip          (T, N)         share of the wheel-substeps that slipped over the next
                                 period [-]
    slip_speed    (T, N)         fastest wheel slip over the next period [m/s]
    contact_force (T, N)         largest contact force on the robot over it [N]
    overlap       (T, N)         deepest overlap with another body over it [m]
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
    body: np.ndarray | None = None
    slip: np.ndarray | None = None
    slip_speed: np.ndarray | None = None
    contact_force: np.ndarray | None = None
    overlap: np.ndarray | None = None

    @property
    def n_robots(self) -> int:
        return self.x.shape[1]

    @property
    def pos(self) -> np.ndarray:
        """Positions ``(T, N, 2)`` [m]."""
        return np.stack([self.x, self.y], axis=-1)

    @property
    def v_a(self) -> np.ndarray:
        """Forward speed of A ``(T, N)`` [m/s] (from the wheels where no body velocity was recorded)."""
        if self.body is not None:
            return self.body[..., 0]
        return wheel_to_body(self.q_dot, self.config["robot"]["r"], self.config["robot"]["l"])[0]

    @property
    def beta_dot(self) -> np.ndarray:
        """Yaw rate ``(T, N)`` [rad/s] (from the wheels where no body velocity was recorded)."""
        if self.body is not None:
            return self.body[..., 2]
        return wheel_to_body(self.q_dot, self.config["robot"]["r"], self.config["robot"]["l"])[1]

    @property
    def swarm_config(self) -> SwarmConfig:
        return SwarmConfig.from_dict(self.config)

    def save(self, path: str | Path) -> Path:
        """Write a compressed ``.npz`` with the named arrays and ``config`` as JSON."""
        path = Path(path)
        arrays = {f.name: getattr(self, f.name) for f in fields(self)
                  if f.name != "config" and getattr(self, f.name) is not None}
        np.savez_compressed(path, config=np.array(json.dumps(self.config)), **arrays)
        return path

    @classmethod
    def load(cls, path: str | Path) -> Trajectory:
        """Read a trajectory written by :meth:`save`, checking it whole.

        Raises ``FileNotFoundError`` for a missing file and ``ValueError`` naming the file
        (and the array) for anything that is not such a trajectory: a file that is not an
        ``.npz`` archive, a truncated or corrupt one, a missing array, an array of the wrong
        dtype or shape (every array has the ``T`` samples of ``t`` and the ``N`` robots of
        the config, layout in the class docstring), a ``t`` that is not finite and
        increasing, or a config that :meth:`SwarmConfig.from_dict` refuses. Arrays of other
        names are ignored.
        """
        path = Path(path)
        if not path.exists():
            raise FileNotFoundError(errno.ENOENT, "no such trajectory file", str(path))
        if not path.is_file():
            raise ValueError(f"{path}: not a file, so not a trajectory .npz archive")
        with open(path, "rb") as fh:
            head = fh.read(8)
        if not head.startswith(b"PK"):  # a text file, a pickle, a single .npy array, an empty file
            raise ValueError(f"{path}: not a trajectory .npz archive; it begins {head!r}, not with a zip "
                             "file's b'PK'")
        try:
            z = np.load(path, allow_pickle=False)
        except (ValueError, OSError, EOFError, zipfile.BadZipFile) as exc:
            raise ValueError(f"{path}: not a readable .npz archive, truncated or corrupt "
                             f"({type(exc).__name__}: {exc})") from exc
        with z:
            arrays = {name: _read_array(path, z, name) for name in z.files if name in _KNOWN}
        if "config" not in arrays:
            raise ValueError(f"{path}: array 'config' is missing (the SwarmConfig as JSON)")
        config = _read_config(path, arrays.pop("config"))
        kw = _check_arrays(path, arrays, config.n)
        return cls(config=config.to_dict(), **kw)


RECORDED = [
    ("s", (7,), float), ("q_d", (2,), float), ("q_dot_d", (2,), float), ("cmd", (2,), float),
    ("u", (2,), float), ("e_delta", (), float), ("psi", (), float), ("n_neighbours", (), int),
    ("clipped", (), bool), ("body", (3,), float), ("slip", (), float), ("slip_speed", (), float),
    ("contact_force", (), float), ("overlap", (), float),
]
_AFTER = (("slip", K.R_SLIP), ("slip_speed", K.R_SLIP_SPEED), ("contact_force", K.R_FORCE),
          ("overlap", K.R_OVERLAP))


#: Trailing shape after ``(T, N)`` and dtype kinds of each array of a :class:`Trajectory`
#: but ``t``: the recorded quantities, with the state ``s`` split into pose and wheels.
_LAYOUT: dict[str, tuple[tuple[int, ...], str]] = {
    "x": ((), "f"), "y": ((), "f"), "beta": ((), "f"), "q": ((2,), "f"), "q_dot": ((2,), "f"),
    **{name: (tail, "iu" if dt is int else np.dtype(dt).kind) for name, tail, dt in RECORDED if name != "s"},
}
#: Arrays a trajectory may lack (one recorded without bodies); the body records of
#: :func:`swarm_env.metrics.body_metrics` come all together or not at all.
_OPTIONAL = tuple(f.name for f in fields(Trajectory) if f.default is not MISSING)
_TOGETHER = tuple(name for name, _ in _AFTER)
_KNOWN = frozenset(("config", "t", *_LAYOUT))


def _read_array(path: Path, z: Any, name: str) -> np.ndarray:
    """Member ``name`` of an open ``.npz``, or a ``ValueError`` naming the file and it."""
    try:
        a = z[name]
    except (ValueError, OSError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
        raise ValueError(f"{path}: array {name!r} cannot be read; the archive is truncated or corrupt, "
                         f"or the array holds Python objects ({type(exc).__name__}: {exc})") from exc
    if not isinstance(a, np.ndarray):  # numpy hands back the raw bytes of a member that is no .npy
        raise ValueError(f"{path}: array {name!r} cannot be read; its member is not .npy data")
    return a


def _read_config(path: Path, raw: np.ndarray) -> SwarmConfig:
    """The :class:`SwarmConfig` saved as JSON in a 0-d string array, validated."""
    if raw.shape != () or raw.dtype.kind != "U":
        raise ValueError(f"{path}: array 'config' must be a JSON string, got dtype {raw.dtype} "
                         f"shape {raw.shape}")
    try:
        d = json.loads(str(raw))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: array 'config' is not valid JSON ({exc})") from exc
    if not isinstance(d, dict):
        raise ValueError(f"{path}: array 'config' must hold a JSON object, got {type(d).__name__}")
    try:  # every value is checked there: NaN anywhere, inf where not allowed, wrong types, unknown keys
        return SwarmConfig.from_dict(d)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{path}: array 'config' is not a valid SwarmConfig: {exc}") from exc


def _check_arrays(path: Path, arrays: dict[str, np.ndarray], n: int) -> dict[str, np.ndarray]:
    """The trajectory's arrays from ``arrays``, each checked against ``t`` and the ``n`` robots."""
    if "t" not in arrays:
        raise ValueError(f"{path}: array 't' is missing")
    t = arrays["t"]
    if t.dtype.kind != "f" or t.ndim != 1 or t.size == 0:
        raise ValueError(f"{path}: array 't' must be a non-empty 1-D float array, got dtype {t.dtype} "
                         f"shape {t.shape}")
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0.0):
        raise ValueError(f"{path}: array 't' must be finite and increasing")
    T = t.size
    out = {"t": t}
    for name, (tail, kinds) in _LAYOUT.items():
        if name not in arrays:
            if name in _OPTIONAL:
                continue
            raise ValueError(f"{path}: array {name!r} is missing")
        a = arrays[name]
        if a.dtype.kind not in kinds:
            want = {"f": "float", "iu": "integer", "b": "bool"}[kinds]
            raise ValueError(f"{path}: array {name!r} has dtype {a.dtype}, a {want} array is needed")
        if a.shape != (T, n) + tail:
            raise ValueError(f"{path}: array {name!r} has shape {a.shape} but t has {T} samples and the "
                             f"config {n} robots: expected {(T, n) + tail}")
        out[name] = a
    present = [name for name in _TOGETHER if name in out]
    if present and len(present) < len(_TOGETHER):
        missing = [name for name in _TOGETHER if name not in out]
        raise ValueError(f"{path}: array(s) {missing} are missing; they are saved together with {present}")
    return out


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
                                                "n_neighbours", "clipped", "body", "slip", "slip_speed",
                                                "contact_force", "overlap")},
            config=cfg_dict,
        ))
    return out


def record_period(rec: dict[str, np.ndarray], k: int, state: SwarmState, in_force: SwarmState,
                  out: engine.PeriodOutput | None, after: engine.PeriodOutput | None) -> None:
    """Write sample ``k`` of a recording: the state at ``t[k]``, what its controller computed
    there (``out``: e_δ, ψ, neighbours), the command in force over ``[t[k], t[k+1])``
    (``in_force``) and the input applied over it (``after``, the next period's output)."""
    rec["s"][k] = state.x[..., PHYS]
    rec["body"][k] = state.x[..., BODY]
    rec["q_d"][k] = in_force.q_d
    rec["q_dot_d"][k] = in_force.q_dot_d
    rec["cmd"][k] = in_force.cmd
    if out is not None:
        rec["e_delta"][k] = out.robot[..., K.R_E_DELTA]
        rec["psi"][k] = out.robot[..., K.R_PSI]
        rec["n_neighbours"][k] = out.robot[..., K.R_SENSED]
    if after is not None:
        rec["u"][k] = after.u
        rec["clipped"][k] = after.robot[..., K.R_VOLT_CLIP] > 0
        for name, col in _AFTER:
            rec[name][k] = after.robot[..., col]


def simulate_batch(
    config: SwarmConfig,
    seconds: float,
    seeds: list[int],
    *,
    initial: SwarmState | None = None,
    positions: np.ndarray | None = None,
    headings: np.ndarray | None = None,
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
        initial: optional initial state with batch shape ``(E,)`` (overrides sampling), as
            made by :func:`swarm_env.engine.initial_state`.
        positions, headings: optional initial positions ``(E, N, 2)`` [m] and headings
            ``(E, N)`` [rad] (override the sampling).
        coef_scale: optional per-robot scale factors for
            :meth:`RobotParams.coefficients` (arrays broadcastable to ``(E, N)``).
        progress: optional callback ``progress(k, K)`` after each period.
    """
    if not isinstance(seconds, (int, float)) or isinstance(seconds, bool) or not np.isfinite(seconds) \
            or seconds <= 0:
        raise ValueError(f"simulate: seconds = {seconds!r} must be positive and finite")
    n_periods = int(round(seconds / config.sim.control_period))
    E, N = len(seeds), config.n
    randomization = Randomization()
    if coef_scale is not None:  # size the contact skin for the robots given (engine.contact_skin)
        bounds = {k: (float(np.min(v)), float(np.max(v))) for k, v in coef_scale.items()}
        randomization = Randomization(**bounds)
    task = TaskParams(config=config, k_nearest=0, max_cycles=max(n_periods, 1), randomization=randomization)
    if initial is None:
        state = engine.initial_state(task, [np.random.default_rng(s) for s in seeds], positions, headings,
                                     coef_scale=coef_scale)
    else:
        state = initial
        if state.x.shape[:2] != (E, N):
            raise ValueError(f"initial state must have batch shape ({E}, {N}), got {state.x.shape[:2]}")
    state, out = engine.reset(task, state, reference=True, observe=False)
    T = n_periods + 1
    rec = new_record(T, E, N)
    for k in range(T):  # the last period runs for its input u only (computed, not applied)
        new, after = engine.control_period(task, state, None, observe=False)
        record_period(rec, k, state, state, out, after)
        state, out = new, after
        if progress is not None:
            progress(k, T)
    return trajectories_from_record(rec, config.sim.control_period, config)


def simulate(
    config: SwarmConfig,
    seconds: float,
    seed: int,
    *,
    initial: SwarmState | None = None,
    positions: np.ndarray | None = None,
    headings: np.ndarray | None = None,
    coef_scale: dict[str, Any] | None = None,
) -> Trajectory:
    """Run the paper's controller on one world; see :func:`simulate_batch`.

    ``initial``, if given, is a one-world state (batch shape ``(1,)``); ``positions``
    ``(N, 2)`` [m] and ``headings`` ``(N,)`` [rad] override the sampled start.
    """
    scale = None
    if coef_scale is not None:
        scale = {k: np.asarray(v)[None] if np.ndim(v) else v for k, v in coef_scale.items()}
    one = [None if a is None else np.asarray(a, dtype=float)[None] for a in (positions, headings)]
    return simulate_batch(config, seconds, [seed], initial=initial, positions=one[0], headings=one[1],
                          coef_scale=scale)[0]


@dataclass
class ScenarioTrajectory(Trajectory):
    """A :class:`Trajectory` of any scenario (:func:`simulate_task`) with its scene.

    Besides the arrays of :class:`Trajectory` (saved under the same names):

    ============  ==============  ====================================================
    name          shape           meaning [unit]
    ============  ==============  ====================================================
    roles         (T, N)          each robot's role (``ROLE_*`` of
                                  :mod:`swarm_env.dynamics`): member, scripted leader,
                                  stopped, absent (its x, y mean nothing)
    geo           (G, 5)          the world's static bodies (``SwarmState.geo``):
                                  ``(0, x, y, radius, 0)`` discs, ``(1, x1, y1, x2, y2)``
                                  walls [m]
    world         (T, W)          the world metrics of each sample, columns
                                  :data:`swarm_env.kernel.WORLD_COLUMNS` (read them
                                  with :meth:`world_series`)
    leader_ref    (T, 2)          the leader's scripted path point at each ``t`` [m]
                                  (``None`` without a leader)
    ============  ==============  ====================================================

    ``scenario`` is the task's :class:`~swarm_env.config.ScenarioParams` as a dict (saved
    as JSON). :meth:`Trajectory.load` reads such a file as a plain trajectory;
    :meth:`ScenarioTrajectory.load` keeps the scene.
    """

    roles: np.ndarray | None = None
    geo: np.ndarray | None = None
    world: np.ndarray | None = None
    leader_ref: np.ndarray | None = None
    scenario: dict[str, Any] | None = None

    def world_series(self, name: str) -> np.ndarray:
        """One world metric ``(T,)`` by its name in :data:`swarm_env.kernel.WORLD_COLUMNS`."""
        if name not in K.WORLD_COLUMNS:
            raise ValueError(f"world_series: unknown metric {name!r}; allowed {list(K.WORLD_COLUMNS)}")
        return self.world[:, K.WORLD_COLUMNS.index(name)]

    @property
    def kind(self) -> str:
        """The scenario's kind: ``"lattice"``, ``"leader"`` or ``"obstacles"``."""
        return (self.scenario or {}).get("kind", "lattice")

    @property
    def present(self) -> np.ndarray:
        """The robots in the episode ``(N,)`` bool (all but ``ROLE_ABSENT``)."""
        from .dynamics import ROLE_ABSENT

        return self.roles[0] != ROLE_ABSENT

    @property
    def goal(self) -> tuple[float, float, float] | None:
        """The goal region ``(x, y, radius)`` [m], or ``None`` without a goal."""
        if self.kind != "obstacles":
            return None
        return (float(self.scenario["goal_distance"]), 0.0, float(self.scenario["goal_radius"]))

    def save(self, path: str | Path) -> Path:
        """Write a compressed ``.npz``: the arrays, ``config`` and ``scenario`` as JSON."""
        path = Path(path)
        arrays = {f.name: getattr(self, f.name) for f in fields(self)
                  if f.name not in ("config", "scenario") and getattr(self, f.name) is not None}
        np.savez_compressed(path, config=np.array(json.dumps(self.config)),
                            scenario=np.array(json.dumps(self.scenario)), **arrays)
        return path

    @classmethod
    def load(cls, path: str | Path) -> ScenarioTrajectory:
        """Read a file of :meth:`save`, checked as :meth:`Trajectory.load` does, with its scene."""
        base = Trajectory.load(path)
        path = Path(path)
        T, N = base.x.shape
        want = {"roles": (T, N), "world": (T, K.WORLD_DIM), "leader_ref": (T, 2)}
        extra: dict[str, Any] = {}
        with np.load(path, allow_pickle=False) as z:
            for name in ("roles", "geo", "world", "leader_ref"):
                if name not in z.files:
                    continue
                a = _read_array(path, z, name)
                geo_ok = a.ndim == 2 and a.shape[1] == K.GEO_DIM
                shape_ok = a.shape == want[name] if name in want else geo_ok
                if a.dtype.kind != "f" or not shape_ok:
                    raise ValueError(f"{path}: array {name!r} has dtype {a.dtype} shape {a.shape}; a float "
                                     f"array of shape {want.get(name, ('G', K.GEO_DIM))} is needed")
                extra[name] = a
            if "scenario" in z.files:
                raw = _read_array(path, z, "scenario")
                try:
                    extra["scenario"] = json.loads(str(raw))
                except json.JSONDecodeError as exc:
                    raise ValueError(f"{path}: array 'scenario' is not valid JSON ({exc})") from exc
        return cls(**{f.name: getattr(base, f.name) for f in fields(Trajectory)}, **extra)


def leader_reference(task: Any, t: np.ndarray) -> np.ndarray | None:
    """The leader's scripted path point at the times ``t`` ``(T, 2)`` [m]
    (:func:`swarm_env.controllers.path_point`), or ``None`` without a leader."""
    sc = task.scenario
    if not sc.has_leader:
        return None
    from .config import LEADER_PATHS
    from .controllers import path_point

    kind = LEADER_PATHS.index(sc.leader_path)
    return np.array([path_point(float(u), kind, sc.leader_path_size, sc.leader_rate)[:2] for u in t])


def simulate_task(
    task: TaskParams,
    seconds: float | None = None,
    seed: int = 0,
    *,
    progress: Callable[[int, int], None] | None = None,
) -> ScenarioTrajectory:
    """Run a task's reference controller on one world and record it with its scene.

    The reference of any scenario (the paper's DPD + PD, with the scenario's leader
    tracking and navigational terms inside the kernel):
    ``engine.initial_state(task, [default_rng(seed)])``, ``engine.reset(task, state,
    reference=True)``, then ``engine.control_period(task, state, None)`` period after
    period, as :func:`simulate_batch` does for a bare :class:`SwarmConfig` (for the
    lattice scenarios with default options the recorded arrays equal
    :func:`simulate`'s). Random failures (``failure_rate``) are drawn by the
    environments (:class:`~swarm_env.batched.BatchedSwarm`), not here: the roles
    recorded are those of the reset.

    Args:
        task: a :class:`~swarm_env.config.TaskParams` (``swarm_env.make_task(...)``).
        seconds: simulated duration [s]; ``None``: the task's episode,
            ``max_cycles`` control periods.
        seed: seed of the world's generator (its swarm, its obstacles, its size).
        progress: optional callback ``progress(k, K)`` after each period.
    """
    period = task.config.sim.control_period
    if seconds is None:
        n_periods = task.max_cycles
    else:
        if not isinstance(seconds, (int, float)) or isinstance(seconds, bool) or not np.isfinite(seconds) \
                or seconds <= 0:
            raise ValueError(f"simulate_task: seconds = {seconds!r} must be positive and finite")
        n_periods = max(int(round(seconds / period)), 1)
    from .dynamics import ROLE

    N = task.config.n
    state = engine.initial_state(task, [np.random.default_rng(seed)])
    state, out = engine.reset(task, state, reference=True, observe=False)
    T = n_periods + 1
    rec = new_record(T, 1, N)
    roles = np.empty((T, N))
    world = np.empty((T, K.WORLD_DIM))
    for k in range(T):  # the last period runs for its input u only (computed, not applied)
        new, after = engine.control_period(task, state, None, observe=False)
        record_period(rec, k, state, state, out, after)
        roles[k] = state.x[0, :, ROLE]
        world[k] = out.world[0]
        state, out = new, after
        if progress is not None:
            progress(k, T)
    base = trajectories_from_record(rec, period, task.config)[0]
    sc = task.scenario
    leader_ref = leader_reference(task, base.t)
    scenario = json.loads(json.dumps(dataclasses.asdict(sc)))
    return ScenarioTrajectory(**{f.name: getattr(base, f.name) for f in fields(Trajectory)}, roles=roles,
                              geo=state.geo[0].copy(), world=world, leader_ref=leader_ref, scenario=scenario)
