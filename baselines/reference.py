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

from typing import Any

import numpy as np

from swarm_env import controllers as ctl
from swarm_env.config import TaskParams
from swarm_env.observation import ObsLayout

__all__ = ["ANALYTIC", "ReferencePolicy", "TrackerPolicy", "ZeroPolicy", "analytic_policy",
           "reference_policy"]

#: the analytic policies by name, as ``baselines.compare --policies`` takes them
ANALYTIC = ("reference", "pd_ff", "computed_torque", "zero")


class ReferencePolicy:
    """The paper's controller behind the policy interface.

    Args:
        task: the task (action level, gains, limits) the observations come from.
    """

    name = "reference"
    law = ctl.LAW_PD  # the tracking law at the torque level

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
            return ctl.policy_torque(flat, L.start("e_t"), float(L.scales["e_t"]), L.start("q_dot"),
                                     float(L.scales["q_dot"]), L.start("q_dot_d"), float(L.scales["q_dot_d"]),
                                     law, self.pd.k_p, self.pd.k_d, float(c.m11), float(c.m12),
                                     float(c.a4), float(c.b), float(c.f), float(c.eps_f), self.u_max)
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
    """

    def __init__(self, task: TaskParams, kind: str = "pd_ff"):
        if kind not in ("pd_ff", "computed_torque"):
            raise ValueError(f"kind = {kind!r}; allowed 'pd_ff', 'computed_torque'")
        if task.action_level != "torque":
            raise ValueError(f"{kind} is a tracking stage: it acts at action_level 'torque', "
                             f"not {task.action_level!r}")
        super().__init__(task)
        self.name = kind
        self.law = ctl.LAW_COMPUTED_TORQUE if kind == "computed_torque" else ctl.LAW_PD_FF


class ZeroPolicy(ReferencePolicy):
    """The do-nothing floor: zero voltage (torque level) or a zero command (velocity level)."""

    name = "zero"

    def _law(self, flat: np.ndarray, law: int | None = None) -> np.ndarray:
        return np.zeros((flat.shape[0], 2), dtype=np.float32)


def analytic_policy(name: str, task: TaskParams) -> ReferencePolicy:
    """The analytic policy ``name`` (one of :data:`ANALYTIC`) for ``task``."""
    if name == "reference":
        return ReferencePolicy(task)
    if name in ("pd_ff", "computed_torque"):
        return TrackerPolicy(task, name)
    if name == "zero":
        return ZeroPolicy(task)
    raise ValueError(f"policy {name!r}; analytic policies: {list(ANALYTIC)}")


def reference_policy(env: Any) -> ReferencePolicy:
    """The paper's controller for ``env`` (a ParallelEnv, its AEC view, or a VecEnv)."""
    task = getattr(env, "task", None)
    if task is None:
        task = getattr(getattr(env, "unwrapped", None), "task", None)
    if task is None:
        raise TypeError(f"reference_policy: {type(env).__name__} is not a swarm_env environment")
    return ReferencePolicy(task)
