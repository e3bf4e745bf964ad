"""The one home of configuration: option dataclasses, scenarios and :func:`make_task`.

* :class:`SwarmConfig` — a swarm world: the robot, the two controller stages, the swarm
  and the time step (the physical parameters themselves live in :mod:`swarm_env.params`);
* :class:`SensorNoise`, :class:`Randomization`, :class:`RewardParams` — the learning task's
  imperfections and rewards;
* :class:`TaskParams` — everything that defines the learning task, frozen;
* :data:`SCENARIOS` and :func:`make_task` — the environment's keyword options, whose names
  are derived from the dataclass fields (:func:`option_names`).

Every value is checked at construction: a number out of range raises ``ValueError`` naming
the option, its value and the allowed range; a value of the wrong type (a string, a bool,
a list where a number belongs) raises :class:`~swarm_env.params.OptionTypeError`, which is
both a ``TypeError`` and a ``ValueError``.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from .controllers import LEADER_PATHS
from .dynamics import check_step, stiffness
from .params import (
    LENGTH_MAX,
    MAX_ROBOTS,
    DPDParams,
    MotorParams,
    OptionTypeError,
    PDParams,
    PhysicsParams,
    RobotParams,
    SimParams,
    SwarmParams,
    check_number,
    check_range,
    check_start_disc,
    from_kwargs,
)

__all__ = [
    "ACTION_LEVELS",
    "EPISODE_SECONDS_MAX",
    "MAX_CYCLES",
    "SCENARIOS",
    "SENSING_METHODS",
    "SwarmConfig",
    "SensorNoise",
    "Randomization",
    "RewardParams",
    "ScenarioParams",
    "SCENARIO_KINDS",
    "LEADER_PATHS",
    "TaskParams",
    "make_task",
    "option_names",
    "PAPER_MODEL",
]

ACTION_LEVELS = ("torque", "velocity")
#: what a scenario adds to the lattice task (``ScenarioParams.kind``)
SCENARIO_KINDS = ("lattice", "leader", "obstacles")
SENSING_METHODS = ("auto", "all_pairs", "grid")
#: Longest episode in control periods: the step counter is a float64, exact to 2**53.
MAX_CYCLES = 2**53
#: Longest episode given in seconds [s] (about 30 years; its periods stay below MAX_CYCLES).
EPISODE_SECONDS_MAX = 1e9

# Scenario presets of the paper's section 3 (see docs/model.md for the choices).
SCENARIOS: dict[str, dict[str, Any]] = {
    # 21 robots, δ = 1.5 m, SR = 1.2 δ, a dense random start near the centre.
    "formation": dict(n_robots=21, delta=1.5, sensing_range=None, init_radius=1.5),
    # δ = 0.15 m, the robot diameter; SR = 1.2 δ would see nobody, so SR = 3 m.
    "aggregation": dict(
        n_robots=21, delta=0.15, sensing_range=3.0, allow_any_range=True, init_radius=2.0
    ),
    # The paper's future work (docs/model.md, section 6): a lattice of 21 followers of a
    # scripted leader (robot 0) on a lemniscate, δ = 1 m, SR = 1.2 δ.
    "leader": dict(n_robots=21, delta=1.0, sensing_range=None, init_radius=1.5),
    # 12 robots cross a field of seeded disc obstacles to a goal region 9 m away, δ = 0.5 m.
    "obstacles": dict(n_robots=12, delta=0.5, sensing_range=None, init_radius=1.0),
}
#: the scenario's kind and default episode length [s] (make_task's episode_seconds default)
SCENARIO_KIND = {"formation": "lattice", "aggregation": "lattice", "leader": "leader",
                 "obstacles": "obstacles"}
SCENARIO_EPISODE = {"formation": 30.0, "aggregation": 30.0, "leader": 60.0, "obstacles": 60.0}
#: the scenario's ScenarioParams fields (besides ``kind``)
SCENARIO_EXTRAS: dict[str, dict[str, Any]] = {
    "formation": {}, "aggregation": {}, "leader": {},
    "obstacles": dict(n_obstacles=6, k_obstacles=3),
}


def _need(owner: str, name: str, value: Any, cls: type) -> None:
    if not isinstance(value, cls):
        raise OptionTypeError(f"{owner}.{name} = {value!r} is not a {cls.__name__} "
                              f"(got {type(value).__name__})")


def _choice(owner: str, name: str, value: Any, allowed: tuple[str, ...]) -> None:
    if not isinstance(value, str):
        raise OptionTypeError(f"{owner}.{name} = {value!r} is not a str (got {type(value).__name__}); "
                              f"allowed {list(allowed)}")
    if value not in allowed:
        raise ValueError(f"{owner}.{name} = {value!r}; allowed {list(allowed)}")


def _flag(owner: str, name: str, value: Any) -> None:
    if not isinstance(value, bool):
        raise OptionTypeError(f"{owner}.{name} = {value!r} is not a bool (got {type(value).__name__})")


#: What the paper's model changes in our defaults (``docs/model.md`` §5): points that pass
#: through each other (``contacts``), perfect grip (``traction``), the paper's proximity
#: zone without our hysteresis (``eps_p_exit = 1``) and no angular ramp
#: (``beta_acc_max = inf``). :meth:`SwarmConfig.paper_model` and ``make_task(paper_model=True)``
#: apply it; nothing else defines the paper's model.
PAPER_MODEL: dict[str, dict[str, Any]] = {
    "physics": {"contacts": False, "traction": False},
    "dpd": {"eps_p_exit": 1.0, "beta_acc_max": math.inf},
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
        physics: solid bodies, wheel traction and the arena (``docs/model.md`` §5).
        sensing_method: ``"auto"``, ``"all_pairs"`` or ``"grid"`` (:mod:`swarm_env.sensing`).
    """

    robot: RobotParams = field(default_factory=RobotParams)
    dpd: DPDParams = field(default_factory=DPDParams)
    pd: PDParams = field(default_factory=PDParams)
    swarm: SwarmParams = field(default_factory=SwarmParams)
    sim: SimParams = field(default_factory=SimParams)
    physics: PhysicsParams = field(default_factory=PhysicsParams)
    sensing_method: str = "auto"

    def __post_init__(self) -> None:
        for name, cls in [("robot", RobotParams), ("dpd", DPDParams), ("pd", PDParams),
                          ("swarm", SwarmParams), ("sim", SimParams), ("physics", PhysicsParams)]:
            _need("SwarmConfig", name, getattr(self, name), cls)
        _choice("SwarmConfig", "sensing_method", self.sensing_method, SENSING_METHODS)
        check_start_disc(self.swarm, self.robot.diameter)
        arena = self.physics.arena_size
        if arena is not None and self.swarm.init_radius + 0.5 * self.robot.diameter > 0.5 * arena:
            raise ValueError(
                f"PhysicsParams.arena_size = {arena!r} is too small for init_radius = "
                f"{self.swarm.init_radius}: allowed arena_size > "
                f"{2.0 * self.swarm.init_radius + self.robot.diameter:.6g}"
            )

    def paper_model(self) -> SwarmConfig:
        """This world in the paper's model, exactly (:data:`PAPER_MODEL`): contacts and
        traction off, the DPD without our hysteresis and angular ramp; every other
        parameter kept. Tested against the numpy oracle of the paper's equations."""
        return self.replace(physics=dataclasses.replace(self.physics, **PAPER_MODEL["physics"]),
                            dpd=dataclasses.replace(self.dpd, **PAPER_MODEL["dpd"]))

    @property
    def is_paper_model(self) -> bool:
        """Whether every setting of :data:`PAPER_MODEL` is in force."""
        return all(getattr(getattr(self, part), k) == v for part, kv in PAPER_MODEL.items()
                   for k, v in kv.items())

    @property
    def eps_p(self) -> float:
        """The proximity-zone radius in force, ``ε_p`` (``DPDParams.zone``) [m]."""
        return self.dpd.zone(self.swarm.delta)

    def coefficients(self, **scale: Any):
        """The robots' coefficients (:meth:`RobotParams.coefficients`) with this floor's μ."""
        return self.robot.coefficients(mu=self.physics.mu_in_force, **scale)

    @classmethod
    def scenario(cls, name: str, **swarm_overrides: Any) -> SwarmConfig:
        """A preset of section 3 (``"formation"`` or ``"aggregation"``) with overrides of
        :class:`SwarmParams` fields."""
        _choice("SwarmConfig", "scenario", name, tuple(SCENARIOS))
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
        from .controllers import beta_dot_max

        return beta_dot_max(self.dpd, self.robot.r, self.robot.l)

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
            physics=from_kwargs(PhysicsParams, **d.pop("physics", {})),
            **d,
        )


@dataclass(frozen=True)
class SensorNoise:
    """Sensor imperfections (drawn per directed measurement, :mod:`swarm_env.sensing`).

    Attributes:
        range_noise: standard deviation of the Gaussian range noise, at most ``LENGTH_MAX``
            (1e4 m) [m].
        bearing_noise: standard deviation of the Gaussian bearing noise, at most π (a
            bearing spread over the whole circle) [rad].
        dropout: probability that one robot misses one neighbour in one period, in [0, 1) [-].
    """

    range_noise: float = 0.0
    bearing_noise: float = 0.0
    dropout: float = 0.0

    def __post_init__(self) -> None:
        check_range("SensorNoise", "range_noise", self.range_noise, 0.0, LENGTH_MAX)
        check_range("SensorNoise", "bearing_noise", self.bearing_noise, 0.0, math.pi)
        check_range("SensorNoise", "dropout", self.dropout, 0.0, 1.0, hi_open=True)

    @property
    def active(self) -> bool:
        """Whether any imperfection is switched on."""
        return self.range_noise > 0 or self.bearing_noise > 0 or self.dropout > 0


@dataclass(frozen=True)
class Randomization:
    """Per-reset randomisation of each robot's dynamics, as multiplicative factors.

    Each field is either a ± fraction ``f`` in [0, 0.999] (factor uniform in
    ``[1 − f, 1 + f]``) or an explicit ``(lo, hi)`` factor range within ``FACTOR_RANGE``
    (1e-3 to 1e3; e.g. ``friction=(0.5, 2.0)``, drawn log-uniformly when ``hi / lo > 2``,
    else uniformly). ``0`` disables a field. Beyond that range a robot's coefficients, or
    their squares, leave float64 (a traction limit that underflows gives NaN forces).

    Attributes:
        mass: all masses and inertias of the robot (``a1 .. a4``, rolling load).
        inertia: the yaw inertia ``I_A`` on top of ``mass``.
        friction: rolling resistance ``a5, a6``.
        motor: motor torque and back-emf constants ``K_M, K_D`` together (the no-load
            speed peaks inside a wide range, :meth:`MotorParams.fastest_factor`, which
            sizes the contact skin).
        traction: the wheel–floor friction coefficient μ (floors differ).
    """

    mass: float | tuple[float, float] = 0.0
    inertia: float | tuple[float, float] = 0.0
    friction: float | tuple[float, float] = 0.0
    motor: float | tuple[float, float] = 0.0
    traction: float | tuple[float, float] = 0.0

    FACTOR_RANGE: ClassVar[tuple[float, float]] = (1e-3, 1e3)

    def __post_init__(self) -> None:
        f_min, f_max = self.FACTOR_RANGE
        for f in dataclasses.fields(self):
            lo, hi = self.bounds(f.name)
            check_range("Randomization", f.name, lo, f_min, f_max)
            check_range("Randomization", f.name, hi, lo, f_max)

    def bounds(self, name: str) -> tuple[float, float]:
        """The factor range ``(lo, hi)`` of a field."""
        v = getattr(self, name)
        if isinstance(v, (tuple, list)):
            if len(v) != 2:
                raise ValueError(f"Randomization.{name} = {v!r} must be a fraction or a (lo, hi) pair")
            for x in v:
                check_number("Randomization", name, x)
            return float(v[0]), float(v[1])
        check_range("Randomization", name, v, 0.0, 1.0 - self.FACTOR_RANGE[0])
        return 1.0 - float(v), 1.0 + float(v)

    def corners(self) -> list[dict[str, float]]:
        """Every combination of the factor bounds (the extremes of the randomised robots).

        The wheel dynamics' stiffness is monotone in each factor, so its largest value over
        the ranges is reached at one of these corners.
        """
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
    """Weights and scales of the per-robot rewards (:mod:`swarm_env.rewards`, ``docs/env.md``).

    ``"torque"``: ``r = −(w_speed (|q̇_d − q̇| / speed_scale)² + w_angle (|e_t| / angle_scale)²
    + w_effort |a|² + w_slip · slip)``, from the state at the end of the period and the
    desired values that were in force during it; ``slip`` is the share of the robot's
    wheel-substeps that slipped in the period.

    ``"velocity"``: ``r = −(w_formation (e_δ / SR)^formation_power + w_edges · bad_edges
    + w_collision · contacts + w_isolated · [no neighbour sensed] + w_action |a|²)`` plus the
    scenario's navigation term (``w_leader`` in "leader", ``w_goal`` and ``w_obstacle`` in
    "obstacles"; :mod:`swarm_env.rewards`). ``bad_edges`` is the share of the robot's true
    edges (the robots within ``SR``) whose length is off ``δ`` by ``EDGE_BAND · δ`` (10 %) or
    more: the robot's part of the tables' "edges within 10 %" (0 without an edge; the
    ``w_isolated`` term covers that); ``w_edges`` is 0 by default, the formation term alone.

    Weights lie in ``[0, WEIGHT_MAX]``, scales in ``[SCALE_MIN, SCALE_MAX]`` (1e6 and
    1e-6, 1e6), so that every reward stays finite, in float32 too.
    """

    WEIGHT_MAX: ClassVar[float] = 1e6
    SCALE_MIN: ClassVar[float] = 1e-6
    SCALE_MAX: ClassVar[float] = 1e6

    w_speed: float = 1.0
    speed_scale: float = 10.0  # rad/s
    w_angle: float = 0.1
    angle_scale: float = 1.0  # rad
    w_effort: float = 0.01
    w_slip: float = 0.0
    w_formation: float = 1.0
    formation_power: float = 2.0
    w_edges: float = 0.0
    w_collision: float = 1.0
    w_isolated: float = 1.0
    w_action: float = 0.01
    w_leader: float = 1.0
    w_goal: float = 1.0
    w_obstacle: float = 10.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            lo, hi = (self.SCALE_MIN, self.SCALE_MAX) if f.name.endswith("_scale") else (0.0, self.WEIGHT_MAX)
            if f.name == "formation_power":
                lo, hi = 1.0, 4.0
            check_range("RewardParams", f.name, getattr(self, f.name), lo, hi)


@dataclass(frozen=True)
class ScenarioParams:
    """What a scenario adds to the lattice: a leader, a goal and obstacles, failures
    (``docs/model.md`` §6, ``docs/env.md``). The navigational terms follow Olfati-Saber's
    flocking framework (IEEE TAC 2006): they are added to the distance-error vector of
    eq. (1) before the DPD of eqs. (5), (14), (16), as the γ-agent (leader, goal) and
    β-agent (obstacle) feedback.

    Attributes:
        kind: ``"lattice"`` (the paper's scenarios), ``"leader"`` or ``"obstacles"``.
        leader_path: the leader's scripted path through the origin, ``"lemniscate"``
            (Gerono, ``x = a sin θ``, ``y = a sin θ cos θ``) or ``"circle"`` (radius ``a``).
        leader_path_size: ``a`` [m], in (0, LENGTH_MAX].
        leader_speed: the leader's peak speed along the path, in (0, v_max) [m/s].
        leader_gain: weight ``c_L`` of the spring of rest length δ to the sensed leader in
            the followers' error vector, in [0, 100] [-].
        leader_gains: Kanayama tracking gains ``(k_x [1/s], k_y [1/m²], k_θ [1/m])`` of the
            leader's own path tracking, each in [0, 100].
        goal_distance: the goal's centre lies at ``(goal_distance, 0)`` [m], in (0, LENGTH_MAX].
        goal_radius: radius of the goal region [m], in (0, LENGTH_MAX].
        goal_gain: weight ``c_G`` of the goal attraction, in [0, 100] [-].
        goal_saturation: length ``s`` at which the goal term
            ``c_G min(max(d_g − h, 0), s) ĝ`` saturates [m], in (0, LENGTH_MAX].
        goal_hold: the goal term is silent within ``h`` of the goal's centre, where the
            lattice alone shapes the swarm [m], in [0, goal_radius].
        n_obstacles: static disc obstacles placed at each reset, 0 to 64.
        obstacle_radius: ``(lo, hi)`` radii drawn uniformly [m], ``0 < lo ≤ hi``.
        obstacle_gap: least free gap between two obstacles, and between an obstacle and
            the start or goal region [m], in [0, LENGTH_MAX].
        obstacle_field: ``(x0, x1, half_width)``: obstacle centres lie in
            ``[x0, x1] × [−half_width, half_width]`` [m].
        obstacle_range: a robot senses the obstacle surfaces (discs and walls) nearer than
            this to its edge [m], in (0, LENGTH_MAX].
        obstacle_gain: weight ``c_O`` of the repulsion at contact, in [0, 100] [m].
        obstacle_swirl: tangential share of the repulsion, turned toward the goal, in [0, 10].
        k_obstacles: obstacle surfaces reported in each observation, 0 to 16.
        n_robots_min: with ``n_robots = (lo, hi)``, each reset draws ``N`` uniformly in
            ``[lo, hi]``; ``None``: always ``n_robots``.
        failure_rate: robots stopped per minute per world (a Poisson process over the
            policy periods, never the leader), in [0, 1e4] [1/min].
    """

    kind: str = "lattice"
    leader_path: str = "lemniscate"
    leader_path_size: float = 5.0
    leader_speed: float = 0.08
    leader_gain: float = 1.0
    leader_gains: tuple[float, float, float] = (1.0, 4.0, 2.0)
    goal_distance: float = 9.0
    goal_radius: float = 1.5
    goal_gain: float = 1.0
    goal_saturation: float = 0.25
    goal_hold: float = 0.75
    n_obstacles: int = 0
    obstacle_radius: tuple[float, float] = (0.25, 0.45)
    obstacle_gap: float = 0.8
    obstacle_field: tuple[float, float, float] = (2.5, 6.5, 2.5)
    obstacle_range: float = 1.0
    obstacle_gain: float = 0.6
    obstacle_swirl: float = 1.0
    k_obstacles: int = 0
    n_robots_min: int | None = None
    failure_rate: float = 0.0

    def __post_init__(self) -> None:
        _choice("ScenarioParams", "kind", self.kind, SCENARIO_KINDS)
        _choice("ScenarioParams", "leader_path", self.leader_path, LEADER_PATHS)
        for name in ("leader_path_size", "goal_distance", "goal_radius", "goal_saturation", "obstacle_range"):
            check_range("ScenarioParams", name, getattr(self, name), 0.0, LENGTH_MAX, lo_open=True)
        check_range("ScenarioParams", "leader_speed", self.leader_speed, 0.0, 1e3, lo_open=True)
        for name in ("leader_gain", "goal_gain", "obstacle_gain"):
            check_range("ScenarioParams", name, getattr(self, name), 0.0, 100.0)
        check_range("ScenarioParams", "obstacle_swirl", self.obstacle_swirl, 0.0, 10.0)
        check_number("ScenarioParams", "goal_hold", self.goal_hold)
        if not 0.0 <= self.goal_hold <= self.goal_radius:
            raise ValueError(f"ScenarioParams.goal_hold = {self.goal_hold!r} must lie in [0, goal_radius = "
                             f"{self.goal_radius!r}]: allowed goal_hold <= goal_radius")
        check_range("ScenarioParams", "obstacle_gap", self.obstacle_gap, 0.0, LENGTH_MAX)
        for name in ("n_obstacles", "k_obstacles"):
            check_number("ScenarioParams", name, getattr(self, name), integer=True)
        check_range("ScenarioParams", "n_obstacles", self.n_obstacles, 0, 64)
        check_range("ScenarioParams", "k_obstacles", self.k_obstacles, 0, 16)
        check_range("ScenarioParams", "failure_rate", self.failure_rate, 0.0, 1e4)
        for name, size in (("leader_gains", 3), ("obstacle_radius", 2), ("obstacle_field", 3)):
            v = getattr(self, name)
            if not isinstance(v, (tuple, list, np.ndarray)) or np.ndim(v) != 1:
                raise OptionTypeError(f"ScenarioParams.{name} = {v!r} is not a sequence of {size} numbers "
                                      f"(got {type(v).__name__})")
            if len(v) != size:
                raise ValueError(f"ScenarioParams.{name} = {v!r} must be a sequence of {size} numbers")
            for x in v:
                check_range("ScenarioParams", name, x, -LENGTH_MAX, LENGTH_MAX)
            object.__setattr__(self, name, tuple(float(x) for x in v))
        for g in self.leader_gains:
            check_range("ScenarioParams", "leader_gains", g, 0.0, 100.0)
        lo, hi = self.obstacle_radius
        check_range("ScenarioParams", "obstacle_radius", lo, 0.0, LENGTH_MAX, lo_open=True)
        check_range("ScenarioParams", "obstacle_radius", hi, lo, LENGTH_MAX)
        x0, x1, half = self.obstacle_field
        check_range("ScenarioParams", "obstacle_field", x1, x0, LENGTH_MAX)
        check_range("ScenarioParams", "obstacle_field", half, 0.0, LENGTH_MAX)
        if self.n_robots_min is not None:
            check_number("ScenarioParams", "n_robots_min", self.n_robots_min, integer=True)
            check_range("ScenarioParams", "n_robots_min", self.n_robots_min, 1, MAX_ROBOTS)

    @property
    def has_leader(self) -> bool:
        return self.kind == "leader"

    @property
    def has_goal(self) -> bool:
        return self.kind == "obstacles"

    @property
    def leader_rate(self) -> float:
        """The path parameter's rate ``Ω`` [rad/s] at which the peak speed is ``leader_speed``:
        ``a Ω √2`` on the lemniscate, ``a Ω`` on the circle."""
        peak = math.sqrt(2.0) if self.leader_path == "lemniscate" else 1.0
        return self.leader_speed / (self.leader_path_size * peak)


@dataclass(frozen=True)
class TaskParams:
    """Everything that defines the learning task, frozen.

    Attributes:
        config: the swarm world (robot, controller, swarm, time step).
        action_level: ``"torque"`` or ``"velocity"``.
        max_cycles: episode length in control periods, at most ``MAX_CYCLES``; the episode
            is truncated then.
        k_nearest: neighbours reported in each observation, 0 to 64.
        policy_repeat: control periods per policy period (the env's step), 1 to 1000: the
            policy acts every ``policy_repeat`` control periods and its action is held in
            between, while the stages inside the env run every control period.
        noise: sensor noise and dropout.
        randomization: per-reset randomisation of the robots' dynamics.
        reward: reward weights.
        scenario: the leader, goal, obstacles and failures (:class:`ScenarioParams`).
        residual: the action corrects the stage it would replace instead of replacing it
            (residual policy learning): at the torque level the voltage is the PD's
            (27) plus ``a · V_max``; at the velocity level the command is the DPD's (with
            the scenario's terms) plus ``a · (v_max, β̇_max)``, then shaped. A zero action
            is then the paper's controller.

    Construction also refuses what a reset could not do: a goal region beyond the arena's
    walls, an obstacle layout that fails its trial placement
    (:func:`swarm_env.engine.check_obstacle_layout`) and a ``dt`` too large for the
    stiffest robot the randomisation can draw.
    """

    config: SwarmConfig = field(default_factory=SwarmConfig)
    action_level: str = "torque"
    max_cycles: int = 3000
    k_nearest: int = 6
    policy_repeat: int = 1
    noise: SensorNoise = field(default_factory=SensorNoise)
    randomization: Randomization = field(default_factory=Randomization)
    reward: RewardParams = field(default_factory=RewardParams)
    scenario: ScenarioParams = field(default_factory=ScenarioParams)
    residual: bool = False

    def __post_init__(self) -> None:
        _flag("TaskParams", "residual", self.residual)
        for name, cls in [("config", SwarmConfig), ("noise", SensorNoise),
                          ("randomization", Randomization), ("reward", RewardParams),
                          ("scenario", ScenarioParams)]:
            _need("TaskParams", name, getattr(self, name), cls)
        sc, n = self.scenario, self.config.n
        if sc.n_robots_min is not None and sc.n_robots_min > n:
            raise ValueError(f"n_robots = ({sc.n_robots_min}, {n}): allowed lo <= hi")
        if sc.has_leader and (sc.n_robots_min or n) < 2:
            raise ValueError(f"n_robots = {sc.n_robots_min or n}: the leader scenario needs at least 2 "
                             "robots (a leader and a follower); allowed n_robots >= 2")
        if sc.has_leader and sc.leader_speed >= self.config.dpd.v_max:
            raise ValueError(f"ScenarioParams.leader_speed = {sc.leader_speed!r} must lie below the robots' "
                             f"v_max = {self.config.dpd.v_max}; allowed (0, {self.config.dpd.v_max})")
        _choice("TaskParams", "action_level", self.action_level, ACTION_LEVELS)
        for name in ("max_cycles", "k_nearest", "policy_repeat"):
            check_number("TaskParams", name, getattr(self, name), integer=True)
        check_range("TaskParams", "max_cycles", self.max_cycles, 1, MAX_CYCLES)
        check_range("TaskParams", "k_nearest", self.k_nearest, 0, 64)
        check_range("TaskParams", "policy_repeat", self.policy_repeat, 1, 1000)
        if self.max_cycles % self.policy_repeat:
            raise ValueError(f"TaskParams.max_cycles = {self.max_cycles} is not a whole number of policy "
                             f"periods of {self.policy_repeat} control periods; allowed: multiples of "
                             f"{self.policy_repeat}")
        arena = self.config.physics.arena_size
        reach = sc.goal_distance + sc.goal_radius  # the goal region's far edge [m]
        if sc.has_goal and arena is not None and reach > 0.5 * arena:
            raise ValueError(
                f"ScenarioParams.goal_distance = {sc.goal_distance!r} with goal_radius = {sc.goal_radius!r} "
                f"puts the goal region beyond the walls of PhysicsParams.arena_size = {arena!r} (at "
                f"±{0.5 * arena:g} m): allowed arena_size >= {2.0 * reach:g} or "
                f"goal_distance <= {0.5 * arena - sc.goal_radius:g}")
        from .engine import check_obstacle_layout

        check_obstacle_layout(self)
        # RK4 must be stable for the stiffest robot the randomisation can draw.
        robot = self.config.robot
        worst = max(self.randomization.corners(), key=lambda c: stiffness(robot.coefficients(**c)))
        where = "" if all(v == 1.0 for v in worst.values()) else f"the randomisation corner {worst}"
        check_step(robot.coefficients(**worst), self.config.sim.dt, where=where)

    @property
    def n_min(self) -> int:
        """The fewest robots a reset draws (``n_robots`` unless a range is given)."""
        lo = self.scenario.n_robots_min
        return self.config.n if lo is None else lo

    @property
    def episode_seconds(self) -> float:
        """Episode length [s]."""
        return self.max_cycles * self.config.sim.control_period

    @property
    def policy_period(self) -> float:
        """The policy's period, one env step [s]."""
        return self.policy_repeat * self.config.sim.control_period

    @functools.cached_property
    def engine(self):
        """The compiled kernel's parameter vectors for this task (:class:`swarm_env.engine.Engine`)."""
        from .engine import Engine

        return Engine(self)


# ------------------------------------------------------------------------- make_task
#: Options of make_task that are not fields of a parameter dataclass.
_TASK_OPTIONS = ("scenario", "action_level", "episode_seconds", "max_cycles", "k_nearest", "randomize",
                 "reward", "robot", "dpd", "pd", "sensing_method", "policy_period", "residual", "paper_model")
_SWARM_FIELDS = tuple(f.name for f in dataclasses.fields(SwarmParams))
_SIM_FIELDS = tuple(f.name for f in dataclasses.fields(SimParams))
_NOISE_FIELDS = tuple(f.name for f in dataclasses.fields(SensorNoise))
_PHYSICS_FIELDS = tuple(f.name for f in dataclasses.fields(PhysicsParams))
_SCENARIO_FIELDS = tuple(f.name for f in dataclasses.fields(ScenarioParams) if f.name not in ("kind",
                                                                                              "n_robots_min"))


def option_names() -> tuple[str, ...]:
    """Every keyword option of :func:`make_task` (and so of the environments), sorted.

    Besides the task's own options they are the fields of :class:`SwarmParams`,
    :class:`SimParams`, :class:`SensorNoise` and :class:`PhysicsParams`, by their field names.
    """
    return tuple(sorted(_TASK_OPTIONS + _SWARM_FIELDS + _SIM_FIELDS + _NOISE_FIELDS + _PHYSICS_FIELDS
                        + _SCENARIO_FIELDS))


def _params(owner: str, cls: type, value: Any) -> Any:
    if isinstance(value, cls):
        return value
    if value is None:
        return cls()
    if not isinstance(value, dict):
        raise OptionTypeError(f"swarm_env: {owner} = {value!r} is not a {cls.__name__} or a dict (got "
                              f"{type(value).__name__})")
    return from_kwargs(cls, owner=owner, **value)


def _did_you_mean(unknown: set[str]) -> str:
    """``" (did you mean 'n_robots'?)"`` for the unknown option names that are close to a
    known one (``difflib.get_close_matches``), else ``""``."""
    import difflib

    hints = []
    for name in sorted(unknown):
        close = difflib.get_close_matches(name, option_names(), n=3, cutoff=0.6)
        if close:
            hints.append(f"{name}: did you mean {' or '.join(repr(c) for c in close)}?")
    return f" ({'; '.join(hints)})" if hints else ""


def _paper_options(fields: dict[str, Any], dpd: Any) -> tuple[dict[str, Any], Any]:
    """``make_task``'s options with :data:`PAPER_MODEL` applied; a contradiction raises."""
    def clash(name: str, value: Any, need: Any) -> ValueError:
        return ValueError(f"swarm_env: {name} = {value!r} contradicts paper_model = True, which needs "
                          f"{name} = {need!r}; allowed: leave {name} out or set it to {need!r}")

    fields = dict(fields)
    for name, need in PAPER_MODEL["physics"].items():
        if name in fields and fields[name] != need:
            raise clash(name, fields[name], need)
        fields[name] = need
    if isinstance(dpd, DPDParams):
        for name, need in PAPER_MODEL["dpd"].items():
            if getattr(dpd, name) != need:
                raise clash(f"dpd.{name}", getattr(dpd, name), need)
        return fields, dpd
    if dpd is None or isinstance(dpd, dict):
        dpd = dict(dpd or {})
        for name, need in PAPER_MODEL["dpd"].items():
            if name in dpd and dpd[name] != need:
                raise clash(f"dpd.{name}", dpd[name], need)
            dpd[name] = need
    return fields, dpd  # any other dpd is refused by _params, naming it


def make_task(*, scenario: str = "formation", action_level: str = "torque",
              episode_seconds: float | None = None, max_cycles: int | None = None, k_nearest: int = 6,
              randomize: Any = None, reward: Any = None,
              robot: RobotParams | None = None, dpd: Any = None, pd: Any = None,
              sensing_method: str = "auto", policy_period: float | None = None, residual: bool = False,
              paper_model: bool = False, **fields: Any) -> TaskParams:
    """Build :class:`TaskParams` from the environment's keyword options.

    ``fields`` are fields of :class:`SwarmParams` (``n_robots``, ``delta``, …, overriding
    the scenario's), :class:`SimParams` (``dt``, ``control_period``) and
    :class:`SensorNoise` (``range_noise``, ``bearing_noise``, ``dropout``) and
    :class:`PhysicsParams` (``contacts``, ``traction``, ``mu``, ``arena_size`` …) and
    :class:`ScenarioParams` (``leader_speed``, ``n_obstacles``, ``failure_rate`` …). Changing
    ``delta`` in "formation" keeps ``SR = 1.2 δ`` unless ``sensing_range`` is given;
    ``n_robots`` may be a range ``(lo, hi)`` drawn at each reset; ``episode_seconds``
    defaults to the scenario's (30 s, 60 s for "leader" and "obstacles"). See
    :class:`swarm_env.parallel.SwarmParallelEnv` for every option. Unknown names raise
    ``TypeError``; values are checked as described in the module docstring.

    ``paper_model=True`` gives the paper's model exactly (:data:`PAPER_MODEL`: contacts and
    traction off, the DPD's ``eps_p_exit = 1`` and ``beta_acc_max = inf``); an option that
    contradicts it (``contacts=True``, ``dpd={"eps_p_exit": 2.0}``) raises ``ValueError``.
    """
    known = _SWARM_FIELDS + _SIM_FIELDS + _NOISE_FIELDS + _PHYSICS_FIELDS + _SCENARIO_FIELDS
    unknown = set(fields) - set(known)
    if unknown:
        raise TypeError(f"swarm_env: unknown option(s) {sorted(unknown)}{_did_you_mean(unknown)}; "
                        f"known: {list(option_names())}")
    _choice("swarm_env", "scenario", scenario, tuple(SCENARIOS))
    _flag("swarm_env", "paper_model", paper_model)
    if paper_model:
        fields, dpd = _paper_options(fields, dpd)
    if episode_seconds is None:
        episode_seconds = SCENARIO_EPISODE[scenario]
    swarm_kw = {**SCENARIOS[scenario], **{k: v for k, v in fields.items() if k in _SWARM_FIELDS}}
    n_min = None
    if isinstance(swarm_kw.get("n_robots"), (tuple, list)):  # a range drawn at each reset
        pair = swarm_kw["n_robots"]
        if len(pair) != 2:
            raise ValueError(f"swarm_env: n_robots = {pair!r} must be a number or a (lo, hi) pair")
        for v in pair:
            check_number("swarm_env", "n_robots", v, integer=True)
        n_min, swarm_kw["n_robots"] = int(pair[0]), int(pair[1])
        if n_min > swarm_kw["n_robots"]:
            raise ValueError(f"swarm_env: n_robots = {tuple(pair)!r}: allowed lo <= hi")
    scen = ScenarioParams(kind=SCENARIO_KIND[scenario], n_robots_min=n_min, **{
        **SCENARIO_EXTRAS[scenario], **{k: v for k, v in fields.items() if k in _SCENARIO_FIELDS}})
    if "delta" in fields and "sensing_range" not in fields and scenario == "formation":
        swarm_kw["sensing_range"] = None
    sim = SimParams(**{k: v for k, v in fields.items() if k in _SIM_FIELDS})
    noise = SensorNoise(**{k: v for k, v in fields.items() if k in _NOISE_FIELDS})
    physics = PhysicsParams(**{k: v for k, v in fields.items() if k in _PHYSICS_FIELDS})
    if robot is not None:
        _need("swarm_env", "robot", robot, RobotParams)
    cfg = SwarmConfig(
        robot=robot if robot is not None else RobotParams(),
        dpd=_params("dpd", DPDParams, dpd),
        pd=_params("pd", PDParams, pd),
        swarm=SwarmParams(**swarm_kw),
        sim=sim,
        physics=physics,
        sensing_method=sensing_method,
    )
    # checked even when max_cycles overrides it, so that a wrong value never passes unseen
    check_range("swarm_env", "episode_seconds", episode_seconds, 0.0, EPISODE_SECONDS_MAX, lo_open=True)
    repeat = 1
    if policy_period is not None:
        check_number("swarm_env", "policy_period", policy_period)
        period = sim.control_period
        check_range("swarm_env", "policy_period", policy_period, period, 1000 * period)
        repeat = int(round(policy_period / sim.control_period))
        if abs(repeat * sim.control_period - policy_period) > 1e-9 * policy_period:
            raise ValueError(f"swarm_env: policy_period = {policy_period!r} is not a whole number of control "
                             f"periods of {sim.control_period} s; allowed: multiples of the control period")
    if max_cycles is None:
        max_cycles = max(1, int(round(episode_seconds / sim.control_period)))
        max_cycles = -(-max_cycles // repeat) * repeat  # a whole number of policy periods
    return TaskParams(
        config=cfg,
        action_level=action_level,
        max_cycles=max_cycles,
        k_nearest=k_nearest,
        policy_repeat=repeat,
        noise=noise,
        randomization=_params("randomize", Randomization, randomize),
        reward=_params("reward", RewardParams, reward),
        scenario=scen,
        residual=residual,
    )
