"""The paper's controller as a policy acting on the environment's observations only.

``reference_policy(env)`` returns the stage that the environment's action level leaves
to the policy: the PD of eq. (27) for ``"torque"``, the DPD of eqs. (5), (14), (16) with
its proximity zone for ``"velocity"``. It decodes the observation through the
environment's :class:`~swarm_env.observation.ObsLayout`, so it sees exactly what a learned
policy sees, and offers both a PettingZoo dict call and stable-baselines3's ``predict``.
The control laws are the compiled ones the simulator runs
(:func:`swarm_env.controllers.policy_torque` with the law of eq. 27 or a stronger one,
:func:`~swarm_env.controllers.policy_velocity`).
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from swarm_env import controllers as ctl
from swarm_env.config import TaskParams
from swarm_env.observation import ObsLayout

__all__ = ["ANALYTIC", "BEST_GAINS", "LEVELS", "TRACKERS", "TRACKER_GAINS", "DPDPolicy", "ReferencePolicy",
           "TrackerPolicy", "ZeroPolicy", "analytic_policy", "is_analytic", "read_gains", "reference_policy",
           "same_world", "tuned_gains"]

#: the analytic policies by name, as ``baselines.compare --policies`` and
#: ``baselines.benchmark --policies`` take them; ``dpd_tuned:PATH`` names a gains file of
#: ``baselines.tune``, ``KIND@FILE`` a tracker with the gains of ``baselines.regimes tune``
ANALYTIC = ("reference", "pd_ff", "computed_torque", "sliding_mode", "zero", "dpd_100hz", "dpd_tuned")
#: the torque-level trackers of :class:`TrackerPolicy` and their laws
TRACKERS = {"pd_ff": ctl.LAW_PD_FF, "computed_torque": ctl.LAW_COMPUTED_TORQUE,
            "sliding_mode": ctl.LAW_SLIDING_MODE}
#: the gains each tracker takes (``TrackerPolicy(task, kind, **gains)``); unset ones default
#: to :meth:`TrackerPolicy.default_gains`
TRACKER_GAINS = {"pd_ff": ("k_p", "k_d"), "computed_torque": ("k_p", "k_d"),
                 "sliding_mode": ("lam", "k_s", "phi")}
#: the action levels at which each analytic policy is a baseline of its own (a table of
#: another level leaves it out): the trackers replace stage 2, ``dpd_100hz`` stage 1
LEVELS = {"reference": ("torque", "velocity"), "pd_ff": ("torque",), "computed_torque": ("torque",),
          "sliding_mode": ("torque",), "zero": ("torque", "velocity"), "dpd_100hz": ("velocity",),
          "dpd_tuned": ("torque", "velocity")}
#: the gains file ``dpd_tuned`` reads by default: what ``make tune`` writes
#: (``python -m baselines.tune --out docs/results/tune_formation``)
BEST_GAINS = Path(__file__).resolve().parents[1] / "docs" / "results" / "tune_formation" / "best_gains.json"
#: the gains of a gains file, by section of the config (the names of ``baselines.tune.SPACE``)
_GAIN_SECTIONS = {"k_dp": ("dpd", "k_dp"), "k_dd": ("dpd", "k_dd"), "lam": ("dpd", "lam"),
                  "k_p": ("pd", "k_p"), "k_d": ("pd", "k_d")}


def is_analytic(spec: str) -> bool:
    """``spec`` names an analytic policy (one of :data:`ANALYTIC`, ``dpd_tuned:PATH``, or a
    tuned tracker ``KIND@FILE``)."""
    if spec in ANALYTIC or spec.startswith("dpd_tuned:"):
        return True
    return "@" in spec and spec.split("@", 1)[0] in TRACKERS


class ReferencePolicy:
    """The paper's controller behind the policy interface.

    Args:
        task: the task (action level, gains, limits) the observations come from.
    """

    name = "reference"
    law = ctl.LAW_PD  # the tracking law at the torque level
    k_p = k_d = None  # the tracking law's gains: the task's PD gains unless a tracker sets them
    extra = np.zeros(3)  # the extra parameters of :func:`swarm_env.controllers.policy_torque`

    def __init__(self, task: TaskParams):
        self.task = task
        self.layout = ObsLayout(task)
        cfg = task.config
        self.action_level = task.action_level
        self.pd = cfg.pd
        self.dpd = cfg.dpd
        # nominal constants: the policy does not know a randomised robot's true ones
        self.u_max = float(cfg.robot.motor.u_max)
        self.cmd_scale = np.array([cfg.dpd.v_max, cfg.beta_dot_max])
        self.coef = cfg.robot.coefficients()  # nominal: not a randomised robot's true ones
        #: the scenario's navigational terms (leader, goal, obstacles) at the velocity level
        self.nav_p, self.nav_i = ctl.nav_arrays(task, self.layout)

    def _flat(self, obs: np.ndarray) -> np.ndarray:
        """Observations ``(..., D)`` as a contiguous ``(M, D)`` float32 array; a wrong ``D`` raises."""
        if obs.shape[-1] != self.layout.size:
            raise ValueError(f"observation has {obs.shape[-1]} entries; this policy's layout has "
                             f"{self.layout.size}")
        return np.ascontiguousarray(obs.reshape(-1, self.layout.size), dtype=np.float32)

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Actions ``(..., 2)`` float32 for observations ``(..., D)``: in ``[-1, 1]``, or in a
        residual task (``TaskParams.residual``) this law less the stage inside the env
        (so the reference's residual is exactly zero)."""
        obs = np.asarray(obs)
        flat = self._flat(obs)
        a = self._law(flat)
        if self.task.residual:
            a = a - ReferencePolicy._law(self, flat, ctl.LAW_PD)
        return a.reshape(obs.shape[:-1] + (2,))

    def _law(self, flat: np.ndarray, law: int | None = None) -> np.ndarray:
        """This policy's law on observations ``(M, D)`` (at the torque level the tracking law
        ``law``, default its own): normalised actions ``(M, 2)``."""
        L = self.layout
        law = self.law if law is None else law
        if self.action_level == "torque":  # eq. (27), or a stronger law of a subclass
            c = self.coef
            own = law == self.law
            k_p = self.k_p if own and self.k_p is not None else self.pd.k_p
            k_d = self.k_d if own and self.k_d is not None else self.pd.k_d
            return ctl.policy_torque(flat, L.start("e_t"), float(L.scales["e_t"]), L.start("q_dot"),
                                     float(L.scales["q_dot"]), L.start("q_dot_d"), float(L.scales["q_dot_d"]),
                                     law, float(k_p), float(k_d), float(c.m11), float(c.m12),
                                     float(c.a4), float(c.b), float(c.f), float(c.eps_f), self.u_max,
                                     self.extra)
        # eqs. (5), (14), (16); the error vector is observed in the robot frame
        d = self.dpd
        eps = d.zone(self.task.config.swarm.delta)
        return ctl.policy_velocity(flat, L.start("e_vec"), float(L.scales["e_vec"]), L.start("psi"),
                                   float(L.scales["psi"]), L.start("cmd"), d.k_dp, d.k_dd, d.lam, eps,
                                   d.eps_p_exit * eps, float(self.cmd_scale[0]), float(self.cmd_scale[1]),
                                   self.nav_p, self.nav_i)

    def __call__(self, observations: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """PettingZoo loops: ``actions = policy(observations)``."""
        agents = list(observations)
        if not agents:
            return {}
        acts = self.act(np.stack([observations[a] for a in agents]))
        return {a: acts[i] for i, a in enumerate(agents)}

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, None]:
        """stable-baselines3's protocol: ``(actions, None)`` for a batch of observations."""
        return self.act(observation), None


class TrackerPolicy(ReferencePolicy):
    """A stronger stage 2 than the paper's PD, behind the same interface (torque level).

    ``"pd_ff"``: the paper's gains with desired-speed feed-forward,
    ``u = k_P e_t + k_D (q̇_d − q̇)`` (:func:`swarm_env.controllers.pd_ff`).
    ``"computed_torque"``: inverse dynamics of eq. (26) with the nominal robot's
    coefficients plus that PD per unit inertia (:func:`swarm_env.controllers.computed_torque`).
    ``"sliding_mode"``: the nominal inverse dynamics with a sliding surface
    ``s = ė + λ e`` and a boundary-layer switching term ``K sat(s/φ)``, robust to payloads
    and friction the model does not know (:func:`swarm_env.controllers.sliding_mode`).

    Every constant it uses is nominal (the task's robot, not a randomised robot's).
    ``gains`` override :meth:`default_gains` (the names of :data:`TRACKER_GAINS`);
    ``python -m baselines.regimes tune`` picks them on validation seeds.
    """

    def __init__(self, task: TaskParams, kind: str = "pd_ff", **gains: float):
        if kind not in TRACKERS:
            raise ValueError(f"kind = {kind!r}; allowed {sorted(TRACKERS)}")
        if task.action_level != "torque":
            raise ValueError(f"{kind} is a tracking stage: it acts at action_level 'torque', "
                             f"not {task.action_level!r}")
        unknown = sorted(set(gains) - set(TRACKER_GAINS[kind]))
        if unknown:
            raise ValueError(f"{kind} takes the gains {list(TRACKER_GAINS[kind])}, not {unknown}")
        super().__init__(task)
        self.name = kind
        self.law = TRACKERS[kind]
        g = dict(self.default_gains(task, kind), **gains)
        for k, v in g.items():
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0.0):
                raise ValueError(f"{kind}: gain {k} = {v!r} must be a finite number > 0")
        self.gains = {k: float(v) for k, v in g.items()}
        self.k_p, self.k_d = self.gains.get("k_p"), self.gains.get("k_d")
        if kind == "sliding_mode":
            self.extra = np.array([g["lam"], g["k_s"], g["phi"]], dtype=np.float64)

    @staticmethod
    def default_gains(task: TaskParams, kind: str) -> dict[str, float]:
        """The untuned gains: the paper's ``k_P``, ``k_D``; for the sliding mode
        ``λ = k_P / k_D`` [1/s], ``K`` = a tenth of the voltage limit's torque [N·m] and
        ``φ = 2`` rad/s."""
        pd = task.config.pd
        if kind == "sliding_mode":
            return {"lam": pd.k_p / max(pd.k_d, 1e-9), "k_s": 0.1 * float(task.config.robot.motor.u_max),
                    "phi": 2.0}
        return {"k_p": pd.k_p, "k_d": pd.k_d}


class ZeroPolicy(ReferencePolicy):
    """The do-nothing floor: zero voltage (torque level) or a zero command (velocity level)."""

    name = "zero"

    def _law(self, flat: np.ndarray, law: int | None = None) -> np.ndarray:
        return np.zeros((flat.shape[0], 2), dtype=np.float32)


def tuned_gains(path: str | Path, kind: str) -> dict[str, float]:
    """The gains of tracker ``kind`` in a ``tracker_gains.json`` written by
    ``python -m baselines.regimes tune``. Raises ``ValueError`` naming the file."""
    from swarm_env import strict_json

    path = Path(path)
    try:
        data = strict_json.loads(path.read_text())
        gains = data["trackers"][kind]["gains"]
    except FileNotFoundError:
        raise ValueError(f"{path}: no such gains file") from None
    except (KeyError, TypeError, ValueError) as e:
        raise ValueError(f"{path}: not a tracker_gains.json with gains for {kind!r} ({e})") from None
    return {k: float(v) for k, v in gains.items()}


def read_gains(path: str | Path | None = None) -> tuple[dict[str, float], dict[str, Any]]:
    """``(gains, options)`` of a gains file written by ``baselines.tune`` (default
    :data:`BEST_GAINS`): the tuned gains by the names of ``baselines.tune.SPACE`` and the
    env options they were tuned in. Reads the file's ``gains`` (and, in files written
    before the protocol, ``held_out.tuned.gains``). Raises ``FileNotFoundError`` or
    ``ValueError`` naming the file."""
    path = Path(BEST_GAINS if path is None else path)
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise FileNotFoundError(f"dpd_tuned: no gains file {path} (write one with `make tune` or "
                                f"`python -m baselines.tune --out DIR`, then dpd_tuned:DIR/best_gains.json)"
                                ) from None
    except (OSError, ValueError) as exc:
        raise ValueError(f"dpd_tuned: {path} is not a readable JSON file: {exc}") from None
    gains = data.get("gains") if isinstance(data, dict) else None
    if gains is None and isinstance(data, dict):
        gains = ((data.get("held_out") or {}).get("tuned") or {}).get("gains")
    if not isinstance(gains, dict) or not gains or set(gains) - set(_GAIN_SECTIONS):
        raise ValueError(f"dpd_tuned: {path} holds no gains of {sorted(_GAIN_SECTIONS)} "
                         f"(got {gains!r})")
    bad = {k: v for k, v in gains.items() if not isinstance(v, (int, float)) or not np.isfinite(v) or v <= 0}
    if bad:
        raise ValueError(f"dpd_tuned: {path}: gains must be positive finite numbers, got {bad}")
    return {k: float(v) for k, v in gains.items()}, dict(data.get("options") or {})


def same_world(a: TaskParams, b: TaskParams) -> None:
    """Raise ``ValueError`` unless ``a`` and ``b`` simulate the same worlds: the same robot,
    swarm, physics, time steps, episode, noise, randomisation and scenario (they may differ
    in the controller's gains, the policy's rate and the residual flag, what an analytic
    policy carries of its own)."""
    ca, cb = a.config, b.config
    for name, x, y in [("robot", ca.robot, cb.robot), ("swarm", ca.swarm, cb.swarm), ("sim", ca.sim, cb.sim),
                       ("physics", ca.physics, cb.physics), ("sensing_method", ca.sensing_method,
                                                             cb.sensing_method),
                       ("max_cycles", a.max_cycles, b.max_cycles), ("k_nearest", a.k_nearest, b.k_nearest),
                       ("noise", a.noise, b.noise), ("randomization", a.randomization, b.randomization),
                       ("scenario", a.scenario, b.scenario), ("action_level", a.action_level, b.action_level),
                       ("dpd shaping", dataclasses.replace(ca.dpd, k_dp=1, k_dd=1, lam=1),
                        dataclasses.replace(cb.dpd, k_dp=1, k_dd=1, lam=1))]:
        if x != y:
            raise ValueError(f"a policy's own task differs from the table's in {name}: {x!r} != {y!r}")


class DPDPolicy(ReferencePolicy):
    """The paper's controller with gains and a rate of its own, on the table's worlds.

    At the velocity level it is the DPD of eqs. (5), (14), (16) (with the scenario's terms)
    acting every control period (100 Hz at the default 10 ms period: its own rate, not the
    policy period of the table, e.g. a learned policy's 10 Hz), as a whole command
    (``residual`` off), with ``gains`` (names of ``baselines.tune.SPACE``) in place of the
    paper's. At the torque level it is the PD of eq. (27), with the DPD inside the
    environment running on ``gains`` too (the whole analytic controller, tuned).

    ``self.task`` is the task the policy runs in (:attr:`own_task` says so to
    :func:`baselines.evaluation.evaluate`): the table's, with only the gains, the policy
    period and the residual flag changed, so the seeds, the physics, the noise and the
    horizon are the table's (:func:`same_world`).
    """

    own_task = True

    def __init__(self, task: TaskParams, gains: dict[str, float] | None = None, name: str = "dpd_100hz",
                 source: str | None = None):
        gains = dict(gains or {})
        cfg = task.config
        sections: dict[str, dict[str, float]] = {"dpd": {}, "pd": {}}
        for key, value in gains.items():
            if key not in _GAIN_SECTIONS:
                raise ValueError(f"{name}: unknown gain {key!r}; allowed {sorted(_GAIN_SECTIONS)}")
            section, field = _GAIN_SECTIONS[key]
            sections[section][field] = float(value)
        cfg = dataclasses.replace(cfg, dpd=dataclasses.replace(cfg.dpd, **sections["dpd"]),
                                  pd=dataclasses.replace(cfg.pd, **sections["pd"]))
        own = dataclasses.replace(task, config=cfg, policy_repeat=1, residual=False)
        if task.action_level == "torque":  # the torque level's policy acts every period already
            own = dataclasses.replace(own, policy_repeat=task.policy_repeat)
        super().__init__(own)
        self.table_task = task
        self.name = name
        self.gains = gains
        self.source = source

    @property
    def rate_hz(self) -> float:
        """The rate the policy acts at [Hz]."""
        return 1.0 / self.task.policy_period


def analytic_policy(name: str, task: TaskParams) -> ReferencePolicy:
    """The analytic policy ``name`` (one of :data:`ANALYTIC`, ``dpd_tuned:PATH``, or a tracker
    with tuned gains ``KIND@FILE``: ``computed_torque@results/regimes/tracker_gains.json``) for
    ``task``.

    ``dpd_100hz`` is the paper's DPD at its own rate (every control period) as a whole
    command: at the velocity level beside learned policies of a slower rate; at the torque
    level the environment runs the DPD every period already, and it is the reference there
    (:data:`LEVELS` leaves it out of the torque level's tables). ``dpd_tuned`` is
    :class:`DPDPolicy` with the gains of :data:`BEST_GAINS` (``dpd_tuned:PATH``: of the file
    ``PATH``), at both levels."""
    if name == "dpd_tuned" or name.startswith("dpd_tuned:"):
        path = name.split(":", 1)[1] if ":" in name else None
        gains, _ = read_gains(path)
        return DPDPolicy(task, gains, name=name, source=str(BEST_GAINS if path is None else path))
    if "@" in name:
        kind, file = name.split("@", 1)
        if kind not in TRACKERS:
            raise ValueError(f"policy {name!r}: tuned gains are for the trackers {sorted(TRACKERS)}")
        pol = TrackerPolicy(task, kind, **tuned_gains(file, kind))
        pol.name = f"{kind} (tuned)"
        return pol
    if name == "reference":
        return ReferencePolicy(task)
    if name in TRACKERS:
        return TrackerPolicy(task, name)
    if name == "zero":
        return ZeroPolicy(task)
    if name == "dpd_100hz":  # at the torque level the env's DPD acts every period: the reference's
        return DPDPolicy(task, name="dpd_100hz")
    raise ValueError(f"policy {name!r}; analytic policies: {list(ANALYTIC)} (and dpd_tuned:PATH, KIND@FILE)")


def reference_policy(env: Any) -> ReferencePolicy:
    """The paper's controller for ``env`` (a ParallelEnv, its AEC view, or a VecEnv)."""
    task = getattr(env, "task", None)
    if task is None:
        task = getattr(getattr(env, "unwrapped", None), "task", None)
    if task is None:
        raise TypeError(f"reference_policy: {type(env).__name__} is not a swarm_env environment")
    return ReferencePolicy(task)
