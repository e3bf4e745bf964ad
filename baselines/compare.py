"""Compare learned and analytic controllers on the same seeded swarms.

    python -m baselines.compare --policies reference models/ppo_torque/model.zip \\
        --seeds 8 --out results/compare [--randomized] [--n-robots 50]
    python -m baselines.compare --scenario obstacles --action-level velocity \\
        --policies reference models/ppo_obstacles --out results/compare_obstacles

Every policy (the keyword ``reference`` for the paper's controller, or a model written by
``train.py``: SB3's ``model.zip``, an RLlib checkpoint, a TorchRL ``.pt``, or the run
directory of any of them) goes through one code path, :func:`baselines.evaluation.evaluate`,
on the same ``K`` seeded initial swarms. The environment is the one the first model was
trained on (its saved options) unless ``--nominal``, ``--randomized`` or explicit flags say
otherwise. Writes ``comparison.json``, ``comparison.md`` (every metric with its 95 %
interval per policy, and the paired per-seed differences against a baseline),
``metrics.png`` (bars), ``tracking_error.png`` (time series overlaid) and
``formations.png`` (final formations side by side).

The statistics are the benchmark protocol's (``docs/benchmark.md``, :mod:`baselines.stats`,
:func:`estimate`): a per-seed metric is the mean with its BCa bootstrap interval, which stays
inside the values' range (no negative lower bound on a count); a time that may never come
(settling, arrival) is the censored median over every seed, "never" counted as later than
any time, with the fraction of seeds where it came (Wilson). The paired differences are
``policy − baseline`` per seed (:func:`baselines.stats.paired`; times as ``min(t, T)``),
against ``--baseline`` (default: the first analytic policy listed, else the first policy).
For the protocol itself (test seeds, every axis, the strongest baseline by a fixed rule) use
``python -m baselines.benchmark``.

The tables lead with the outcomes of the scenario (:func:`table_rows`): the lattice,
settling, safety, slip and effort in "formation" and "aggregation"; the leader's distance,
the robots lost and the lattice in "leader"; the goal, the arrival and the obstacle
contacts in "obstacles"; with a drawn size (``--n-robots LO:HI``) or failures
(``--failure-rate``) also the robots left active.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from swarm_env import strict_json
from swarm_env.config import SCENARIO_EPISODE, SCENARIOS, make_task

from . import stats
from ._cli import (
    DefaultsHelp,
    UsageError,
    failure_rate,
    positive_float,
    positive_int,
    report_errors,
    robot_count,
)
from ._progress import Progress
from .evaluation import EvalResult, evaluate
from .reference import ANALYTIC, analytic_policy, is_analytic

# the randomised condition of the training issue
RANDOMIZED = {"randomize": {"mass": 0.3, "friction": [0.5, 2.0], "motor": 0.2},
              "range_noise": 0.01, "bearing_noise": 0.01}

# metrics shown in the table, in order, with their direction (lower is better: -1): first
# the outcomes a swarm user cares about (lattice, settling, safety, slip, effort), then the
# diagnostics (tracking errors: the torque-level reward is built from them)
#: every metric a table can show: its label and which way is better (1 higher, -1 lower,
#: 0 neither); the tables below pick and order them
METRICS: dict[str, tuple[str, int]] = {
    "edge_fraction_within_10pct": ("edges within 10 % of δ", 1),
    "edge_error_mean": ("edge error \\|l−δ\\|/δ", -1),
    "convergence_time": ("time to settle [s]", -1),
    "collisions": ("collisions (contact onsets)", -1),
    "contact_time": ("time in contact [pair·s]", -1),
    "overlap_max": ("deepest overlap [m]", -1),
    "slip_fraction": ("wheel-time slipping", -1),
    "effort": ("effort ∫\\|u\\|²dt [N²m²s]", -1),
    "tracking_rmse_speed": ("tracking RMSE q̇ [rad/s]", -1),
    "tracking_rmse_angle": ("tracking RMSE e_t [rad]", -1),
    "clipped_fraction": ("voltage-clipped fraction", -1),
    "e_delta_final_mean": ("final mean e_δ [m]", -1),
    "lyapunov_final_mean": ("final mean V (9)", -1),
    "neighbours_mean": ("neighbours / robot", 0),
    "min_distance": ("min distance [m]", 1),
    "radius_of_gyration": ("radius of gyration [m]", 0),
    "nearest_neighbour_mean": ("mean nearest neighbour [m]", 0),
    "leader_distance_mean": ("followers' centroid to the leader, time mean [m]", -1),
    "leader_distance": ("followers' centroid to the leader at the end [m]", -1),
    "robots_lost": ("followers lost (not connected to the leader) at the end", -1),
    "goal_reached_fraction": ("robots in the goal at the end", 1),
    "arrival_time": ("arrival: 90 % in the goal [s]", -1),
    "obstacle_contacts": ("obstacle contacts (onsets)", -1),
    "obstacle_clearance_min": ("least obstacle clearance [m]", 1),
    "episode_return": ("return per member (the training reward)", 1),
    "n_robots": ("robots drawn for the episode (a leader included)", 0),
    "robots_active": ("members active at the end", 1),
    "robots_stopped": ("robots stopped (failures)", -1),
}


def _rows(*keys: str) -> list[tuple[str, str, int]]:
    """Table rows ``(key, label, better)`` of :data:`METRICS`, in this order."""
    return [(k, *METRICS[k]) for k in keys]


OUTCOMES = _rows("edge_fraction_within_10pct", "edge_error_mean", "convergence_time", "collisions",
                 "contact_time", "overlap_max", "slip_fraction", "effort")
DIAGNOSTICS = _rows("tracking_rmse_speed", "tracking_rmse_angle", "clipped_fraction", "e_delta_final_mean",
                    "lyapunov_final_mean", "neighbours_mean", "min_distance", "radius_of_gyration",
                    "nearest_neighbour_mean")
TABLE = OUTCOMES + DIAGNOSTICS
# the scenarios of the paper's future work: their own outcomes first, then the lattice and safety
LEADER_OUTCOMES = _rows("leader_distance_mean", "leader_distance", "robots_lost",
                        "edge_fraction_within_10pct", "collisions", "overlap_max", "slip_fraction", "effort")
OBSTACLE_OUTCOMES = _rows("goal_reached_fraction", "arrival_time", "obstacle_contacts",
                          "obstacle_clearance_min", "edge_fraction_within_10pct", "collisions",
                          "slip_fraction", "effort")
SCENARIO_DIAGNOSTICS = _rows("edge_error_mean", "convergence_time", "contact_time", "tracking_rmse_speed",
                             "tracking_rmse_angle", "clipped_fraction", "e_delta_final_mean",
                             "neighbours_mean", "min_distance", "radius_of_gyration", "episode_return")
#: with drawn sizes or failures: how many robots there were and how many are left
SIZE_ROWS = _rows("n_robots", "robots_active", "robots_stopped")
#: metrics that are fractions, drawn on [0, 1]
FRACTIONS = ("edge_fraction_within_10pct", "slip_fraction", "clipped_fraction", "goal_reached_fraction")


def table_rows(task) -> tuple[list[tuple[str, str, int]], list[tuple[str, str, int]]]:
    """The outcome and diagnostic rows ``(metric, label, direction)`` of ``task``'s tables:
    :data:`OUTCOMES` and :data:`DIAGNOSTICS` in the paper's scenarios; the scenario's own
    outcomes in "leader" and "obstacles"; and :data:`SIZE_ROWS` among the outcomes where
    robots can be missing (a drawn size or failures)."""
    sc = task.scenario
    if sc.has_leader:
        outcomes, diagnostics = list(LEADER_OUTCOMES), list(SCENARIO_DIAGNOSTICS)
    elif sc.has_goal:
        outcomes, diagnostics = list(OBSTACLE_OUTCOMES), list(SCENARIO_DIAGNOSTICS)
    else:
        outcomes, diagnostics = list(OUTCOMES), list(DIAGNOSTICS)
    if sc.n_robots_min is not None or sc.failure_rate > 0:
        outcomes += SIZE_ROWS
    return outcomes, diagnostics


#: times that may never come: censored medians, with the fraction of seeds where they came
TIMES = ("convergence_time", "arrival_time")


def estimate(key: str, values: list[float], horizon: float) -> stats.Estimate:
    """The protocol's estimate of metric ``key`` over per-seed ``values``: for
    :data:`TIMES` the censored median over every seed (``nan`` = never; ``inf`` where the
    median is never), else the mean of the finite values with its BCa bootstrap interval."""
    if key in TIMES:
        return stats.censored_median(values)
    return stats.bootstrap(values, "mean")


def _paired_values(key: str, values: list[float], horizon: float) -> np.ndarray:
    v = np.asarray(values, dtype=np.float64)
    if key in TIMES:  # min(t, T), never = T: the restricted mean's per-seed values
        return np.minimum(np.where(np.isfinite(v), v, horizon), horizon)
    return v


def paired_difference(key: str, a: list[float], b: list[float], horizon: float) -> stats.Estimate:
    """The paired per-seed difference ``a − b`` of metric ``key`` (:func:`baselines.stats.paired`;
    times as ``min(t, T)`` with never = ``T``)."""
    return stats.paired(_paired_values(key, a, horizon), _paired_values(key, b, horizon))


def _fmt_estimate(key: str, values: list[float], horizon: float) -> str:
    est = estimate(key, values, horizon)
    if est.n == 0:
        return "—"
    text = est.fmt(4)
    if key in TIMES:
        came = int(np.sum(np.isfinite(np.asarray(values, dtype=np.float64))))
        w = stats.wilson(came, len(values))
        text += f"; {came} of {len(values)} ({w.lo:.2f}–{w.hi:.2f})"
    else:
        k = int(np.sum(np.isfinite(np.asarray(values, dtype=np.float64))))
        if k < len(values):
            text += f" (n={k})"
    return text


def ci95(values: list[float]) -> tuple[float, float, int]:
    """Mean and half-width of the 95 % confidence interval (Student t), over finite values.

    Kept for callers outside the tables; the tables use :func:`estimate` (intervals that
    stay inside their range)."""
    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], dtype=float)
    n = v.size
    if n == 0:
        return math.nan, math.nan, 0
    if n == 1:
        return float(v[0]), math.nan, 1
    from scipy.stats import t

    return float(v.mean()), float(t.ppf(0.975, n - 1) * v.std(ddof=1) / math.sqrt(n)), n


def resolve_options(args: argparse.Namespace, metas: list[dict[str, Any]]) -> dict[str, Any]:
    if metas:
        opts = dict(metas[0]["env_options"])
    else:
        opts = {"action_level": args.action_level or "torque"}
    if args.nominal:
        for k in ("randomize", "range_noise", "bearing_noise", "dropout"):
            opts.pop(k, None)
    if args.randomized:
        opts.update(RANDOMIZED)
    if args.action_level is not None:
        opts["action_level"] = args.action_level
    if args.scenario is not None:
        opts["scenario"] = args.scenario
    if args.n_robots is not None:  # N, or a (lo, hi) range drawn at each reset (a list in JSON)
        pair = isinstance(args.n_robots, tuple)
        opts["n_robots"] = list(args.n_robots) if pair else args.n_robots
        hi = args.n_robots[1] if pair else args.n_robots
        # keep the density of the start: the disc grows with sqrt(N) (of the largest swarm drawn)
        base = make_task(**{k: v for k, v in opts.items() if k != "n_robots"}).config.swarm
        opts.setdefault("init_radius", base.init_radius * math.sqrt(hi / base.n_robots))
    if args.failure_rate is not None:
        opts["failure_rate"] = args.failure_rate
    if args.episode_seconds is not None:
        opts["episode_seconds"] = args.episode_seconds
    return opts


def load_policies(specs: list[str], task) -> list[tuple[str, Any]]:
    """``(name, policy)`` for each spec: a name of :data:`baselines.reference.ANALYTIC` or a
    path to a trained model (``model.zip``, an RLlib checkpoint, a TorchRL ``.pt``, or the
    run directory of any of the three: :func:`baselines.policies.load_policy`)."""
    out = []
    for spec in specs:
        if is_analytic(spec):
            pol = analytic_policy(spec, task)
            if spec == "reference":
                stage = "PD" if task.action_level == "torque" else "DPD"
                out.append((f"reference (paper's {stage})", pol))
            else:
                out.append((spec, pol))
        else:
            from .policies import load_policy

            pol = load_policy(spec, task)
            name = pol.name
            if re.match(r"seed_\d+", name):  # one run of several seeds: name the method too
                run = Path(spec) if Path(spec).is_dir() else Path(spec).parent
                if run.name == name.split(" ")[0]:
                    name = f"{run.parent.name}/{name}"
            out.append((name, pol))
    # two models of the same name (run directories named alike): tell them apart by position
    names = [n for n, _ in out]
    return [(f"{n} ({i + 1})" if names.count(n) > 1 else n, p) for i, (n, p) in enumerate(out)]


def write_table(results: dict[str, EvalResult], path: Path, header: list[str],
                rows_of: tuple[list, list] = (OUTCOMES, DIAGNOSTICS), baseline: str | None = None,
                horizon: float = math.inf) -> str:
    """The markdown tables (outcomes, diagnostics; with ``baseline`` the paired differences
    of the outcomes against it) into ``path``; returns the text."""
    names = list(results)
    lines = list(header)
    for title, rows in zip(("Outcomes", "Diagnostics"), rows_of, strict=True):
        lines += ["", f"**{title}**", "", "| metric | " + " | ".join(names) + " |",
                  "|---|" + "---|" * len(names)]
        for key, label, _ in rows:
            cells = [_fmt_estimate(key, results[n].metrics.get(key, []), horizon) for n in names]
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
    others = [n for n in names if n != baseline]
    if baseline is not None and others:
        lines += ["", f"**Paired differences against {baseline}** (policy − baseline per seed, mean "
                  "[95 % BCa interval]; times as min(t, T); **bold** where the interval excludes 0)", "",
                  "| metric | " + " | ".join(others) + " |", "|---|" + "---|" * len(others)]
        for key, label, _ in rows_of[0]:
            cells = []
            for n in others:
                d = paired_difference(key, results[n].metrics.get(key, []),
                                      results[baseline].metrics.get(key, []), horizon)
                cells.append("—" if d.n == 0 else (f"**{d.fmt(3)}**" if d.excludes_zero() else d.fmt(3)))
            lines.append(f"| Δ {label} | " + " | ".join(cells) + " |")
    text = "\n".join(lines) + "\n"
    path.write_text(text)
    return text


def _scene_trajectory(result: EvalResult, task, k: int = 0):
    """Seed ``k``'s trajectory with its scene (roles, obstacles, goal, the leader's path) for
    :func:`swarm_env.plotting.plot_swarm`, where the simulator offers
    :class:`swarm_env.sim.ScenarioTrajectory`; else the plain trajectory."""
    import dataclasses

    from swarm_env import sim

    tr = result.trajectories[k]
    cls = getattr(sim, "ScenarioTrajectory", None)
    if cls is None or not result.scene or task.scenario.kind == "lattice":
        return tr
    sc = task.scenario
    leader_ref = sim.leader_reference(task, tr.t)
    try:
        return cls(**{f.name: getattr(tr, f.name) for f in dataclasses.fields(sim.Trajectory)},
                   roles=result.scene[k]["roles"], geo=result.scene[k]["geo"], leader_ref=leader_ref,
                   scenario=json.loads(json.dumps(dataclasses.asdict(sc))))
    except TypeError:  # another ScenarioTrajectory than this code knows: the plain drawing
        return tr


def figures(results: dict[str, EvalResult], out: Path, task=None) -> list[Path]:
    from swarm_env.plotting import plot_swarm, require_matplotlib

    plt = require_matplotlib()
    names = list(results)
    paths = []
    # metric bars: the outcomes
    outcomes, diagnostics = table_rows(task) if task is not None else (OUTCOMES, DIAGNOSTICS)
    labels = dict((k, lab.replace("\\", "")) for k, lab, _ in outcomes + diagnostics)
    cols = 4
    rows = -(-len(outcomes) // cols)
    fig, axs = plt.subplots(rows, cols, figsize=(15, 3.5 * rows), squeeze=False)
    for ax in axs.flat[len(outcomes):]:
        ax.axis("off")
    horizon = task.episode_seconds if task is not None else math.inf
    for ax, (key, _, _) in zip(axs.flat, outcomes, strict=False):
        ests = [estimate(key, results[n].metrics.get(key, []), horizon) for n in names]
        ax.set_title(labels[key] + (" (median)" if key in TIMES else ""), fontsize=9)
        ax.set_xticks(range(len(names)), [n[:22] for n in names], rotation=25, ha="right", fontsize=8)
        if all(e.n == 0 or not math.isfinite(e.value) for e in ests):
            ax.text(0.5, 0.5, "undefined or never on every seed\n(e.g. never settled)",
                    transform=ax.transAxes, ha="center", va="center", fontsize=9, color="0.4")
            continue
        # the intervals stay inside the values' range; "never" (an infinite bound) is drawn to the top
        top = max(e.value for e in ests if math.isfinite(e.value))
        top = max([top] + [e.hi for e in ests if math.isfinite(e.hi)])
        means = [e.value if math.isfinite(e.value) else 0.0 for e in ests]
        lo = [m - e.lo if math.isfinite(e.lo) and math.isfinite(e.value) else 0.0
              for m, e in zip(means, ests, strict=True)]
        hi = [(e.hi if math.isfinite(e.hi) else top) - m if math.isfinite(e.value) else 0.0
              for m, e in zip(means, ests, strict=True)]
        if key in FRACTIONS:
            ax.set_ylim(0.0, 1.0)
        ax.bar(range(len(names)), means, yerr=[lo, hi], color=[f"C{i}" for i in range(len(names))], capsize=4)
        for i, e in enumerate(ests):
            if not math.isfinite(e.value):
                ax.text(i, 0.0, "never", ha="center", va="bottom", fontsize=7)
            elif key not in TIMES and e.n < len(results[names[i]].seeds):
                ax.text(i, 0.0, f"n={e.n}", ha="center", va="bottom", fontsize=7)
        ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    paths.append(out / "metrics.png")
    fig.savefig(paths[-1], dpi=110, bbox_inches="tight")
    plt.close(fig)
    # tracking error time series, seed 0, mean over robots and wheels
    fig, axs = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for i, n in enumerate(names):
        tr = results[n].trajectories[0]
        w_err = np.sqrt(np.mean((tr.q_dot_d[:-1] - tr.q_dot[1:]) ** 2, axis=(1, 2)))
        e_t = np.sqrt(np.mean((tr.q_d[:-1] - tr.q[1:]) ** 2, axis=(1, 2)))
        axs[0].plot(tr.t[1:], w_err, color=f"C{i}", lw=0.9, label=n)
        axs[1].plot(tr.t[1:], e_t, color=f"C{i}", lw=0.9, label=n)
    axs[0].set_ylabel("RMS q̇_d − q̇ [rad/s]")
    axs[1].set_ylabel("RMS e_t [rad]")
    axs[1].set_xlabel("t [s]")
    axs[0].legend(fontsize=8)
    for ax in axs:
        ax.grid(alpha=0.3)
    axs[0].set_title(f"tracking error over the swarm, seed {results[names[0]].seeds[0]}")
    fig.tight_layout()
    paths.append(out / "tracking_error.png")
    fig.savefig(paths[-1], dpi=110, bbox_inches="tight")
    plt.close(fig)
    # final formations side by side
    fig, axs = plt.subplots(1, len(names), figsize=(5.2 * len(names), 5.2), squeeze=False)
    for ax, n in zip(axs[0], names, strict=True):
        tr = results[n].trajectories[0] if task is None else _scene_trajectory(results[n], task)
        plot_swarm(tr, ax, title=n)
    fig.tight_layout()
    paths.append(out / "formations.png")
    fig.savefig(paths[-1], dpi=100, bbox_inches="tight")
    plt.close(fig)
    return paths


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m baselines.compare", allow_abbrev=False,
                                 description="Evaluate policies on the same seeded swarms and compare them.",
                                 formatter_class=DefaultsHelp)
    ap.add_argument("--policies", nargs="+", default=["reference"],
                    help="analytic policies (reference: the paper's controller; pd_ff: its PD with "
                         "desired-speed feed-forward; computed_torque: inverse dynamics of eq. (26) plus PD; "
                         "zero: do nothing) and/or trained models of train.py: a model.zip or run directory "
                         "(SB3), an RLlib checkpoint or run directory, a TorchRL .pt or run directory")
    ap.add_argument("--seeds", type=positive_int, default=8,
                    help="number of seeded swarms K (seeds first-seed .. first-seed + K - 1)")
    ap.add_argument("--first-seed", type=int, default=1000,
                    help="first seed (kept apart from the training seeds)")
    ap.add_argument("--out", type=Path, required=True, help="output directory")
    cond = ap.add_mutually_exclusive_group()
    cond.add_argument("--nominal", action="store_true", help="nominal dynamics, no noise")
    cond.add_argument("--randomized", action="store_true",
                      help="randomised dynamics and noise: mass ±30 %%, friction ×0.5–2, motor ±20 %%, "
                           "range and bearing noise 0.01")
    ap.add_argument("--action-level", default=None, choices=["torque", "velocity"],
                    help="override the action level (default: the first model's, else torque)")
    ap.add_argument("--n-robots", type=robot_count, default=None, metavar="N|LO:HI",
                    help="evaluate on a swarm of another size, or of a size drawn in LO:HI per seed (the "
                         "start disc keeps the density of the largest)")
    ap.add_argument("--failure-rate", type=failure_rate, default=None, metavar="R",
                    help="robots that stop per minute per world, in [0, 10000], drawn from each seed's "
                         "generator (default: the first model's, else 0)")
    ap.add_argument("--episode-seconds", type=positive_float, default=None, help="episode length [s]")
    ap.add_argument("--scenario", default=None, choices=list(SCENARIOS),
                    help="scenario: formation, aggregation, leader or obstacles")
    ap.add_argument("--baseline", default=None,
                    help="the policy (a --policies entry) the paired differences are taken against (default: "
                         "the first analytic policy listed, else the first policy)")
    ap.add_argument("--no-figures", action="store_true", help="skip the figures")
    ap.add_argument("--torch-threads", type=positive_int, default=1,
                    help="torch threads for the learned policies' inference (small batches: more "
                         "threads are slower; on a 2-core machine 2 threads made a comparison 8x slower)")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return report_errors("baselines.compare", lambda: _compare(args, argv), (ValueError, ImportError))


def _compare(args: argparse.Namespace, argv: list[str] | None) -> int:
    # everything that can be refused is checked before the output directory exists
    if not args.no_figures:
        from swarm_env.plotting import require_matplotlib

        require_matplotlib()
    try:
        import torch

        torch.set_num_threads(args.torch_threads)
    except ImportError:  # analytic policies only
        pass
    if args.baseline is not None and args.baseline not in args.policies:
        raise UsageError(f"--baseline {args.baseline}: not one of --policies {args.policies}")
    metas = []
    for spec in args.policies:
        if not is_analytic(spec):
            from .policies import load_policy

            try:
                metas.append(load_policy(spec).meta)
            except FileNotFoundError as exc:
                raise FileNotFoundError(f"{exc} (analytic policies: {', '.join(ANALYTIC)})") from None
    options = resolve_options(args, metas)
    task = make_task(**options)
    policies = load_policies(args.policies, task)
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    try:
        args.out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"--out {args.out}: {exc.strerror or exc}") from None
    results: dict[str, EvalResult] = {}
    timing = {}
    for name, pol in policies:
        t0 = time.time()
        with Progress(task.max_cycles, desc=f"{name[:24]:24s}") as bar:
            results[name] = evaluate(pol, task, seeds, progress=lambda k, n: bar.update(1))
        timing[name] = time.time() - t0
    horizon = task.episode_seconds
    spec_of = {n: s for (n, _), s in zip(policies, args.policies, strict=True)}
    base_spec = args.baseline or next((s for s in args.policies if is_analytic(s)), args.policies[0])
    baseline = next(n for n, s in spec_of.items() if s == base_spec)

    def cell(name: str, key: str, values: list[float]) -> dict[str, Any]:
        est = estimate(key, values, horizon)
        out = {"value": est.value, "lo": est.lo, "hi": est.hi, "n": est.n,
               "statistic": "censored median" if key in TIMES else "mean (BCa bootstrap)",
               "mean": est.value, "values": values}
        if key in TIMES:  # "mean": the restricted mean over every seed, never a mean of the survivors
            came = int(np.sum(np.isfinite(np.asarray(values, dtype=np.float64))))
            out["reached"] = stats.wilson(came, len(values)).as_dict()
            out["mean"] = float(np.mean(_paired_values(key, values, horizon)))
        if name != baseline:
            d = paired_difference(key, values, results[baseline].metrics.get(key, []), horizon)
            out["paired"] = d.as_dict() | {"excludes_zero": bool(d.n > 0 and d.excludes_zero())}
        return out

    # the episode each model trained on: a longer horizon here is said in the table
    trained: dict[str, float] = {}
    learned = iter(metas)
    for n, s in spec_of.items():
        if not is_analytic(s):
            opts = next(learned).get("env_options") or {}
            default = SCENARIO_EPISODE[opts.get("scenario", "formation")]
            trained[n] = float(opts.get("episode_seconds", default))
    longer = {n: t for n, t in trained.items() if horizon > t + 1e-9}
    summary = {
        "env_options": options,
        "seeds": seeds,
        "baseline": baseline,
        "policies": {n: {"spec": s, "wall_seconds": timing[n], "trained_episode_seconds": trained.get(n),
                         "longer_horizon_than_trained": n in longer,
                         "metrics": {k: cell(n, k, v) for k, v in results[n].metrics.items()}}
                     for n, s in spec_of.items()},
    }
    (args.out / "comparison.json").write_text(strict_json.dumps(summary, indent=1))
    size = f"{task.n_min}–{task.config.n}" if task.n_min != task.config.n else f"{task.config.n}"
    header = [
        f"# Comparison on {len(seeds)} seeded swarms (seeds {seeds[0]}–{seeds[-1]})",
        "",
        f"Environment options: `{strict_json.dumps(options)}`; "
        f"scenario `{options.get('scenario', 'formation')}`, "
        f"{size} robots, {task.episode_seconds:g} s episodes, action level `{task.action_level}`"
        + (f", {task.scenario.failure_rate:g} failures per minute" if task.scenario.failure_rate > 0 else "")
        + ".",
        "Every cell is the mean [95 % BCa bootstrap interval] over the seeds (`n=` marks metrics undefined "
        "on some seeds); times that may never come (settling, arrival) are censored medians over every "
        "seed (`never` past the horizon) with the seeds where they came (Wilson interval). "
        f"Paired differences against {baseline} (`docs/benchmark.md`).",
        *([f"Judged on {horizon:g} s episodes, longer than trained on: "
           + ", ".join(f"{n} ({t:g} s)" for n, t in longer.items()) + "."] if longer else []),
        f"Command: `python -m baselines.compare {' '.join(argv if argv is not None else sys.argv[1:])}`",
    ]
    text = write_table(results, args.out / "comparison.md", header, table_rows(task), baseline, horizon)
    written = [args.out / "comparison.json", args.out / "comparison.md"]
    if not args.no_figures:
        written += figures(results, args.out, task)
    print(text)
    print("wrote " + ", ".join(str(p) for p in written))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
