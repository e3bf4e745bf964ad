"""One evaluation path for every policy: seeded swarms in one batch, recorded and scored.

:func:`evaluate` runs a policy (anything with ``predict(obs) -> (actions, state)``: the
reference, a loaded SB3 model) on ``K`` worlds at once, world ``k`` seeded with
``seeds[k]`` exactly as ``parallel_env(...).reset(seed=seeds[k])`` would be, so every
policy starts from identical swarms. Each world is recorded as a
:class:`swarm_env.sim.Trajectory` and scored with :func:`swarm_env.metrics.trajectory_metrics`.

Swarms that change size are scored over the robots that are there: a world's trajectory
holds only the robots drawn for its episode (``n_robots = (lo, hi)``; ``n_robots`` is then
the drawn size), and where robots failed (``failure_rate``, drawn once per policy period
from the world's generator, as the environments draw them) the metrics that the kernel
defines over the live robots (lattice, settling, tracking, effort, spread) are the
kernel's own world metrics at the episode's end; the physical ones (contacts, overlap,
slip) count every body present, stopped robots too, as the kernel does. The scenarios'
world metrics (``leader_distance``, ``leader_distance_mean``, ``robots_lost`` in
"leader"; ``goal_reached_fraction``, ``arrival_time``, ``obstacle_contacts``,
``obstacle_clearance_min`` in "obstacles"; ``robots_active`` and ``robots_stopped``
wherever robots can be missing) are taken from the kernel at the episode's end.
``episode_return`` is the task's reward summed over the episode, averaged over the swarm's
members (the learning curve's quantity of ``train.py``).

A policy that carries a task of its own (``policy.own_task`` true, ``policy.task`` its
task: :class:`baselines.reference.DPDPolicy`, the DPD at its own rate or with tuned gains)
runs in that task instead of ``task``, on the same seeds; it must simulate the same worlds
(:func:`baselines.reference.same_world`: robot, swarm, physics, steps, horizon, noise,
randomisation, scenario), and may differ only in its gains, its rate and the residual flag.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from gymnasium.utils import seeding

from swarm_env import engine
from swarm_env.batched import BatchedSwarm
from swarm_env.config import TaskParams
from swarm_env.dynamics import ROLE, ROLE_ABSENT, ROLE_ACTIVE, ROLE_LEADER, ROLE_STOPPED
from swarm_env.metrics import trajectory_metrics
from swarm_env.sim import Trajectory, new_record, record_period, trajectories_from_record

__all__ = ["EvalResult", "evaluate", "scenario_metrics", "task_of", "LIVE_METRICS"]

#: metrics the kernel computes over the live robots (members and a leader); where robots
#: stopped mid-episode they are taken from its world metrics, not from the trajectory
LIVE_METRICS = ("edge_error_mean", "edge_fraction_within_10pct", "neighbours_mean", "isolated_robots",
                "convergence_time", "tracking_rmse_speed", "tracking_rmse_angle", "effort",
                "radius_of_gyration")


def scenario_metrics(task: TaskParams) -> tuple[str, ...]:
    """The world metrics of :data:`swarm_env.kernel.WORLD_COLUMNS` that :func:`evaluate`
    adds for ``task``'s scenario (none in the paper's scenarios at a fixed size)."""
    sc = task.scenario
    names: list[str] = []
    if sc.has_leader:
        names += ["leader_distance", "leader_distance_mean", "robots_lost"]
    if sc.has_goal:
        names += ["goal_reached_fraction", "arrival_time", "obstacle_contacts", "obstacle_clearance_min"]
    if sc.has_leader or sc.n_robots_min is not None or sc.failure_rate > 0:
        names += ["robots_active", "robots_stopped"]
    return tuple(names)


@dataclass
class EvalResult:
    """Trajectories and metrics of one policy on ``K`` seeded worlds.

    ``scene`` holds per seed what the figures draw besides the robots: ``roles`` ``(T, n)``
    (the roles of the trajectory's robots at each sample, ``swarm_env.dynamics.ROLE_*``)
    and ``geo`` (the static bodies, ``SwarmState.geo``)."""

    seeds: list[int]
    trajectories: list[Trajectory]
    metrics: dict[str, list[float]]  # metric -> one value per seed
    scene: list[dict[str, Any]] = field(default_factory=list)


def _present_only(tr: Trajectory, present: np.ndarray) -> Trajectory:
    """``tr`` restricted to the robots drawn for the episode (``present``, ``(N,)`` bool)."""
    if present.all():
        return tr
    kw = {}
    for name, value in vars(tr).items():
        if isinstance(value, np.ndarray) and value.ndim >= 2 and value.shape[1] == present.size:
            value = value[:, present]
        kw[name] = value
    cfg = dict(kw["config"])
    cfg["swarm"] = dict(cfg["swarm"], n_robots=int(present.sum()))
    kw["config"] = cfg
    return type(tr)(**kw)


def task_of(policy: Any, task: TaskParams) -> TaskParams:
    """The task ``policy`` runs in on a table of ``task``: its own where it carries one
    (checked to simulate the same worlds), else ``task``."""
    if not getattr(policy, "own_task", False):
        return task
    from .reference import same_world

    same_world(policy.task, task)
    return policy.task


def evaluate(policy: Any, task: TaskParams, seeds: list[int], *, progress=None) -> EvalResult:
    """Roll ``policy`` out on ``len(seeds)`` worlds of ``task`` for one episode each.

    Recorded as :func:`swarm_env.sim.simulate` records: sample ``k`` holds the state at
    ``t[k]``, the command in force over the next period and the input applied over it (the
    last sample's input is the one the policy would apply next).
    """
    task = task_of(policy, task)
    E = len(seeds)
    world = BatchedSwarm(task, E)
    rngs = [seeding.np_random(int(s))[0] for s in seeds]
    obs = world.reset(rngs)
    T = task.max_cycles + 1
    N = task.config.n
    rec = new_record(T, E, N)
    roles = np.empty((T, E, N))
    velocity = task.action_level == "velocity"
    repeat = task.policy_repeat  # the policy acts every `repeat` control periods, held between
    chance = world.failure_chance  # failures are drawn once per policy period, after its last period
    returns = np.zeros((E, N))  # the task's reward, summed over the episode
    act = None
    for k in range(T):
        state, out = world.state, world.out
        roles[k] = state.x[..., ROLE]
        if k % repeat == 0:
            act, _ = policy.predict(obs.reshape(E * N, -1), deterministic=True)
            act = np.asarray(act, dtype=np.float64).reshape(E, N, 2)
        elif k % repeat == 1:
            act = np.clip(act, -1.0, 1.0)  # held: clipped and counted once, as the env does
        if k < T - 1:
            world.failure_chance = chance if (k + 1) % repeat == 0 else 0.0
            res = world.step(act, periods=1)
            obs = res.obs
            returns += res.reward
            new_state, after = world.state, world.out
        else:  # the last sample: what the policy would apply next, not applied
            new_state, after = engine.control_period(task, state, act)
        record_period(rec, k, state, new_state if velocity else state, out, after)
        if progress is not None and k < T - 1:
            progress(k, T - 1)
    world.failure_chance = chance
    final = world.out.world_info()  # the world metrics at the episode's end
    extra = scenario_metrics(task)
    trajs = trajectories_from_record(rec, task.config.sim.control_period, task.config)
    per_seed, scene = [], []
    for e, tr in enumerate(trajs):
        present = roles[0, e] != ROLE_ABSENT
        trajs[e] = tr = _present_only(tr, present)
        m = trajectory_metrics(tr)
        members = (roles[0, e] != ROLE_ABSENT) & (roles[0, e] != ROLE_LEADER)
        m["episode_return"] = float(returns[e, members].mean()) if members.any() else float("nan")
        end = roles[-1, e, present]
        if np.any(end == ROLE_STOPPED):  # the kernel's values over the live robots
            for key in LIVE_METRICS:
                m[key] = float(final[key][e])
            live = (end == ROLE_ACTIVE) | (end == ROLE_LEADER)
            m["e_delta_final_mean"] = float(tr.e_delta[-1, live].mean()) if live.any() else float("nan")
            m["e_delta_final_max"] = float(tr.e_delta[-1, live].max()) if live.any() else float("nan")
        for key in extra:
            if key in final:
                m[key] = float(final[key][e])
        if "robots_stopped" in extra:  # from the roles after the last step (its failures included)
            m["robots_active"] = float(np.sum(end == ROLE_ACTIVE))
            m["robots_stopped"] = float(np.sum(end == ROLE_STOPPED))
        per_seed.append(m)
        scene.append({"roles": roles[:, e, present].copy(), "geo": world.state.geo[e].copy()})
    keys = [k for k, v in per_seed[0].items() if isinstance(v, (int, float))]
    metrics = {k: [float(m[k]) for m in per_seed] for k in keys}
    return EvalResult(list(seeds), trajs, metrics, scene)
