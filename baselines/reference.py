"""The paper's controller as a policy acting on the environment's observations only.

``reference_policy(env)`` returns the stage that the environment's action level leaves
to the policy: the PD of eq. (27) for ``"torque"``, the DPD of eqs. (5), (14), (16) with
its proximity zone for ``"velocity"``. It decodes the observation through the
environment's :class:`~swarm_env.task.ObsLayout`, so it sees exactly what a learned
policy sees, and offers both a PettingZoo dict call and stable-baselines3's ``predict``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from swarm_env import controllers as ctl
from swarm_env.task import ObsLayout, TaskParams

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
        if self.action_level == "torque":
            u = ctl.pd_torque(L.decode(obs, "e_t"), L.decode(obs, "q_dot"), self.pd)  # (27)
            a = u / self.u_max
        else:
            e_vec = L.decode(obs, "e_vec")  # robot frame: the heading is 0 there
            e_delta = np.hypot(e_vec[..., 0], e_vec[..., 1])
            psi = L.decode(obs, "psi")[..., 0]
            a = ctl.dpd_command(e_delta, psi, self.dpd) / self.cmd_scale  # (14), (16)
        return np.clip(a, -1.0, 1.0).astype(np.float32)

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
