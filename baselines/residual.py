"""Residual learning over any analytic policy: the learned action corrects the base's.

A config's ``residual_over: SPEC`` (a swarm_env key of ``train.py``'s YAML; ``SPEC`` is an
analytic policy of :func:`baselines.reference.analytic_policy`, tuned trackers
``KIND@FILE`` included) trains a policy whose action ``a`` is added to the base's on the
same observation::

    env action = clip(base(obs) + a, −1, 1)

so a zero action is the base policy exactly, and learning starts from its outcomes. The
base's kind and gains are stored in the model's metadata (``residual_over``), so a
trained model carries everything that rebuilds it (:func:`base_policy`); the file
named by a spec is read once, at training.

This differs from the environment option ``residual=True``, whose base is the stage
inside the env (the paper's PD at the torque level, the DPD at the velocity level).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from swarm_env.config import TaskParams

__all__ = ["base_meta", "base_policy", "residual_vec_env", "combine"]


def base_meta(spec: str, task: TaskParams) -> dict[str, Any]:
    """What the model's metadata keeps of the base ``spec``: its kind and gains."""
    from .reference import TrackerPolicy, analytic_policy

    if not isinstance(spec, str):
        raise ValueError(f"residual_over must be an analytic policy's name, got {spec!r}")
    pol = analytic_policy(spec, task)
    kind = spec.split("@", 1)[0]
    return {"spec": spec, "kind": kind, "gains": dict(pol.gains) if isinstance(pol, TrackerPolicy) else {}}


def base_policy(meta: dict[str, Any], task: TaskParams):
    """The analytic base policy a model's ``residual_over`` metadata describes, for ``task``."""
    from .reference import TRACKERS, TrackerPolicy, analytic_policy

    kind, gains = meta["kind"], meta.get("gains") or {}
    if kind in TRACKERS:
        return TrackerPolicy(task, kind, **gains)
    return analytic_policy(kind, task)


def combine(base_action: np.ndarray, correction: np.ndarray) -> np.ndarray:
    """The action the env receives: ``clip(base + correction, −1, 1)`` as float32."""
    return np.clip(np.asarray(base_action, np.float64) + np.asarray(correction, np.float64), -1.0,
                   1.0).astype(np.float32)


def residual_vec_env(venv: Any, base: Any):
    """``venv`` (a :class:`swarm_env.vec_env.SwarmVecEnv`, raw observations) with actions that
    correct ``base``'s: an SB3 ``VecEnvWrapper`` for training. Put it under ``VecNormalize``
    so the base sees the raw observations it was written for."""
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class ResidualVecEnv(VecEnvWrapper):
        def __init__(self, venv_, base_):
            super().__init__(venv_)
            self.base = base_
            self._obs: np.ndarray | None = None
            self.task = getattr(venv_, "task", None)

        def reset(self):
            self._obs = self.venv.reset()
            return self._obs

        def step_async(self, actions: np.ndarray) -> None:
            if self._obs is None:
                raise RuntimeError("step_async before reset")
            self.venv.step_async(combine(self.base.act(self._obs), actions))

        def step_wait(self):
            obs, rewards, dones, infos = self.venv.step_wait()
            self._obs = obs  # after an episode's end: the next episode's first observation
            return obs, rewards, dones, infos

    return ResidualVecEnv(venv, base)
