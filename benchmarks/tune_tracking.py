"""Does the tuning objective on K validation seeds track a held-out one? (docs/benchmark.md)

    python -m benchmarks.tune_tracking --trials 20 --out docs/results/tune_tracking.json
    python -m benchmarks.tune_tracking --tpe 2 8 --trials 24 --out docs/results/tune_tracking_tpe.json

Draws ``--trials`` DPD gain sets log-uniformly in ``baselines.tune.SPACE`` (the paper's gains
first), scores each with ``baselines.tune.objective_value`` on the first 8 validation seeds
and on ``--held-out`` other seeds of the validation split (offset 5000: neither the test split
nor the seeds a tuning run uses), and reports, for K = 1, 2, 4, 8 validation seeds per trial,
the Spearman correlation over trials between the K-seed objective and the held-out one, and
the held-out objective of the trial a K-seed search would pick, against the best held-out.

``--tpe K1 K2 ...`` runs, for each K, an Optuna TPE search of ``--trials`` trials (sampler
seed 0, the paper's gains first, as ``baselines.tune`` does) on the first K validation seeds,
scores every trial on the held-out seeds too, and reports the best-so-far trial's
validation and held-out objective after each trial: where the search overfits K seeds, the
validation objective keeps falling while the held-out one rises.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from scipy import stats as sps

from baselines import protocol, tune
from baselines.evaluation import evaluate
from baselines.reference import ReferencePolicy
from swarm_env import strict_json


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(allow_abbrev=False, description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--held-out", type=int, default=12)
    ap.add_argument("--episode-seconds", type=float, default=30.0)
    ap.add_argument("--tpe", type=int, nargs="+", default=None, metavar="K")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    if args.tpe:
        return _tpe(args)
    options = {"scenario": "formation", "episode_seconds": args.episode_seconds}
    valid = protocol.seeds("validation", 8)
    held = protocol.seeds("validation", args.held_out, offset=5000)
    rng = np.random.default_rng(0)
    names = ["k_dp", "k_dd", "lam"]
    trials = [{"k_dp": 2.4, "k_dd": 1.3, "lam": 10.0}]
    for _ in range(args.trials - 1):
        trials.append({n: float(np.exp(rng.uniform(np.log(tune.SPACE[n][2]), np.log(tune.SPACE[n][3]))))
                       for n in names})
    per_seed_valid, held_obj = [], []
    t0 = time.time()
    for i, gains in enumerate(trials):
        task = tune.task_with(options, gains)
        m = evaluate(ReferencePolicy(task), task, valid + held).metrics
        T = task.episode_seconds
        cols = [tune.objective_value({k: [v[j]] for k, v in m.items()}, T)
                for j in range(len(valid) + len(held))]
        per_seed_valid.append(cols[:len(valid)])
        held_obj.append(float(np.mean(cols[len(valid):])))
        sys.stderr.write(f"trial {i + 1}/{len(trials)} {time.time() - t0:5.0f} s: valid "
                         f"{np.mean(cols[:8]):.4f} held-out {held_obj[-1]:.4f}\n")
    pv, ho = np.asarray(per_seed_valid), np.asarray(held_obj)
    report = {"trials": trials, "validation_seeds": valid, "held_out_seeds": held, "options": options,
              "validation_per_seed": pv.tolist(), "held_out_objective": ho.tolist(),
              "best_held_out": float(ho.min()), "paper_held_out": float(ho[0]), "by_k": {}}
    for k in (1, 2, 4, 8):
        obj = pv[:, :k].mean(axis=1)
        rho = sps.spearmanr(obj, ho).statistic
        pick = int(np.argmin(obj))
        report["by_k"][k] = {"spearman": float(rho), "picked_trial": pick, "picked_held_out": float(ho[pick]),
                             "picked_validation": float(obj[pick])}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(strict_json.dumps(report, indent=1))
    for k, r in report["by_k"].items():
        print(f"K={k}: spearman {r['spearman']:.3f}, picks trial {r['picked_trial']} (validation "
              f"{r['picked_validation']:.4f}, held-out {r['picked_held_out']:.4f}); best held-out "
              f"{report['best_held_out']:.4f}, paper {report['paper_held_out']:.4f}")
    return 0


def _tpe(args) -> int:
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    options = {"scenario": "formation", "episode_seconds": args.episode_seconds}
    held = protocol.seeds("validation", args.held_out, offset=5000)
    names = ["k_dp", "k_dd", "lam"]
    report = {"options": options, "held_out_seeds": held, "by_k": {}}
    t0 = time.time()
    for k in args.tpe:
        valid = protocol.seeds("validation", k)
        rows = []

        def objective(trial, valid=valid, rows=rows, k=k):
            gains = {n: trial.suggest_float(n, tune.SPACE[n][2], tune.SPACE[n][3], log=True) for n in names}
            task = tune.task_with(options, gains)
            m = evaluate(ReferencePolicy(task), task, valid + held).metrics
            v = tune.objective_value({a: b[:len(valid)] for a, b in m.items()}, task.episode_seconds)
            h = tune.objective_value({a: b[len(valid):] for a, b in m.items()}, task.episode_seconds)
            rows.append({"trial": trial.number, "gains": gains, "validation": v, "held_out": h})
            sys.stderr.write(f"K={k} trial {trial.number + 1} {time.time() - t0:5.0f} s: valid {v:.4f} "
                             f"held-out {h:.4f}\n")
            return v

        study = optuna.create_study(direction="minimize", sampler=optuna.samplers.TPESampler(seed=0))
        study.enqueue_trial({"k_dp": 2.4, "k_dd": 1.3, "lam": 10.0})
        study.optimize(objective, n_trials=args.trials)
        best, curve = None, []
        for r in rows:
            if best is None or r["validation"] < best["validation"]:
                best = r
            curve.append({"trial": r["trial"], "best_validation": best["validation"],
                          "best_held_out": best["held_out"]})
        report["by_k"][k] = {"trials": rows, "best_so_far": curve}
        print(f"K={k}: " + ", ".join(f"{c['trial'] + 1}: {c['best_validation']:.4f}/{c['best_held_out']:.4f}"
                                     for c in curve))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(strict_json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
