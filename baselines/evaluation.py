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

from swarm_env.metrics import trajectory_metrics
from swarm_env.sim import Trajectory, new_record, trajectories_from_record
from swarm_env.task import BatchedSwarm, TaskParams

__all__ = ["EvalResult", "evaluate"]


@dataclass
class EvalResult:
    """Trajectories and metrics of one policy on ``K`` seeded worlds."""

    seeds: list[int]
    trajectories: list[Trajectory]
    metrics: dict[str, list[float]]  # metric -> one value per seed


def evaluate(policy: Any, task: TaskParams, seeds: list[int], *, progress=None) -> EvalResult:
    """Roll ``policy`` out on ``len(seeds)`` worlds of ``task`` for one episode each."""
    E = len(seeds)
    world = BatchedSwarm(task, E)
    rngs = [seeding.np_random(int(s))[0] for s in seeds]
    obs, _ = world.reset(rngs)
    T = task.max_cycles + 1
    N = task.config.n
    rec = new_record(T, E, N)

    def snapshot_state(k):
        rec["s"][k] = world.state.s
        rec["e_delta"][k] = world.e_delta
        rec["psi"][k] = world.psi
        rec["n_neighbours"][k] = world.sensed.count  # what the robots sensed, as simulate() records

    def snapshot_command(k, applied):
        rec["q_d"][k], rec["q_dot_d"][k], rec["cmd"][k] = applied["q_d"], applied["q_dot_d"], applied["cmd"]
        rec["u"][k], rec["clipped"][k] = applied["u"], applied["clipped"]

    snapshot_state(0)
    for k in range(T - 1):
        act, _ = policy.predict(obs.reshape(E * N, -1), deterministic=True)
        res = world.step(np.asarray(act, dtype=np.float64).reshape(E, N, 2), rngs, info=False)
        snapshot_command(k, world.applied)
        obs = res.obs
        snapshot_state(k + 1)
        if progress is not None:
            progress(k, T - 1)
    # the last sample: the command now in force (torque level) or the last one (velocity)
    last = {"q_d": world.state.q_d, "q_dot_d": world.state.q_dot_d, "cmd": world.state.cmd,
            "u": world.applied["u"], "clipped": np.zeros((E, N), dtype=bool)}
    snapshot_command(T - 1, last)
    trajs = trajectories_from_record(rec, task.config.sim.control_period, task.config)
    per_seed = [trajectory_metrics(tr) for tr in trajs]
    keys = [k for k, v in per_seed[0].items() if isinstance(v, (int, float))]
    metrics = {k: [float(m[k]) for m in per_seed] for k in keys}
    return EvalResult(list(seeds), trajs, metrics)
