"""Task variants where the tracking stage may decide the outcome, and the study that tells.

The paper says "the lower the tracking error, the faster and more accurate the
self-organisation". On the default floor it is not so: tracking error spans a factor of
ten across the analytic trackers with no effect on the lattice (``docs/training.md``).
This module names a few variants (:data:`REGIMES`) and measures, for each, whether the
tracking error of the trackers decides the outcomes a swarm user cares about::

    python -m baselines.regimes study --regimes nominal slippery slippery_payload \\
        --split validation --seeds 16 --out results/regimes
    python -m baselines.regimes tune --regime slippery --out results/regimes   # validation seeds

For every regime it evaluates each tracker (the paper's PD ``reference``, ``pd_ff``,
``computed_torque`` and any other torque-level analytic policy) on the same seeded
swarms (:mod:`baselines.protocol` splits) and reports:

* per tracker: the tracking RMSE of ``q̇`` [rad/s], the settled fraction (Wilson
  interval), the settle time as a censored median and a restricted mean over the horizon
  ("never" counts as later than any time), edges within 10 %, collisions, slip fraction
  and effort (bootstrap intervals, :mod:`baselines.stats`);
* across trackers and seeds: Spearman's rank correlation of the tracking error with each
  outcome and its p-value ("never settled" ranks after every settle time), pooled over all
  (tracker, seed) pairs and within seeds (:func:`rank_correlations`).

A regime *where tracking matters* is one where those correlations are significant on
the test split, within seeds too. The torque level's primary outcome there is fixed here, before any
learned result: :data:`PRIMARY` (the restricted mean settle time, lower is better).
"""

from __future__ import annotations

import argparse
import copy
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats as sps

from swarm_env import strict_json

from . import stats
from .protocol import SPLITS, seeds

__all__ = ["Regime", "REGIMES", "PRIMARY", "OUTCOMES", "SEARCH", "regime_options", "study", "tune",
           "objective", "main"]


@dataclass(frozen=True)
class Regime:
    """A named task variant: environment options on top of the formation task."""

    name: str
    options: dict[str, Any]
    what: str
    tags: tuple[str, ...] = field(default=())


#: the variants measured (``docs/training.md``, "A regime where tracking matters")
REGIMES: dict[str, Regime] = {r.name: r for r in (
    Regime("nominal", {}, "the default floor (μ = 0.8) and robots"),
    Regime("slippery", {"mu": 0.3}, "a slippery floor: wheel–floor friction μ = 0.3"),
    Regime("slippery_payload", {"mu": 0.3, "randomize": {"mass": 0.5, "inertia": 0.5}},
           "μ = 0.3 and payloads: every robot's masses and inertias ×[0.5, 1.5], drawn per reset"),
    Regime("payload", {"randomize": {"mass": 0.5, "inertia": 0.5}},
           "payloads ×[0.5, 1.5] on the default floor"),
    Regime("fast", {"dpd": {"v_max": 0.9}}, "3× faster commands: the DPD's v_max = 0.9 m/s"),
    Regime("slippery_fast", {"mu": 0.3, "dpd": {"v_max": 0.9}}, "μ = 0.3 and v_max = 0.9 m/s"),
)}

#: the torque level's primary outcome in a regime where tracking matters (lower is better)
PRIMARY = "settle_time_restricted"

#: per-seed outcomes, in the order of the tables; the first is the tracking error itself
OUTCOMES = ("tracking_rmse_speed", "settle_time_restricted", "edge_fraction_within_10pct", "collisions",
            "slip_fraction", "effort")
#: higher is better for these (all others: lower)
HIGHER_IS_BETTER = frozenset({"edge_fraction_within_10pct"})


def regime_options(name: str, **extra: Any) -> dict[str, Any]:
    """The environment options of regime ``name`` (a deep copy), updated with ``extra``."""
    if name not in REGIMES:
        raise ValueError(f"regime must be one of {sorted(REGIMES)}, got {name!r}")
    opts = copy.deepcopy(REGIMES[name].options)
    opts.update(extra)
    return opts


def _outcomes(metrics: dict[str, list[float]], horizon: float) -> dict[str, np.ndarray]:
    """Per-seed outcomes of one evaluation: the metrics of :data:`OUTCOMES` and the settle
    times (``nan`` = never) they derive from."""
    t = np.asarray(metrics["convergence_time"], dtype=np.float64)
    out = {"settle_time": t, "settle_time_restricted": np.minimum(np.where(np.isnan(t), np.inf, t), horizon)}
    for k in OUTCOMES:
        if k not in out:
            out[k] = np.asarray(metrics[k], dtype=np.float64)
    return out


def study(regimes: list[str], trackers: list[str], seed_list: list[int], episode_seconds: float = 30.0,
          progress=None) -> dict[str, Any]:
    """Evaluate ``trackers`` (names of :func:`baselines.reference.analytic_policy`, tuned
    ones ``KIND@FILE`` included) in each regime on ``seed_list``; return the per-seed
    outcomes, the summaries and the rank correlations (see the module's docstring)."""
    from swarm_env.config import make_task

    from .evaluation import evaluate
    from .reference import analytic_policy

    report: dict[str, Any] = {"seeds": list(seed_list), "episode_seconds": episode_seconds,
                              "primary": PRIMARY, "regimes": {}}
    for name in regimes:
        task = make_task(**regime_options(name, episode_seconds=episode_seconds))
        if task.action_level != "torque":
            raise ValueError(f"regime {name!r} is not at the torque level")
        per: dict[str, dict[str, np.ndarray]] = {}
        for tr in trackers:
            res = evaluate(analytic_policy(tr, task), task, list(seed_list))
            per[tr] = _outcomes(res.metrics, episode_seconds)
            if progress is not None:
                progress(name, tr)
        report["regimes"][name] = {"what": REGIMES[name].what, "options": REGIMES[name].options,
                                   "trackers": _summaries(per, episode_seconds),
                                   "rank_correlation": rank_correlations(per),
                                   "per_seed": {tr: {k: v.tolist() for k, v in o.items()}
                                                for tr, o in per.items()}}
    return report


#: the gains searched by :func:`tune`, log-uniform ``(lo, hi)`` per gain
SEARCH = {"k_p": (0.3, 30.0), "k_d": (0.02, 2.0), "lam": (1.0, 100.0), "k_s": (0.01, 5.0), "phi": (0.2, 20.0)}


def objective(outcomes: dict[str, np.ndarray]) -> float:
    """What :func:`tune` minimises: the mean over seeds of :data:`PRIMARY` [s] plus the
    mean slip fraction [0-1] as a tie-break (one second per whole slip fraction: where no
    gain settles, the gains that slip less win)."""
    return float(np.mean(outcomes[PRIMARY]) + np.mean(outcomes["slip_fraction"]))


def tune(regime: str, trackers: list[str], seed_list: list[int], trials: int = 30,
         episode_seconds: float = 30.0, sampler_seed: int = 0, progress=None) -> dict[str, Any]:
    """Tune each tracker's gains (:data:`baselines.reference.TRACKER_GAINS`, ranges
    :data:`SEARCH`) in ``regime`` on ``seed_list`` with Optuna's TPE sampler, minimising
    :func:`objective`. The first trial is the default gains, so the result is never worse
    than them on these seeds. Returns what ``tracker_gains.json`` holds."""
    import optuna

    from swarm_env.config import make_task

    from .evaluation import evaluate
    from .reference import TRACKER_GAINS, TrackerPolicy

    task = make_task(**regime_options(regime, episode_seconds=episode_seconds))
    out: dict[str, Any] = {"regime": regime, "options": REGIMES[regime].options, "seeds": list(seed_list),
                           "episode_seconds": episode_seconds, "objective": PRIMARY, "trackers": {}}
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    for kind in trackers:
        names = TRACKER_GAINS[kind]
        default = TrackerPolicy.default_gains(task, kind)

        def score(trial, kind=kind, names=names):
            g = {k: trial.suggest_float(k, *SEARCH[k], log=True) for k in names}
            res = evaluate(TrackerPolicy(task, kind, **g), task, list(seed_list))
            return objective(_outcomes(res.metrics, episode_seconds))

        sampler = optuna.samplers.TPESampler(seed=sampler_seed)
        study_ = optuna.create_study(direction="minimize", sampler=sampler)
        study_.enqueue_trial({k: float(np.clip(default[k], *SEARCH[k])) for k in names})
        for t in range(trials):
            study_.optimize(score, n_trials=1)
            if progress is not None:
                progress(kind, t + 1, trials, study_.best_value)
        out["trackers"][kind] = {"gains": dict(study_.best_params), "objective": float(study_.best_value),
                                 "default_gains": default, "default_objective": float(study_.trials[0].value),
                                 "trials": trials}
    return out


def _summaries(per: dict[str, dict[str, np.ndarray]], horizon: float) -> dict[str, Any]:
    out = {}
    for tr, o in per.items():
        settled = int(np.isfinite(o["settle_time"]).sum())
        s = {"settled": stats.wilson(settled, o["settle_time"].size).as_dict(),
             "settle_time_median": stats.censored_median(o["settle_time"]).as_dict()}
        for k in OUTCOMES:
            s[k] = stats.bootstrap(o[k]).as_dict()
        out[tr] = s
    return out


def rank_correlations(per: dict[str, dict[str, np.ndarray]]) -> dict[str, dict[str, float]]:
    """How the tracking error ranks with every other outcome, two ways:

    * pooled: Spearman's ρ over all (tracker, seed) pairs, with its two-sided p-value;
    * within seeds: Spearman's ρ across the trackers on each seed, averaged over the seeds,
      with the two-sided Wilcoxon signed-rank p-value of the per-seed ρ against 0. This one
      is not fooled by seeds that are hard for every tracker (a swarm that starts spread
      out both tracks worse and settles later whatever tracks it).

    A settle time of "never" is the horizon (:data:`PRIMARY`, restricted)."""
    names = list(per)
    E = np.array([per[k]["tracking_rmse_speed"] for k in names])  # (trackers, seeds)
    out = {}
    for k in OUTCOMES[1:]:
        V = np.array([per[t][k] for t in names])
        ok = np.isfinite(E) & np.isfinite(V)
        row: dict[str, float] = {"rho": float("nan"), "p": float("nan"), "n": int(ok.sum()),
                                 "rho_within": float("nan"), "p_within": float("nan"), "n_within": 0}
        if ok.sum() >= 3 and not np.all(V[ok] == V[ok][0]):
            r = sps.spearmanr(E[ok], V[ok])
            row["rho"], row["p"] = float(r.statistic), float(r.pvalue)
        rhos = []
        for s_ in range(E.shape[1]):
            e, v = E[ok[:, s_], s_], V[ok[:, s_], s_]
            if e.size >= 3 and not np.all(v == v[0]) and not np.all(e == e[0]):
                rhos.append(float(sps.spearmanr(e, v).statistic))
        if rhos:
            row["rho_within"], row["n_within"] = float(np.mean(rhos)), len(rhos)
            if len(rhos) >= 6 and np.any(np.asarray(rhos) != 0.0):
                row["p_within"] = float(sps.wilcoxon(rhos).pvalue)
        out[k] = row
    return out


def _num(v: float | None) -> float:
    """A number of a report, ``None`` (strict JSON's NaN) read back as NaN."""
    return float("nan") if v is None else float(v)


def _estimate(d: dict[str, Any], never: bool = False) -> stats.Estimate:
    """An :class:`~baselines.stats.Estimate` from a report's dict; ``null`` is NaN, or "never"
    (inf) for a censored median."""
    fill = math.inf if never else math.nan
    return stats.Estimate(**{f: x if f == "n" else fill if x is None else float(x) for f, x in d.items()})


def markdown(report: dict[str, Any]) -> str:
    """The study as markdown tables, one per regime."""
    seeds_ = report["seeds"]
    lines = ["# Regimes: does the tracking stage decide the outcome?",
             "",
             f"{len(seeds_)} seeds ({seeds_[0]}–{seeds_[-1]}), {report['episode_seconds']:g} s episodes. "
             "Cells: estimate [95 % interval] over the seeds (bootstrap; settled: Wilson; settle time: "
             "censored median, \"never\" later than any time, and the restricted mean with \"never\" = the "
             "horizon). ρ: Spearman's rank correlation of the tracking RMSE with the outcome over all "
             "(tracker, seed) pairs.",
             ""]
    for name, r in report["regimes"].items():
        lines += [f"## {name}: {r['what']}", "",
                  "| tracker | tracking RMSE of q̇ [rad/s] | settled | settle time, median [s] | "
                  "settle time, restricted mean [s] | edges within 10 % | collisions | slip fraction | "
                  "effort [V²·s] |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for tr, s in r["trackers"].items():
            # strict JSON keeps inf as null: a censored median's null is "never"
            e = {k: _estimate(v, never=k == "settle_time_median") for k, v in s.items()}
            shown = f"{tr.split('@', 1)[0]} (tuned: {tr.split('@', 1)[1]})" if "@" in tr else tr
            lines.append(f"| {shown} | {e['tracking_rmse_speed'].fmt()} | {e['settled'].fmt(2)} | "
                         f"{e['settle_time_median'].fmt()} | {e['settle_time_restricted'].fmt()} | "
                         f"{e['edge_fraction_within_10pct'].fmt(2)} | {e['collisions'].fmt(2)} | "
                         f"{e['slip_fraction'].fmt(2)} | {e['effort'].fmt()} |")
        rc = r["rank_correlation"]
        lines += ["", "ρ of the tracking error with each outcome, pooled over (tracker, seed) pairs and "
                  "(in brackets) within seeds, across trackers, averaged (Wilcoxon p over the seeds): "
                  + "; ".join(f"{k} {_num(v['rho']):+.2f} (p = {_num(v['p']):.2g}) "
                              f"[{_num(v['rho_within']):+.2f}, p = {_num(v['p_within']):.2g}]"
                              for k, v in rc.items()), ""]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    from .reference import TRACKERS

    ap = argparse.ArgumentParser(prog="python -m baselines.regimes", allow_abbrev=False,
                                 description="Measure whether the tracking stage decides the outcomes in "
                                             "each named task variant (study), or tune the trackers' gains "
                                             "in one (tune).")
    sub = ap.add_subparsers(dest="command", required=True)
    st = sub.add_parser("study", allow_abbrev=False, help="evaluate trackers in regimes; rank correlations")
    st.add_argument("--regimes", nargs="+", default=["nominal", "slippery", "slippery_payload"],
                    choices=sorted(REGIMES))
    st.add_argument("--trackers", nargs="+", default=["reference", *TRACKERS],  # the torque-level ones
                    help="torque-level analytic policies; KIND@FILE for gains tuned by 'tune'")
    tu = sub.add_parser("tune", allow_abbrev=False, help="tune the trackers' gains in one regime")
    tu.add_argument("--regime", default="slippery", choices=sorted(REGIMES))
    tu.add_argument("--trackers", nargs="+", default=sorted(TRACKERS), choices=sorted(TRACKERS))
    tu.add_argument("--trials", type=int, default=30, help="Optuna trials per tracker")
    tu.add_argument("--sampler-seed", type=int, default=0)
    for p in (st, tu):
        p.add_argument("--split", choices=sorted(SPLITS), default="validation",
                       help="seed split (baselines.protocol): tune on validation, report on test")
        p.add_argument("--seeds", type=int, default=16 if p is st else 8, help="seeds from the split's start")
        p.add_argument("--episode-seconds", type=float, default=30.0)
        p.add_argument("--out", type=Path, required=True, help="output directory")
    args = ap.parse_args(argv)
    seed_list = seeds(args.split, args.seeds)
    args.out.mkdir(parents=True, exist_ok=True)
    if args.command == "tune":
        if args.split == "test":
            ap.error("tune picks gains: tune on the validation (or train) split, never on test")

        def said(kind: str, t: int, n: int, best: float) -> None:
            print(f"[tune] {kind}: trial {t}/{n}, best {PRIMARY} {best:.3f}", file=sys.stderr, flush=True)

        out = tune(args.regime, args.trackers, seed_list, args.trials, args.episode_seconds,
                   args.sampler_seed, said)
        out["split"] = args.split
        (args.out / "tracker_gains.json").write_text(strict_json.dumps(out, indent=1))
        for kind, r in out["trackers"].items():
            print(f"{kind}: {PRIMARY} {r['default_objective']:.3f} -> {r['objective']:.3f} with {r['gains']}")
        return 0
    n = len(args.regimes) * len(args.trackers)
    done = [0]

    def progress(name: str, tr: str) -> None:
        done[0] += 1
        print(f"[regimes] {done[0]}/{n} {name}: {tr}", file=sys.stderr, flush=True)

    report = study(args.regimes, args.trackers, seed_list, args.episode_seconds, progress)
    report["split"] = args.split
    (args.out / "regimes.json").write_text(strict_json.dumps(report, indent=1))
    (args.out / "regimes.md").write_text(markdown(report))
    print(markdown(report))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
