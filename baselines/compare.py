"""Compare learned and analytic controllers on the same seeded swarms.

    python -m baselines.compare --policies reference models/ppo_torque/model.zip \\
        --seeds 8 --out results/compare [--randomized] [--n-robots 50]
    python -m baselines.compare --scenario obstacles --action-level velocity \\
        --policies reference models/ppo_obstacles --out results/compare_obstacles

Every policy (the keyword ``reference`` for the paper's controller, or a ``model.zip``
written by ``train.py``) goes through one code path, :func:`baselines.evaluation.evaluate`,
on the same ``K`` seeded initial swarms. The environment is the one the first model was
trained on (its saved options) unless ``--nominal``, ``--randomized`` or explicit flags say
otherwise. Writes ``comparison.json``, ``comparison.md`` (every metric as mean ± 95 % CI
per policy), ``metrics.png`` (bars), ``tracking_error.png`` (time series overlaid) and
``formations.png`` (final formations side by side).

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
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from swarm_env import strict_json
from swarm_env.config import SCENARIOS, make_task

from ._cli import UsageError, failure_rate, positive_float, positive_int, report_errors, robot_count
from ._progress import Progress
from .evaluation import EvalResult, evaluate
from .reference import ANALYTIC, analytic_policy
from .training import DefaultsHelp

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


def ci95(values: list[float]) -> tuple[float, float, int]:
    """Mean and half-width of the 95 % confidence interval (Student t), over finite values."""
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
    path to a trained model (``model.zip``, a run directory, an RLlib checkpoint)."""
    out = []
    for spec in specs:
        if spec in ANALYTIC:
            pol = analytic_policy(spec, task)
            if spec == "reference":
                stage = "PD" if task.action_level == "torque" else "DPD"
                out.append((f"reference (paper's {stage})", pol))
            else:
                out.append((spec, pol))
        else:
            from .policies import load_policy

            pol = load_policy(spec, task)
            out.append((pol.name, pol))
    # two models of the same name (run directories named alike): tell them apart by position
    names = [n for n, _ in out]
    return [(f"{n} ({i + 1})" if names.count(n) > 1 else n, p) for i, (n, p) in enumerate(out)]


def write_table(results: dict[str, EvalResult], path: Path, header: list[str],
                rows_of: tuple[list, list] = (OUTCOMES, DIAGNOSTICS)) -> str:
    names = list(results)
    lines = list(header)
    for title, rows in zip(("Outcomes", "Diagnostics"), rows_of, strict=True):
        lines += ["", f"**{title}**", "", "| metric | " + " | ".join(names) + " |",
                  "|---|" + "---|" * len(names)]
        for key, label, _ in rows:
            cells = []
            for n in names:
                m, h, k = ci95(results[n].metrics.get(key, []))
                if k == 0:
                    cells.append("—")
                elif math.isnan(h):
                    cells.append(f"{m:.4g} (n={k})")
                else:
                    cells.append(f"{m:.4g} ± {h:.2g}" + ("" if k == len(results[n].seeds) else f" (n={k})"))
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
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
    for ax, (key, _, _) in zip(axs.flat, outcomes, strict=False):
        stats = [ci95(results[n].metrics.get(key, [])) for n in names]
        ax.set_title(labels[key], fontsize=9)
        ax.set_xticks(range(len(names)), [n[:22] for n in names], rotation=25, ha="right", fontsize=8)
        if all(k == 0 for _, _, k in stats):
            ax.text(0.5, 0.5, "undefined on every seed\n(e.g. never settled)", transform=ax.transAxes,
                    ha="center", va="center", fontsize=9, color="0.4")
            continue
        means = [0.0 if k == 0 else m for m, _, k in stats]
        err = [0.0 if (k == 0 or math.isnan(h)) else h for _, h, k in stats]
        # every outcome is non-negative, and a fraction's interval never leaves [0, 1]
        lo = [min(e, m) for m, e in zip(means, err, strict=True)]
        hi = [min(e, 1.0 - m) for m, e in zip(means, err, strict=True)] if key in FRACTIONS else err
        err = [lo, hi]
        if key in FRACTIONS:
            ax.set_ylim(0.0, 1.0)
        ax.bar(range(len(names)), means, yerr=err, color=[f"C{i}" for i in range(len(names))], capsize=4)
        for i, (_, _, k) in enumerate(stats):
            if k < len(results[names[i]].seeds):
                ax.text(i, 0.0, f"n={k}", ha="center", va="bottom", fontsize=7)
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
                         "zero: do nothing) and/or trained models: a model.zip, a run directory or an RLlib "
                         "checkpoint written by train.py")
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
    metas = []
    for spec in args.policies:
        if spec not in ANALYTIC:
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
    summary = {
        "env_options": options,
        "seeds": seeds,
        "policies": {n: {"spec": s, "wall_seconds": timing[n],
                         "metrics": {k: dict(zip(("mean", "ci95", "n"), ci95(v), strict=True)) | {"values": v}
                                     for k, v in results[n].metrics.items()}}
                     for (n, _), s in zip(policies, args.policies, strict=True)},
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
        "Every cell is the mean ± the half-width of its 95 % confidence interval over the seeds "
        "(Student t); `n=` marks metrics that are undefined for some seeds (e.g. never converged).",
        f"Command: `python -m baselines.compare {' '.join(argv if argv is not None else sys.argv[1:])}`",
    ]
    text = write_table(results, args.out / "comparison.md", header, table_rows(task))
    written = [args.out / "comparison.json", args.out / "comparison.md"]
    if not args.no_figures:
        written += figures(results, args.out, task)
    print(text)
    print("wrote " + ", ".join(str(p) for p in written))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
