"""One evaluation path for every policy: seeded swarms in one batch, recorded and scored.

:func:`evaluate` runs a policy (anything with ``predict(obs) -> (actions, state)``: the
reference, a loaded SB3 model) on ``K`` worlds at once, world ``k`` seeded with
``seeds[k]`` exactly as ``parallel_env(...).reset(seed=seeds[k])`` would be, so every
policy starts from identical swarms. Each world is recorded as a
:class:`swarm_env.sim.Trajectory` and scored with :func:`swarm_env.metrics.trajectory_metrics`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium.utils import seeding

from swarm_env import engine
from swarm_env.batched import BatchedSwarm
from swarm_env.config import TaskParams
from swarm_env.metrics import trajectory_metrics
from swarm_env.sim import Trajectory, new_record, record_period, trajectories_from_record

__all__ = ["EvalResult", "evaluate"]


@dataclass
class EvalResult:
    """Trajectories and metrics of one policy on ``K`` seeded worlds."""

    seeds: list[int]
    trajectories: list[Trajectory]
    metrics: dict[str, list[float]]  # metric -> one value per seed


def evaluate(policy: Any, task: TaskParams, seeds: list[int], *, progress=None) -> EvalResult:
    """Roll ``policy`` out on ``len(seeds)`` worlds of ``task`` for one episode each.

    Recorded as :func:`swarm_env.sim.simulate` records: sample ``k`` holds the state at
    ``t[k]``, the command in force over the next period and the input applied over it (the
    last sample's input is the one the policy would apply next).
    """
    E = len(seeds)
    world = BatchedSwarm(task, E)
    rngs = [seeding.np_random(int(s))[0] for s in seeds]
    obs = world.reset(rngs)
    T = task.max_cycles + 1
    N = task.config.n
    rec = new_record(T, E, N)
    velocity = task.action_level == "velocity"
    repeat = task.policy_repeat  # the policy acts every `repeat` control periods, held between
    act = None
    for k in range(T):
        state, out = world.state, world.out
        if k % repeat == 0:
            act, _ = policy.predict(obs.reshape(E * N, -1), deterministic=True)
            act = np.asarray(act, dtype=np.float64).reshape(E, N, 2)
        elif k % repeat == 1:
            act = np.clip(act, -1.0, 1.0)  # held: clipped and counted once, as the env does
        if k < T - 1:
            obs = world.step(act, periods=1).obs
            new_state, after = world.state, world.out
        else:  # the last sample: what the policy would apply next, not applied
            new_state, after = engine.control_period(task, state, act)
        record_period(rec, k, state, new_state if velocity else state, out, after)
        if progress is not None and k < T - 1:
            progress(k, T - 1)
    trajs = trajectories_from_record(rec, task.config.sim.control_period, task.config)
    per_seed = [trajectory_metrics(tr) for tr in trajs]
    keys = [k for k, v in per_seed[0].items() if isinstance(v, (int, float))]
    metrics = {k: [float(m[k]) for m in per_seed] for k in keys}
    return EvalResult(list(seeds), trajs, metrics)
