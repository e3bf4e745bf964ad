"""Compare learned and analytic controllers on the same seeded swarms.

    python -m baselines.compare --policies reference models/ppo_torque/model.zip \\
        --seeds 8 --out results/compare [--randomized] [--n-robots 50]

Every policy (the keyword ``reference`` for the paper's controller, or a ``model.zip``
written by ``train.py``) goes through one code path, :func:`baselines.evaluation.evaluate`,
on the same ``K`` seeded initial swarms. The environment is the one the first model was
trained on (its saved options) unless ``--nominal``, ``--randomized`` or explicit flags say
otherwise. Writes ``comparison.json``, ``comparison.md`` (every metric as mean ± 95 % CI
per policy), ``metrics.png`` (bars), ``tracking_error.png`` (time series overlaid) and
``formations.png`` (final formations side by side).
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

from swarm_env.config import SCENARIOS, make_task

from ._cli import UsageError, positive_float, positive_int, report_errors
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
OUTCOMES = [
    ("edge_fraction_within_10pct", "edges within 10 % of δ", 1),
    ("edge_error_mean", "edge error \\|l−δ\\|/δ", -1),
    ("convergence_time", "time to settle [s]", -1),
    ("collisions", "collisions (contact onsets)", -1),
    ("contact_time", "time in contact [pair·s]", -1),
    ("overlap_max", "deepest overlap [m]", -1),
    ("slip_fraction", "wheel-time slipping", -1),
    ("effort", "effort ∫\\|u\\|²dt [N²m²s]", -1),
]
DIAGNOSTICS = [
    ("tracking_rmse_speed", "tracking RMSE q̇ [rad/s]", -1),
    ("tracking_rmse_angle", "tracking RMSE e_t [rad]", -1),
    ("clipped_fraction", "voltage-clipped fraction", -1),
    ("e_delta_final_mean", "final mean e_δ [m]", -1),
    ("lyapunov_final_mean", "final mean V (9)", -1),
    ("neighbours_mean", "neighbours / robot", 0),
    ("min_distance", "min distance [m]", 1),
    ("radius_of_gyration", "radius of gyration [m]", 0),
    ("nearest_neighbour_mean", "mean nearest neighbour [m]", 0),
]
TABLE = OUTCOMES + DIAGNOSTICS
#: metrics that are fractions, drawn on [0, 1]
FRACTIONS = ("edge_fraction_within_10pct", "slip_fraction", "clipped_fraction")


def json_ready(value: Any) -> Any:
    """``value`` with every non-finite float replaced by ``None`` (JSON has no NaN)."""
    if isinstance(value, dict):
        return {k: json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v) for v in value]
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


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
    if args.n_robots is not None:
        opts["n_robots"] = args.n_robots
        # keep the density of the start: the disc grows with sqrt(N)
        base = make_task(**{k: v for k, v in opts.items() if k != "n_robots"}).config.swarm
        opts.setdefault("init_radius", base.init_radius * math.sqrt(args.n_robots / base.n_robots))
    if args.episode_seconds is not None:
        opts["episode_seconds"] = args.episode_seconds
    if args.scenario is not None:
        opts["scenario"] = args.scenario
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


def write_table(results: dict[str, EvalResult], path: Path, header: list[str]) -> str:
    names = list(results)
    lines = list(header)
    for title, rows in (("Outcomes", OUTCOMES), ("Diagnostics", DIAGNOSTICS)):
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


def figures(results: dict[str, EvalResult], out: Path) -> list[Path]:
    from swarm_env.plotting import plot_swarm, require_matplotlib

    plt = require_matplotlib()
    names = list(results)
    paths = []
    # metric bars: the outcomes
    labels = dict((k, lab.replace("\\", "")) for k, lab, _ in TABLE)
    fig, axs = plt.subplots(2, 4, figsize=(15, 7))
    for ax, (key, _, _) in zip(axs.flat, OUTCOMES, strict=True):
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
        plot_swarm(results[n].trajectories[0], ax, title=n)
    fig.tight_layout()
    paths.append(out / "formations.png")
    fig.savefig(paths[-1], dpi=100, bbox_inches="tight")
    plt.close(fig)
    return paths


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m baselines.compare",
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
    ap.add_argument("--n-robots", type=positive_int, default=None,
                    help="evaluate on a swarm of another size (the start disc keeps its density)")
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
    (args.out / "comparison.json").write_text(json.dumps(json_ready(summary), indent=1, allow_nan=False))
    header = [
        f"# Comparison on {len(seeds)} seeded swarms (seeds {seeds[0]}–{seeds[-1]})",
        "",
        f"Environment options: `{json.dumps(options)}`; {task.config.n} robots, "
        f"{task.episode_seconds:g} s episodes, action level `{task.action_level}`.",
        "Every cell is the mean ± the half-width of its 95 % confidence interval over the seeds "
        "(Student t); `n=` marks metrics that are undefined for some seeds (e.g. never converged).",
        f"Command: `python -m baselines.compare {' '.join(argv if argv is not None else sys.argv[1:])}`",
    ]
    text = write_table(results, args.out / "comparison.md", header)
    written = [args.out / "comparison.json", args.out / "comparison.md"]
    if not args.no_figures:
        written += figures(results, args.out)
    print(text)
    print("wrote " + ", ".join(str(p) for p in written))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
