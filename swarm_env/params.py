"""Parameters of the robot, its servomotors, the paper's controller and the swarm.

Every parameter lives in a frozen dataclass, typed and stated in SI units, and validated in
``__post_init__`` with a :class:`ValueError` that names the parameter, its value and the
allowed range. Derived quantities (the ``a1 .. a6`` of the wheel-space dynamics, the
reflected motor inertia and damping, the input limit) are properties, computed from the
fields and never stored twice.

Equation numbers refer to the paper (*Robotic swarm self-organisation control*); the model
and our readings of it are fixed in ``docs/model.md``.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

GRAVITY = 9.81  # m/s²

__all__ = [
    "GRAVITY",
    "MAX_ROBOTS",
    "LENGTH_MAX",
    "MU_MIN",
    "INIT_RADIUS_MIN",
    "START_DENSITY_MAX",
    "OptionTypeError",
    "MotorParams",
    "RobotParams",
    "DPDParams",
    "PDParams",
    "SwarmParams",
    "SimParams",
    "PhysicsParams",
    "Coefficients",
    "check_range",
    "check_start_disc",
    "from_kwargs",
]


MAX_ROBOTS = 100_000  # robots per world; memory grows about 1 kB per robot
#: Largest length option [m] (desired distance, sensing range, start disc and separation,
#: arena, range noise): positions and their squares stay finite and finely resolved.
LENGTH_MAX = 1e4
#: Smallest non-zero wheel-floor friction coefficient μ [-] (the traction solve squares
#: the impulse limit μ N dt, which underflows for a vanishing μ; 0 is a frictionless floor).
MU_MIN = 1e-6
#: Smallest start disc [m]: the separated draw compares squared distances, which vanish
#: in a disc of a vanishing radius.
INIT_RADIUS_MIN = 1e-3


class OptionTypeError(TypeError, ValueError):
    """A value of the wrong type for an option (a string, bool or sequence where a number
    belongs). It is both a ``TypeError`` and a ``ValueError``, so either ``except`` catches it."""


def check_number(owner: str, name: str, value: Any, *, integer: bool = False) -> None:
    """Raise :class:`OptionTypeError` unless ``value`` is a real number (an integer if asked).

    Strings (what a YAML file or a command line gives), bools and sequences are refused,
    naming ``owner.name``.
    """
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))
    if ok and integer and not isinstance(value, (int, np.integer)):
        ok = False
    if not ok:
        kind = "an integer" if integer else "a number"
        raise OptionTypeError(f"{owner}.{name} = {value!r} is not {kind} (got {type(value).__name__})")


def check_range(
    owner: str,
    name: str,
    value: Any,
    lo: float = -math.inf,
    hi: float = math.inf,
    *,
    lo_open: bool = False,
    hi_open: bool = False,
    allow_inf: bool = False,
) -> None:
    """Raise ``ValueError`` unless every element of ``value`` lies in the stated interval.

    NaN is always refused, infinities unless ``allow_inf``. The message names
    ``owner.name``, the offending value and the allowed interval, e.g.
    ``RobotParams.r = -0.1 is out of range: allowed (0.0, inf)``. A value that is not a
    number (a string, a bool, a list) raises :class:`OptionTypeError`; numeric numpy
    arrays are checked element by element.
    """
    if isinstance(value, np.ndarray):
        if value.dtype.kind not in "iuf":
            raise OptionTypeError(f"{owner}.{name} has dtype {value.dtype}; a numeric array is needed")
    else:
        check_number(owner, name, value)
    try:
        arr = np.asarray(value, dtype=float)
    except OverflowError:  # a Python int beyond float64, e.g. 10**400
        arr = np.asarray(math.inf if value > 0 else -math.inf)
    ok = ~np.isnan(arr)
    ok &= (arr > lo) if lo_open else (arr >= lo)
    ok &= (arr < hi) if hi_open else (arr <= hi)
    if not allow_inf:
        ok &= np.isfinite(arr)
    if not np.all(ok):
        left = "(" if lo_open else "["
        right = ")" if hi_open or (math.isinf(hi) and not allow_inf) else "]"
        shown = value if arr.ndim == 0 else f"<array, {int(np.sum(~ok))} element(s) out of range>"
        raise ValueError(
            f"{owner}.{name} = {shown!r} is out of range: allowed {left}{lo}, {hi}{right}"
        )


def _positive(owner: str, obj: Any, *names: str) -> None:
    for name in names:
        check_range(owner, name, getattr(obj, name), 0.0, lo_open=True)


def _nonnegative(owner: str, obj: Any, *names: str) -> None:
    for name in names:
        check_range(owner, name, getattr(obj, name), 0.0)


@dataclass(frozen=True)
class MotorParams:
    """A DC servomotor with gearbox driving one wheel, eqs. (23)-(25).

    Attributes:
        K_M: torque constant [N·m/A].
        K_D: back-emf constant [V·s/rad].
        R: armature resistance [Ω].
        J_k: rotor plus gear inertia at the rotor [kg·m²].
        B_k: rotor viscous friction [N·m·s/rad].
        r_k: gear ratio, wheel angle / rotor angle (``Θ_k = α_k / r_k``) [-].
        V_max: armature voltage limit [V]; ``|V_k| ≤ V_max``.
    """

    K_M: float = 0.0234
    K_D: float = 0.0234
    R: float = 2.32
    J_k: float = 1.03e-6
    B_k: float = 1e-6
    r_k: float = 1.0 / 30.0
    V_max: float = 24.0

    def __post_init__(self) -> None:
        _positive("MotorParams", self, "K_M", "R", "r_k", "V_max")
        _nonnegative("MotorParams", self, "K_D", "J_k", "B_k")
        if self.B_k == 0.0 and self.K_D == 0.0:
            raise ValueError("MotorParams.B_k = 0.0 and MotorParams.K_D = 0.0 leave the wheel undamped (its "
                             "no-load speed is unbounded): allowed B_k > 0 or K_D > 0")

    @property
    def J(self) -> float:
        """Rotor inertia reflected to the wheel, ``J = J_k / r_k²`` (25) [kg·m²]."""
        return self.J_k / self.r_k**2

    @property
    def B(self) -> float:
        """Damping reflected to the wheel, ``B = (B_k + K_D K_M / R) / r_k²`` (25) [N·m·s/rad]."""
        return (self.B_k + self.K_D * self.K_M / self.R) / self.r_k**2

    @property
    def u_per_volt(self) -> float:
        """Wheel input per armature volt, ``u_k = K_M / (r_k R) · V_k`` (26) [N·m/V]."""
        return self.K_M / (self.r_k * self.R)

    @property
    def u_max(self) -> float:
        """Largest wheel input, reached at ``V_max`` [N·m]."""
        return self.u_per_volt * self.V_max

    def fastest_factor(self, lo: float, hi: float) -> float:
        """The factor ``k`` in ``[lo, hi]`` on ``K_M`` and ``K_D`` (``Randomization.motor``)
        whose wheel turns fastest at ``V_max`` with no load [-].

        The no-load wheel speed is ``ω(k) = u_max(k) / B(k)``, by eqs. (25), (26)
        ``= (K_M V_max r_k / R) · k / (B_k + K_D K_M k² / R)``: it rises while
        ``c k² < B_k`` (``c = K_D K_M / R``) and falls after, so its maximum over
        ``[lo, hi]`` lies at ``k* = √(B_k / c)`` clipped to the range (``hi`` if ``K_D = 0``,
        ``lo`` if ``B_k = 0``). Exact, no search.
        """
        c = self.K_D * self.K_M / self.R
        k_star = math.inf if c == 0.0 else math.sqrt(self.B_k / c)
        return min(max(k_star, float(lo)), float(hi))


@dataclass(frozen=True)
class RobotParams:
    """A two-wheeled differential-drive robot (Fig. 5) and its motors.

    Wheel 1 is the right wheel, wheel 2 the left one. Point A is the midpoint of the axle.
    Defaults describe a small robot of the paper's 0.15 m diameter (``docs/model.md``).

    Attributes:
        r: wheel radius [m].
        l: half the axle length [m].
        m_c: body mass [kg].
        m_w: mass of one wheel [kg].
        d: distance of the body's centre of mass ahead of A [m].
        body_radius: radius of the body, modelled as a uniform disc for ``I_c`` [m].
        wheel_width: wheel width, for the wheel's diametral inertia [m].
        rolling_lever: rolling-resistance lever arm [m].
        caster_offset: distance of the passive ball caster ahead of A; the robot stands on
            its two wheels and this caster, which carries no traction [m].
        wheel_load_fraction: share of the weight on each driven wheel; ``None`` derives it
            from the statics of the three supports, ``(1 − d_C / caster_offset) / 2``
            with ``d_C = m_c d / m`` the centre of mass ahead of A (0.360 by default) [-].
        eps_f: velocity scale of the smoothed rolling resistance ``tanh(q̇/ε_F)`` [rad/s].
        diameter: collision diameter; two robots collide when their centres are closer [m].
        motor: the servomotor of each wheel.
    """

    r: float = 0.025
    l: float = 0.06
    m_c: float = 1.0
    m_w: float = 0.05
    d: float = 0.02
    body_radius: float = 0.075
    wheel_width: float = 0.01
    rolling_lever: float = 0.001
    caster_offset: float = 0.065
    wheel_load_fraction: float | None = None
    eps_f: float = 0.05
    diameter: float = 0.15
    motor: MotorParams = field(default_factory=MotorParams)

    def __post_init__(self) -> None:
        _positive("RobotParams", self, "r", "l", "m_c", "m_w", "body_radius", "eps_f", "diameter")
        _nonnegative("RobotParams", self, "d", "wheel_width", "rolling_lever")
        if self.wheel_load_fraction is not None:
            check_range("RobotParams", "wheel_load_fraction", self.wheel_load_fraction, 0.0, 0.5)
        else:
            check_range("RobotParams", "caster_offset", self.caster_offset, self.d_c, lo_open=True)
        if not isinstance(self.motor, MotorParams):
            raise OptionTypeError(f"RobotParams.motor = {self.motor!r} is not a MotorParams "
                                  f"(got {type(self.motor).__name__})")

    # Masses and inertias -----------------------------------------------------------------
    @property
    def m(self) -> float:
        """Total mass ``m = m_c + 2 m_w`` [kg]."""
        return self.m_c + 2.0 * self.m_w

    @property
    def md(self) -> float:
        """First moment of mass about A along the heading, ``m d_C = m_c d`` [kg·m]."""
        return self.m_c * self.d

    @property
    def d_c(self) -> float:
        """Distance of the whole robot's centre of mass C ahead of A, ``m_c d / m`` [m]."""
        return self.md / self.m

    @property
    def wheel_share(self) -> float:
        """Share of the weight on each driven wheel in force [-] (``wheel_load_fraction``)."""
        if self.wheel_load_fraction is not None:
            return float(self.wheel_load_fraction)
        return 0.5 * (1.0 - self.d_c / self.caster_offset)

    @property
    def wheel_load(self) -> float:
        """Normal load on each driven wheel, ``share · m g`` [N] (3.88 N by default)."""
        return self.wheel_share * self.m * GRAVITY

    @property
    def I_c(self) -> float:
        """Body yaw inertia about its centre of mass (uniform disc) [kg·m²]."""
        return 0.5 * self.m_c * self.body_radius**2

    @property
    def I_w(self) -> float:
        """Spin inertia of one wheel (uniform disc) [kg·m²]."""
        return 0.5 * self.m_w * self.r**2

    @property
    def I_m(self) -> float:
        """Diametral inertia of one wheel [kg·m²]."""
        return self.m_w * (3.0 * self.r**2 + self.wheel_width**2) / 12.0

    @property
    def I_A(self) -> float:
        """Yaw inertia of the whole robot about A [kg·m²]."""
        return self.I_c + self.m_c * self.d**2 + 2.0 * self.m_w * self.l**2 + 2.0 * self.I_m

    # Coefficients of the wheel-space dynamics (20) ------------------------------------------
    @property
    def a1(self) -> float:
        """``a1 = m r² / 4`` [kg·m²]."""
        return self.m * self.r**2 / 4.0

    @property
    def a2(self) -> float:
        """``a2 = I_A r² / (4 l²)`` [kg·m²]."""
        return self.I_A * self.r**2 / (4.0 * self.l**2)

    @property
    def a3(self) -> float:
        """``a3 = I_w`` [kg·m²]."""
        return self.I_w

    @property
    def a4(self) -> float:
        """``a4 = r³ m_c d / (4 l²)``, scale of the skew Coriolis matrix [kg·m²]."""
        return self.r**3 * self.m_c * self.d / (4.0 * self.l**2)

    @property
    def a5(self) -> float:
        """Rolling-resistance torque of wheel 1, ``a5 = f m g · lever`` [N·m]."""
        return self.wheel_load * self.rolling_lever

    @property
    def a6(self) -> float:
        """Rolling-resistance torque of wheel 2 (equal to ``a5``) [N·m]."""
        return self.a5

    @property
    def M(self) -> np.ndarray:
        """Inertia matrix ``M`` of eq. (20), shape ``(2, 2)`` [kg·m²]."""
        p, s = self.a1 + self.a2 + self.a3, self.a1 - self.a2
        return np.array([[p, s], [s, p]])

    @property
    def MJ(self) -> np.ndarray:
        """``M + J`` of eq. (26), shape ``(2, 2)`` [kg·m²]."""
        return self.M + self.motor.J * np.eye(2)

    @property
    def wheel_speed_no_load(self) -> float:
        """Steady wheel speed at ``V_max`` with no load but the motor damping [rad/s]."""
        return self.motor.u_max / self.motor.B

    def coefficients(self, mu: float = math.inf, **scale: Any) -> Coefficients:
        """The numeric coefficients of eq. (26) and of the bodies, optionally scaled per robot.

        Args:
            mu: the wheel–floor friction coefficient μ; ``inf`` is perfect grip (the
                paper's model). The traction limit of each wheel is ``μ N``.
            **scale: multiplicative factors, scalars or arrays broadcastable to ``(..., N)``
                (domain randomisation): ``mass`` scales every mass and inertia of the robot
                (``a1 .. a4`` and, through the weight, the rolling resistance), ``inertia``
                scales the yaw inertia ``I_A`` (``a2``) on top, ``friction`` scales the
                rolling resistance ``a5, a6``, and ``motor`` scales ``K_M`` and ``K_D``
                together (input per volt and back-emf damping), ``traction`` scales μ. The
                reflected rotor inertia ``J`` is not scaled. Unknown names raise ``TypeError``.
        """
        allowed = {"mass", "inertia", "friction", "motor", "traction"}
        unknown = set(scale) - allowed
        if unknown:
            raise TypeError(f"unknown scale factor(s) {sorted(unknown)}; allowed {sorted(allowed)}")
        for key, value in scale.items():
            check_range("coefficients", key, value, 0.0, lo_open=True)
        k_mass = np.asarray(scale.get("mass", 1.0), dtype=float)
        k_inertia = np.asarray(scale.get("inertia", 1.0), dtype=float)
        k_fric = np.asarray(scale.get("friction", 1.0), dtype=float)
        k_motor = np.asarray(scale.get("motor", 1.0), dtype=float)
        k_trac = np.asarray(scale.get("traction", 1.0), dtype=float)
        check_range("coefficients", "mu", mu, 0.0, allow_inf=True)
        # Mass scales m (a1), I_A (a2) and I_w (a3) alike; inertia scales I_A further.
        a1 = self.a1 * k_mass
        a2 = self.a2 * k_mass * k_inertia
        a3 = self.a3 * k_mass
        mo = self.motor
        J = mo.J
        B = (mo.B_k + (mo.K_D * k_motor) * (mo.K_M * k_motor) / mo.R) / mo.r_k**2
        shape = np.broadcast_shapes(a1.shape, a2.shape, k_fric.shape, k_motor.shape, k_trac.shape)
        i_a = self.I_A * k_mass * k_inertia
        if np.any(i_a <= self.md**2 / self.m * k_mass * (1.0 + 1e-6)):
            low = float(np.min(k_inertia))
            raise ValueError(
                f"coefficients: inertia = {low!r} is out of range: the yaw inertia about A must exceed "
                f"m d_C² (the robot's inertia about its centre of mass stays positive), allowed inertia > "
                f"{self.md**2 / self.m / self.I_A:.4g}"
            )
        with np.errstate(invalid="ignore"):  # inf · 0 is not asked for: μ = inf means no limit
            grip = np.where(np.isinf(mu), np.inf, mu * k_trac * self.wheel_load * k_mass)
        return Coefficients(
            m11=np.broadcast_to(a1 + a2 + a3 + J, shape).astype(float),
            m12=np.broadcast_to(a1 - a2, shape).astype(float),
            a4=np.broadcast_to(self.a4 * k_mass, shape).astype(float),
            b=np.broadcast_to(B, shape).astype(float),
            f=np.broadcast_to(self.a5 * k_fric * k_mass, shape).astype(float),
            eps_f=float(self.eps_f),
            u_per_volt=np.broadcast_to(mo.u_per_volt * k_motor, shape).astype(float),
            v_max=float(mo.V_max),
            r=float(self.r),
            l=float(self.l),
            mass=np.broadcast_to(self.m * k_mass, shape).astype(float),
            md=np.broadcast_to(self.md * k_mass, shape).astype(float),
            I_A=np.broadcast_to(self.I_A * k_mass * k_inertia, shape).astype(float),
            i_wheel=np.broadcast_to(self.a3 * k_mass + J, shape).astype(float),
            grip=np.broadcast_to(grip, shape).astype(float),
        )


@dataclass(frozen=True)
class Coefficients:
    """Numeric form of eq. (26) for the integrator: arrays broadcastable to ``(..., N)``.

    ``[M+J] = [[m11, m12], [m12, m11]]``, ``C(q̇) = a4 (α̇1 − α̇2) [[0, 1], [−1, 0]]``,
    damping ``b`` (the reflected ``B``), rolling resistance ``f ⊙ tanh(q̇/eps_f)``, and the
    input per volt with the voltage limit ``v_max``. The rigid body behind them (for
    contacts and wheel slip, ``docs/model.md`` §5): total mass ``mass``, first moment
    ``md = m d_C`` about A, yaw inertia ``I_A`` about A, a wheel's spin inertia with its
    rotor ``i_wheel = I_w + J``, and the traction limit ``grip = μ N`` of each wheel [N].
    Built by :meth:`RobotParams.coefficients`; robots may differ (domain randomisation).
    """

    m11: np.ndarray
    m12: np.ndarray
    a4: np.ndarray
    b: np.ndarray
    f: np.ndarray
    eps_f: float
    u_per_volt: np.ndarray
    v_max: float
    r: float
    l: float
    mass: np.ndarray
    md: np.ndarray
    I_A: np.ndarray
    i_wheel: np.ndarray
    grip: np.ndarray

    @property
    def det(self) -> np.ndarray:
        """Determinant of ``M + J`` [kg²·m⁴]."""
        return self.m11**2 - self.m12**2

    @functools.cached_property
    def inv11(self) -> np.ndarray:
        """Diagonal entry of ``[M+J]⁻¹`` [1/(kg·m²)]."""
        return self.m11 / self.det

    @functools.cached_property
    def inv12(self) -> np.ndarray:
        """Off-diagonal entry of ``[M+J]⁻¹`` [1/(kg·m²)]."""
        return -self.m12 / self.det

    @property
    def u_max(self) -> np.ndarray:
        """Largest wheel input per robot, at the voltage limit [N·m]."""
        return self.u_per_volt * self.v_max

    @property
    def no_load_speed(self) -> np.ndarray:
        """Each robot's speed at ``V_max`` on both wheels with no load but the motor damping,
        ``r u_max / B`` (eq. 26 at rest, ``M``, ``C`` and ``F`` left out) [m/s]."""
        return self.r * self.u_max / self.b


@dataclass(frozen=True)
class DPDParams:
    """Stage 1 of the paper's controller: the distributed PD (DPD) kinematic controller.

    Eqs. (5), (14), (16), with the practical parts of the paper's summary.

    Attributes:
        k_dp: proportional DPD gain ``k_DP`` of eq. (12) [1/s].
        k_dd: derivative DPD gain ``k_DD`` of eq. (12) [-].
        lam: angular gain ``λ`` of eq. (15) [1/s].
        v_max: saturation of the commanded linear speed, ``|u_v| ≤ v_max`` [m/s].
        wheel_speed_max: limit of each desired wheel speed ``|α̇_kd|``; it bounds ``u_β``
            after ``u_v`` has been saturated [rad/s].
        accel_max: smooth velocity ramp, the largest rate of change of the commanded
            ``u_v`` [m/s²]; ``inf`` disables the ramp.
        eps_p: radius of the proximity zone; where ``e_δ < eps_p`` the robot is commanded
            to stop [m].
        eps_p_exit: hysteresis of the proximity zone: a stopped robot moves again only
            once ``e_δ ≥ eps_p_exit · eps_p``; 1 disables it (the paper's zone, which robots
            entered and left 14 times each on average in the formation run) [-].
        eps_p_per_delta: when given, the zone scales with the desired distance,
            ``eps_p = eps_p_per_delta · δ`` (it replaces ``eps_p``) [-].
        beta_acc_max: angular ramp, the largest rate of change of the commanded ``u_β``
            [rad/s²]; ``inf`` disables it (without it the paper's gains reach
            β̈ ≈ 250 rad/s², which the wheels' grip cannot give).
    """

    k_dp: float = 2.4
    k_dd: float = 1.3
    lam: float = 10.0
    v_max: float = 0.3
    wheel_speed_max: float = 30.0
    accel_max: float = 0.5
    eps_p: float = 0.02
    eps_p_exit: float = 2.0
    eps_p_per_delta: float | None = None
    beta_acc_max: float = 100.0

    def __post_init__(self) -> None:
        _positive("DPDParams", self, "k_dp", "k_dd", "lam", "v_max", "wheel_speed_max")
        check_range("DPDParams", "accel_max", self.accel_max, 0.0, lo_open=True, allow_inf=True)
        check_range("DPDParams", "beta_acc_max", self.beta_acc_max, 0.0, lo_open=True, allow_inf=True)
        _nonnegative("DPDParams", self, "eps_p")
        check_range("DPDParams", "eps_p_exit", self.eps_p_exit, 1.0, 10.0)
        if self.eps_p_per_delta is not None:
            check_range("DPDParams", "eps_p_per_delta", self.eps_p_per_delta, 0.0, 1.0)

    def zone(self, delta: float) -> float:
        """The proximity-zone radius ``ε_p`` in force for a desired distance ``δ`` [m]."""
        return self.eps_p if self.eps_p_per_delta is None else self.eps_p_per_delta * delta


@dataclass(frozen=True)
class PDParams:
    """Stage 2 of the paper's controller: PD tracking of the desired wheel angles, eq. (27).

    ``u = k_P e_t − k_D q̇`` with ``k_P = k_p I`` and ``k_D = k_d I``.

    Attributes:
        k_p: proportional tracking gain [N·m/rad].
        k_d: derivative tracking gain [N·m·s/rad].
        e_t_max: anti-windup bound on the tracking error ``|q_d − q|``: when a wheel
            falls further behind, its desired angle is held at this distance. It is not
            reached by the paper's PD on the nominal robot (its largest error is below
            5 rad), and it keeps a failing learned policy's error finite [rad].
    """

    k_p: float = 3.0
    k_d: float = 0.2
    e_t_max: float = 10.0

    def __post_init__(self) -> None:
        _positive("PDParams", self, "k_p", "e_t_max")
        _nonnegative("PDParams", self, "k_d")


@dataclass(frozen=True)
class SwarmParams:
    """The swarm, its sensing and its initial distribution.

    Attributes:
        n_robots: number of robots ``N``, from 1 to ``MAX_ROBOTS`` (100,000) [-].
        delta: desired distance ``δ`` between neighbours [m].
        sensing_range: sensing range ``SR`` [m]; ``None`` means ``1.2 δ``.
        allow_any_range: accept a sensing range outside ``(δ, δ√3)`` of eq. (4), which
            the aggregation scenario needs; otherwise such a range raises.
        init_radius: robots start uniformly in a disc of this radius about the origin, at
            least ``INIT_RADIUS_MIN`` (1 mm), and wide enough for the separated start,
            ``n (s/2)² ≤ 0.4 init_radius²`` (:func:`check_start_disc`, checked with the
            robot's diameter by ``SwarmConfig``) [m].
        init_min_separation: smallest initial centre distance; ``None`` means one robot
            diameter [m].

    Lengths are at most ``LENGTH_MAX`` (1e4 m).
    """

    n_robots: int = 21
    delta: float = 1.5
    sensing_range: float | None = None
    allow_any_range: bool = False
    init_radius: float = 1.5
    init_min_separation: float | None = None

    def __post_init__(self) -> None:
        check_number("SwarmParams", "n_robots", self.n_robots, integer=True)
        check_range("SwarmParams", "n_robots", self.n_robots, 1, MAX_ROBOTS)
        if not isinstance(self.allow_any_range, bool):
            raise OptionTypeError(f"SwarmParams.allow_any_range = {self.allow_any_range!r} is not a bool")
        check_range("SwarmParams", "delta", self.delta, 0.0, LENGTH_MAX)
        if self.sensing_range is not None:
            check_range("SwarmParams", "sensing_range", self.sensing_range, 0.0, LENGTH_MAX, lo_open=True)
        sr = self.sr
        if not self.allow_any_range and not (self.delta < sr < self.delta * math.sqrt(3.0)):
            raise ValueError(
                f"SwarmParams.sensing_range = {sr!r} is out of range: eq. (4) needs "
                f"delta < SR < delta*sqrt(3), i.e. ({self.delta}, {self.delta * math.sqrt(3.0):.6g}) "
                f"for delta = {self.delta}; pass allow_any_range=True to use it anyway"
            )
        check_range("SwarmParams", "init_radius", self.init_radius, INIT_RADIUS_MIN, LENGTH_MAX)
        if self.init_min_separation is not None:
            check_range("SwarmParams", "init_min_separation", self.init_min_separation, 0.0, LENGTH_MAX)

    @property
    def sr(self) -> float:
        """The sensing range in force, ``SR`` [m] (default ``1.2 δ``)."""
        if self.sensing_range is None:
            if self.delta == 0.0:
                raise ValueError("SwarmParams.sensing_range must be given when delta = 0")
            return 1.2 * self.delta
        return float(self.sensing_range)


#: Largest share of the start disc that the robots' separation discs may cover,
#: ``n (s/2)² / init_radius²`` (``check_start_disc``): the redraw of
#: ``engine.sample_positions`` settles there in a few hundred rounds (measured: 386 rounds at
#: N = 2,000, 485 at N = 20,000), where at 0.5 it did not settle in 10,000 at N = 2,000.
START_DENSITY_MAX = 0.4


def check_start_disc(swarm: SwarmParams, diameter: float) -> float:
    """Raise ``ValueError`` unless the random start of ``swarm`` can be drawn: ``n_robots``
    discs of the separation ``s`` (``init_min_separation``, default one ``diameter``) may
    cover at most ``START_DENSITY_MAX`` of the start disc, ``n (s/2)² ≤ 0.4 init_radius²``.

    Checked at construction (``SwarmConfig``) and by the draw. Returns ``s`` [m].
    """
    n, radius = swarm.n_robots, swarm.init_radius
    sep = diameter if swarm.init_min_separation is None else swarm.init_min_separation
    if n >= 2 and n * (0.5 * sep) ** 2 > START_DENSITY_MAX * radius**2:
        which = "init_min_separation" if swarm.init_min_separation is not None else "one robot diameter"
        raise ValueError(
            f"SwarmParams.init_radius = {radius!r} is too small for n_robots = {n} at a minimum "
            f"separation of {sep} m ({which}): the separated start covers at most "
            f"{START_DENSITY_MAX:g} of the disc; allowed init_radius >= "
            f"{_round_up(0.5 * sep * math.sqrt(n / START_DENSITY_MAX))}"
        )
    return sep


def _round_up(x: float, digits: int = 4) -> str:
    """``x`` to ``digits`` significant digits, rounded up (a bound that the printed value meets)."""
    if x <= 0.0 or not math.isfinite(x):
        return f"{x:g}"
    step = 10.0 ** (math.floor(math.log10(x)) - digits + 1)
    return f"{math.ceil(x / step - 1e-9) * step:.{digits}g}"


@dataclass(frozen=True)
class SimParams:
    """Time discretisation.

    Attributes:
        dt: physics step of the RK4 integrator, in [1e-4, 0.01] s; chosen by the convergence
            test ``tests/test_dynamics.py::test_physics_step_converged`` [s].
        control_period: period at which both controller stages (or a policy) act; their
            output is held over the physics substeps in between, in (0, 1] s and a whole
            multiple of ``dt`` (at most 1000 substeps) [s].
    """

    dt: float = 0.005
    control_period: float = 0.01

    def __post_init__(self) -> None:
        check_range("SimParams", "dt", self.dt, 1e-4, 0.01)
        check_range("SimParams", "control_period", self.control_period, 0.0, 1.0, lo_open=True)
        ratio = self.control_period / self.dt
        if abs(ratio - round(ratio)) > 1e-9 * ratio or not 1 <= round(ratio) <= 1000:
            raise ValueError(
                f"SimParams.control_period = {self.control_period!r} must be a whole multiple "
                f"of dt = {self.dt!r} (ratio {ratio:.6g}), from 1 to 1000 substeps"
            )

    @property
    def substeps(self) -> int:
        """Physics substeps per control period [-]."""
        return int(round(self.control_period / self.dt))


@dataclass(frozen=True)
class PhysicsParams:
    """Solid bodies and wheel traction (our extension of the paper, ``docs/model.md`` §5).

    Robots are rigid discs of ``RobotParams.diameter`` centred at A. Contacts between
    robots, and with static discs and walls, are velocity-level impulses (sequential
    impulses with a position-correction pass); each wheel's traction is Coulomb friction,
    ``|f| ≤ μ N``, solved in the same pass.

    Attributes:
        contacts: robots (and obstacles, walls) are solid; ``False`` lets them pass through
            each other, as in the paper's model.
        traction: each wheel grips only up to ``μ N``; ``False`` is perfect grip (eq. 26
            holds at any force).
        mu: wheel–floor friction coefficient μ (rubber on a hard floor: 0.6-1.0): 0 (a
            frictionless floor) or from ``MU_MIN`` (1e-6) to 1000 (a grip that never gives,
            for tests of the limit) [-].
        contact_iterations: Gauss-Seidel sweeps per physics step over the robots that have a
            contact candidate and their contacts (a robot that touches nothing has its wheels
            solved exactly, without sweeps) [-].
        position_iterations: sweeps of the position correction per physics step [-].
        contact_slop: overlap left to the position correction, a fraction of the
            diameter [-].
        arena_size: side of a square arena of walls centred on the origin, at most
            ``LENGTH_MAX`` (1e4 m); ``None``: no walls [m].
    """

    contacts: bool = True
    traction: bool = True
    mu: float = 0.8
    contact_iterations: int = 16
    position_iterations: int = 4
    contact_slop: float = 0.002
    arena_size: float | None = None

    def __post_init__(self) -> None:
        for name in ("contacts", "traction"):
            if not isinstance(getattr(self, name), bool):
                raise OptionTypeError(f"PhysicsParams.{name} = {getattr(self, name)!r} is not a bool")
        check_range("PhysicsParams", "mu", self.mu, 0.0, 1000.0)
        if 0.0 < self.mu < MU_MIN:
            raise ValueError(
                f"PhysicsParams.mu = {self.mu!r} is out of range: allowed 0 or [{MU_MIN}, 1000.0]"
            )
        for name in ("contact_iterations", "position_iterations"):
            check_number("PhysicsParams", name, getattr(self, name), integer=True)
            check_range("PhysicsParams", name, getattr(self, name), 1, 1000)
        check_range("PhysicsParams", "contact_slop", self.contact_slop, 0.0, 0.02)
        if self.arena_size is not None:
            check_range("PhysicsParams", "arena_size", self.arena_size, 0.0, LENGTH_MAX, lo_open=True)

    @property
    def mu_in_force(self) -> float:
        """μ as the engine uses it: ``inf`` when traction is off [-]."""
        return self.mu if self.traction else math.inf


def from_kwargs(cls: type, owner: str | None = None, **kwargs: Any) -> Any:
    """Build dataclass ``cls`` from keyword arguments; unknown names raise ``TypeError``."""
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(kwargs) - names
    if unknown:
        raise TypeError(
            f"{owner or cls.__name__}: unknown option(s) {sorted(unknown)}; known: {sorted(names)}"
        )
    return cls(**kwargs)
