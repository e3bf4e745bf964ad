"""The paper's controller as a policy acting on the environment's observations only.

``reference_policy(env)`` returns the stage that the environment's action level leaves
to the policy: the PD of eq. (27) for ``"torque"``, the DPD of eqs. (5), (14), (16) with
its proximity zone for ``"velocity"``. It decodes the observation through the
environment's :class:`~swarm_env.observation.ObsLayout`, so it sees exactly what a learned
policy sees, and offers both a PettingZoo dict call and stable-baselines3's ``predict``.
The control laws are the compiled ones the simulator runs
(:func:`swarm_env.controllers.policy_torque`, :func:`~swarm_env.controllers.policy_velocity`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from swarm_env import controllers as ctl
from swarm_env.config import TaskParams
from swarm_env.observation import ObsLayout

__all__ = ["ReferencePolicy", "reference_policy"]


class ReferencePolicy:
    """The paper's controller behind the policy interface.

    Args:
        task: the task (action level, gains, limits) the observations come from.
    """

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

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Actions ``(..., 2)`` float32 in ``[-1, 1]`` for observations ``(..., D)``."""
        obs = np.asarray(obs)
        if obs.shape[-1] != self.layout.size:
            raise ValueError(f"observation has {obs.shape[-1]} entries; this policy's layout has "
                             f"{self.layout.size}")
        L = self.layout
        flat = np.ascontiguousarray(obs.reshape(-1, L.size), dtype=np.float32)
        if self.action_level == "torque":  # eq. (27)
            a = ctl.policy_torque(flat, L.start("e_t"), float(L.scales["e_t"]), L.start("q_dot"),
                                  float(L.scales["q_dot"]), self.pd.k_p, self.pd.k_d, self.u_max)
        else:  # eqs. (5), (14), (16); the error vector is observed in the robot frame
            d = self.dpd
            eps = d.zone(self.task.config.swarm.delta)
            a = ctl.policy_velocity(flat, L.start("e_vec"), float(L.scales["e_vec"]), L.start("psi"),
                                    float(L.scales["psi"]), L.start("cmd"), d.k_dp, d.k_dd, d.lam, eps,
                                    d.eps_p_exit * eps, float(self.cmd_scale[0]), float(self.cmd_scale[1]))
        return a.reshape(obs.shape[:-1] + (2,))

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


def reference_policy(env: Any) -> ReferencePolicy:
    """The paper's controller for ``env`` (a ParallelEnv, its AEC view, or a VecEnv)."""
    task = getattr(env, "task", None)
    if task is None:
        task = getattr(getattr(env, "unwrapped", None), "task", None)
    if task is None:
        raise TypeError(f"reference_policy: {type(env).__name__} is not a swarm_env environment")
    return ReferencePolicy(task)
