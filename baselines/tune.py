"""Tuned gains, the paper's future work: Optuna searches the DPD gains (and optionally the PD's).

    python -m baselines.tune --scenario formation --trials 40 --out results/tune
    python -m baselines.tune --scenario formation --trials 40 --out results/tune \\
        --storage postgresql://user@host/db --study-name formation   # several machines, one study

Each trial runs the paper's controller with the trial's gains (``k_DP``, ``k_DD``, ``λ`` of
eqs. 12-16; with ``--tune-pd`` also ``k_P``, ``k_D`` of eq. 27) on the protocol's
*validation* seeds (``baselines.protocol.seeds("validation", K)``, ``--validation-seeds K``,
8 by default: in a measured TPE search the pick on 2 seeds scored 0.026 worse held out than
on validation, on 8 seeds within 0.001, ``docs/benchmark.md``) and scores it by
:func:`objective_value`: the final edge error plus a settling and a collision penalty.
The best gains are then evaluated, beside the paper's, on the *test* seeds
(``protocol.seeds("test", K)``), which the search never saw, with the protocol's
statistics (``baselines.benchmark.outcome_cells``) and the paired per-seed differences
tuned − paper. Writes into ``--out``: ``study.db`` (the default,
embedded SQLite storage; pass ``--storage`` to share a study), ``best_gains.json`` (the
file the ``dpd_tuned`` policy reads: ``gains``, the env ``options`` and the report),
``tuning.md`` (the test report) and ``history.png`` (the optimisation history).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from swarm_env import strict_json
from swarm_env.config import make_task

from . import protocol
from ._cli import DefaultsHelp, UsageError, positive_float, positive_int, report_errors
from .benchmark import OUTCOMES, fmt_cell, outcome_cells, paired_cells
from .evaluation import evaluate
from .reference import ReferencePolicy

#: the search space: name -> (section, field, low, high) on a log scale
SPACE = {
    "k_dp": ("dpd", "k_dp", 0.2, 10.0),
    "k_dd": ("dpd", "k_dd", 0.05, 10.0),
    "lam": ("dpd", "lam", 0.5, 40.0),
    "k_p": ("pd", "k_p", 0.5, 20.0),
    "k_d": ("pd", "k_d", 0.02, 2.0),
}
SETTLE_WEIGHT = 0.1      # per episode length: a run that never settles costs 0.1
COLLISION_WEIGHT = 0.02  # per contact onset


#: the objective of each scenario, as the leaderboard states it
OBJECTIVES = {"formation": "edge_error_mean + 0.1 settle/T + 0.02 collisions (mean over seeds)",
              "aggregation": "edge_error_mean + 0.1 settle/T + 0.02 collisions (mean over seeds)",
              "leader": "leader_distance_mean [m] + 0.02 collisions (mean over seeds)"}


def objective_value(metrics: dict[str, list[float]], episode_seconds: float, scenario: str = "formation"
                    ) -> float:
    """The score to minimise, the mean over seeds of

        edge_error_mean + 0.1 · settle / T + 0.02 · collisions       (formation, aggregation)
        leader_distance_mean + 0.02 · collisions                      (leader)

    where ``settle`` is the convergence time (``T`` when the run never settles) and ``T`` the
    episode length: lattice quality first, then settling and contacts; with a leader, the
    benchmark's primary outcome (the followers' centroid to the leader, time mean [m], which
    a lost follower drives up), then contacts."""
    coll = np.asarray(metrics["collisions"], dtype=float)
    if scenario == "leader":
        dist = np.asarray(metrics["leader_distance_mean"], dtype=float)
        return float(np.mean(dist + COLLISION_WEIGHT * coll))
    err = np.asarray(metrics["edge_error_mean"], dtype=float)
    settle = np.asarray(metrics["convergence_time"], dtype=float)
    settle = np.where(np.isfinite(settle), settle, episode_seconds) / episode_seconds
    err = np.where(np.isfinite(err), err, 1.0)  # no edges at all: as bad as it gets
    return float(np.mean(err + SETTLE_WEIGHT * settle + COLLISION_WEIGHT * coll))


def task_with(options: dict[str, Any], gains: dict[str, float]):
    """The task of ``options`` with ``gains`` (names of :data:`SPACE`) in their sections."""
    opts = dict(options)
    for name, value in gains.items():
        section, field = SPACE[name][:2]
        opts[section] = dict(opts.get(section) or {}, **{field: float(value)})
    return make_task(**opts)


def score(options: dict[str, Any], gains: dict[str, float], seeds: list[int]):
    """``(objective, metrics)`` of the paper's controller with ``gains`` on ``seeds``."""
    task = task_with(options, gains)
    res = evaluate(ReferencePolicy(task), task, seeds)
    scenario = options.get("scenario", "formation")
    return objective_value(res.metrics, task.episode_seconds, scenario), res.metrics


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m baselines.tune", allow_abbrev=False,
                                 formatter_class=DefaultsHelp,
                                 description="Tune the paper's controller gains with Optuna on the "
                                             "protocol's validation seeds; report the best on its test "
                                             "seeds.")
    ap.add_argument("--scenario", default="formation", choices=list(OBJECTIVES), help="scenario")
    ap.add_argument("--trials", type=positive_int, default=40, help="trials to run (added to the study)")
    ap.add_argument("--out", type=Path, required=True, help="output directory")
    ap.add_argument("--storage", default=None,
                    help="Optuna storage URL shared by several machines (default: sqlite:///OUT/study.db)")
    ap.add_argument("--study-name", default=None, help="study name (default: tune_<scenario>)")
    ap.add_argument("--tune-pd", action="store_true", help="also tune k_P and k_D of the PD (eq. 27)")
    ap.add_argument("--validation-seeds", type=positive_int, default=8,
                    help="validation seeds per trial, the first K of the validation split (the objective is "
                         "their mean)")
    ap.add_argument("--test-seeds", type=positive_int, default=16,
                    help="test seeds the result is reported on, the first K of the test split")
    ap.add_argument("--episode-seconds", type=positive_float, default=30.0, help="episode length [s]")
    ap.add_argument("--n-robots", type=positive_int, default=None, help="robots (default: the scenario's)")
    ap.add_argument("--leader-speed", type=positive_float, default=None,
                    help="the leader's peak speed [m/s] (leader; default: the scenario's 0.08)")
    ap.add_argument("--sampler-seed", type=int, default=0, help="seed of Optuna's TPE sampler")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return report_errors("baselines.tune", lambda: _tune(args), (ValueError, ImportError))


def _tune(args: argparse.Namespace) -> int:
    try:
        import optuna
    except ImportError:
        raise ImportError("tuning needs optuna: pip install -e '.[tune]'") from None
    from swarm_env.plotting import require_matplotlib

    plt = require_matplotlib()
    valid = protocol.seeds("validation", args.validation_seeds)
    test = protocol.seeds("test", args.test_seeds)
    options: dict[str, Any] = {"scenario": args.scenario, "episode_seconds": args.episode_seconds}
    if args.n_robots is not None:
        options["n_robots"] = args.n_robots
    if args.leader_speed is not None:
        if args.scenario != "leader":
            raise UsageError(f"--leader-speed {args.leader_speed}: only with --scenario leader")
        options["leader_speed"] = args.leader_speed
    make_task(**options)  # a bad option is refused before anything is written
    names = ["k_dp", "k_dd", "lam"] + (["k_p", "k_d"] if args.tune_pd else [])
    if args.storage is not None:  # a bad URL is refused before OUT exists
        try:
            optuna.storages.get_storage(args.storage)
        except Exception as exc:  # noqa: BLE001 - any driver's error: the URL is the user's
            raise UsageError(f"--storage {args.storage}: {type(exc).__name__}: "
                             f"{' '.join(str(exc).split())[:200]}") from None
    if args.out.exists() and not args.out.is_dir():
        raise UsageError(f"--out {args.out}: exists and is not a directory")
    args.out.mkdir(parents=True, exist_ok=True)
    storage = args.storage or f"sqlite:///{(args.out / 'study.db').resolve()}"
    study = optuna.create_study(study_name=args.study_name or f"tune_{args.scenario}", storage=storage,
                                load_if_exists=True, direction="minimize",
                                sampler=optuna.samplers.TPESampler(seed=args.sampler_seed))
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    paper = {n: getattr(getattr(make_task(**options).config, SPACE[n][0]), SPACE[n][1]) for n in names}
    if not study.trials:  # the paper's gains are the first trial: the search starts from them
        study.enqueue_trial(paper)
    t0 = time.time()

    def objective(trial) -> float:
        gains = {n: trial.suggest_float(n, SPACE[n][2], SPACE[n][3], log=True) for n in names}
        try:
            value, metrics = score(options, gains, valid)
        except ValueError as exc:  # gains the config refuses (e.g. a dt too coarse): pruned
            raise optuna.TrialPruned(str(exc)) from None
        trial.set_user_attr("edges_within_10pct", float(np.nanmean(metrics["edge_fraction_within_10pct"])))
        return value

    def progress(study, trial) -> None:
        best = study.best_value if study.best_trials else math.nan
        value = "pruned" if trial.value is None else f"{trial.value:.4f}"
        sys.stderr.write(f"[tune] trial {trial.number + 1} ({len(study.trials)} in the study), "
                         f"{time.time() - t0:5.0f} s: value {value}, best {best:.4f}\n")

    study.optimize(objective, n_trials=args.trials, callbacks=[progress])
    best = dict(study.best_params)
    # the test report: the paper's gains and the best ones on seeds the search never saw
    rows = OUTCOMES[args.scenario]
    horizon = make_task(**options).episode_seconds
    report = {}
    for label, gains in (("paper", paper), ("tuned", best)):
        value, metrics = score(options, gains, test)
        report[label] = {"gains": gains, "objective": value,
                         "outcomes": outcome_cells([metrics], rows, horizon),
                         "metrics": {k: {"values": v} for k, v in metrics.items()}}
    paired = paired_cells(report["tuned"]["outcomes"], report["paper"]["outcomes"])
    result = {"scenario": args.scenario, "gains": best, "options": options, "storage": storage,
              "study": study.study_name, "trials": len(study.trials), "validation_seeds": valid,
              "test_seeds": test,
              "objective": OBJECTIVES[args.scenario],
              "best_validation_objective": study.best_value,
              "paper_validation_objective": score(options, paper, valid)[0], "test": report,
              "paired_tuned_minus_paper": paired}
    (args.out / "best_gains.json").write_text(strict_json.dumps(result, indent=1))
    def fmt(e):
        return "—" if e is None else fmt_cell(e)

    lines = [f"# Tuned gains, {args.scenario} ({len(study.trials)} trials, Optuna TPE)", "",
             f"Objective on validation seeds {valid[0]}–{valid[-1]}: `{result['objective']}`; reported on "
             f"test seeds {test[0]}–{test[-1]}; value [95 % interval] (`docs/benchmark.md`).", "",
             "| | " + " | ".join(names) + " | validation objective | test objective |",
             "|---|" + "---|" * (len(names) + 2)]
    for label in ("paper", "tuned"):
        g = report[label]["gains"]
        val = result["best_validation_objective" if label == "tuned" else "paper_validation_objective"]
        lines.append(f"| {label} | " + " | ".join(f"{g[n]:.4g}" for n in names)
                     + f" | {val:.4f} | {report[label]['objective']:.4f} |")
    lines += ["", "| test outcome | paper's gains | tuned gains | paired Δ tuned − paper |",
              "|---|---|---|---|"]
    for key, label, _, _ in rows:
        d = paired[key]
        cells = [fmt(report[w]["outcomes"][key]["estimate"]) for w in ("paper", "tuned")]
        delta = "—" if d is None else (f"**{fmt(d)}**" if d["excludes_zero"] else fmt(d))
        lines.append(f"| {label} | " + " | ".join(cells) + f" | {delta} |")
    (args.out / "tuning.md").write_text("\n".join(lines) + "\n")
    # the optimisation history
    values = [t.value for t in study.trials if t.value is not None]
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(range(1, len(values) + 1), values, ".", color="C0", label="trial (validation seeds)")
    ax.plot(range(1, len(values) + 1), np.minimum.accumulate(values), "-", color="C1", label="best so far")
    ax.axhline(result["paper_validation_objective"], color="k", ls="--", lw=0.8, label="the paper's gains")
    ax.set_xlabel("trial")
    ax.set_ylabel("objective (lower is better)")
    ax.set_title(f"Optuna TPE, {args.scenario}")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(args.out / "history.png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    print("\n".join(lines))
    print(f"wrote {args.out / 'best_gains.json'}, {args.out / 'tuning.md'}, {args.out / 'history.png'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
