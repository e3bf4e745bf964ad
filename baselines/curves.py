"""Validation curves of one or several training seeds, with the band across seeds.

    python -m baselines.curves RUN_DIR [--out PNG] [--metric KEY]

``RUN_DIR`` is a multi-seed run (``train.py --seeds``: its ``seed_<s>/progress.json``) or
a single run (its ``progress.json``). Every line of the figure is an interquartile mean
(IQM, the mean of the middle half) over validation seeds, against robot-steps: each
training seed's, the IQM over every training seed × validation seed at each evaluation with
its 95 % stratified-bootstrap interval (:func:`baselines.stats.iqm_over_runs`, as
``rliable`` aggregates few runs), and the analytic reference's on the same validation seeds
(dashed). The numbers behind it go to ``<PNG stem>.json`` (strict JSON), the seeds' means
too (the mean is what picked each ``best_model.zip`` and what the progress lines print).

Default ``--out``: ``RUN_DIR/validation_curves.png``; default ``--metric``: the run's
primary outcome (:func:`baselines.validation.primary_metric`); any outcome that
``progress.json`` keeps can be drawn.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from swarm_env import strict_json

from ._cli import DefaultsHelp, UsageError, report_errors
from .run_log import read_validation

__all__ = ["load_runs", "curve_data", "plot_curves", "write_curves", "main"]


def load_runs(run_dir: Path) -> list[tuple[str, dict[str, Any]]]:
    """``(name, validation)`` of every run in ``run_dir`` that has validation rows: the seeds
    of a multi-seed run (``seed_0``, ...), else the run itself."""
    from .multiseed import seed_dirs

    run_dir = Path(run_dir)
    dirs = seed_dirs(run_dir)
    found = [(d.name, d) for _, d in dirs] if dirs else [(run_dir.name, run_dir)]
    runs = []
    for name, d in found:
        val = read_validation(d / "progress.json")
        if val is not None and val["rows"]:
            runs.append((name, val))
    return runs


def _iqm_finite(values) -> float:
    from .stats import iqm

    x = np.asarray(values, dtype=np.float64)
    x = x[np.isfinite(x)]
    return float(iqm(x)) if x.size else math.nan


def curve_data(runs: list[tuple[str, dict[str, Any]]], metric: str | None = None) -> dict[str, Any]:
    """What :func:`plot_curves` draws: per run its points, per evaluation step the IQM over
    runs × validation seeds with its interval (runs that have no evaluation at that step
    are left out of it; ``n`` counts the runs in), and the reference."""
    from .stats import iqm_over_runs

    if not runs:
        raise ValueError("no run with validation rows")
    first = runs[0][1]
    metric = metric or first["metric"]
    if metric not in first["reference"]["values"] and all(metric not in r["values"] for r in first["rows"]):
        have = sorted(first["rows"][0]["values"])
        raise UsageError(f"--metric {metric}: not kept in progress.json; kept: {have}")
    for name, val in runs[1:]:
        if val["seeds"] != first["seeds"] or val["episode_seconds"] != first["episode_seconds"]:
            raise ValueError(f"{name}: validated on other seeds or another horizon than {runs[0][0]}: "
                             "its curve cannot share a band with them")
    per_run = {}
    for name, val in runs:
        pts = [(int(r["timesteps"]), _iqm_finite(r["values"].get(metric, [])), r["mean"].get(metric))
               for r in val["rows"]]
        per_run[name] = {"timesteps": [p[0] for p in pts], "iqm": [p[1] for p in pts],
                         "mean": [p[2] for p in pts], "best": val.get("best")}
    steps = sorted({int(r["timesteps"]) for _, val in runs for r in val["rows"]})
    band = []
    for t in steps:
        rows = [next((r for r in val["rows"] if int(r["timesteps"]) == t), None) for _, val in runs]
        mat = [r["values"][metric] for r in rows if r is not None and metric in r["values"]]
        if not mat:
            continue
        est = iqm_over_runs(np.asarray(mat, dtype=np.float64)) if np.all(np.isfinite(mat)) else None
        band.append({"timesteps": t, "runs": len(mat),
                     "iqm": None if est is None else est.as_dict()})
    ref_values = first["reference"]["values"].get(metric, [])
    return {"metric": metric, "label": first["label"] if metric == first["metric"] else metric,
            "better": first["better"] if metric == first["metric"] else None,
            "validation_seeds": first["seeds"], "episode_seconds": first["episode_seconds"],
            "reference_policy": first.get("reference_policy", "reference"),
            "reference": {"mean": first["reference"]["mean"].get(metric, math.nan),
                          "iqm": _iqm_finite(ref_values), "values": list(ref_values)},
            "runs": per_run, "band": band}


def plot_curves(data: dict[str, Any], path: Path) -> Path:
    """Draw :func:`curve_data`'s ``data`` into ``path``."""
    from swarm_env.plotting import require_matplotlib

    plt = require_matplotlib()
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    for name, run in data["runs"].items():
        ax.plot(run["timesteps"], [math.nan if v is None else v for v in run["iqm"]], ".-", lw=0.9,
                alpha=0.7, label=name)
    band = [b for b in data["band"] if b["iqm"] is not None]
    n_runs = len(data["runs"])
    if band and n_runs > 1:
        t = [b["timesteps"] for b in band]
        ax.fill_between(t, [b["iqm"]["lo"] for b in band], [b["iqm"]["hi"] for b in band], color="C0",
                        alpha=0.2, label="95 % interval (stratified bootstrap over seeds)")
        ax.plot(t, [b["iqm"]["value"] for b in band], "-", color="k", lw=2,
                label=f"all {n_runs} seeds × {len(data['validation_seeds'])} validation seeds")
    ref = data["reference"]["iqm"]
    if ref is not None and math.isfinite(ref):
        ax.axhline(ref, color="k", ls="--", lw=1, label=f"{data['reference_policy']}, same seeds")
    ax.set_xlabel("robot-steps")
    ax.set_ylabel(f"{data['label']}\nIQM over the validation seeds", fontsize=9)
    seeds = data["validation_seeds"]
    ax.set_title(f"validation seeds {seeds[0]}–{seeds[-1]}, {data['episode_seconds']:g} s episodes",
                 fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_curves(run_dir: Path, out: Path | None = None, metric: str | None = None) -> Path | None:
    """The figure and its JSON for ``run_dir``; ``None`` where no run has validation rows."""
    from .runs import atomic_write_text

    runs = load_runs(run_dir)
    if not runs:
        return None
    data = curve_data(runs, metric)
    out = Path(out) if out is not None else Path(run_dir) / "validation_curves.png"
    atomic_write_text(out.with_suffix(".json"), strict_json.dumps(data, indent=1))
    return plot_curves(data, out)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m baselines.curves", allow_abbrev=False,
                                 formatter_class=DefaultsHelp,
                                 description="Plot the validation curves of a run written by train.py: every "
                                             "seed's, the IQM across seeds with its 95 % interval, and the "
                                             "analytic reference on the same validation seeds.")
    ap.add_argument("run_dir", type=Path,
                    help="a multi-seed run (train.py --seeds) or a single run directory")
    ap.add_argument("--out", type=Path, default=None,
                    help="the figure (default: RUN_DIR/validation_curves.png; its numbers beside it, .json)")
    ap.add_argument("--metric", default=None,
                    help="the outcome to draw (default: the run's primary outcome, which picked "
                         "best_model.zip)")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)

    def run() -> int:
        if not args.run_dir.is_dir():
            raise FileNotFoundError(f"{args.run_dir}: no such run directory")
        path = write_curves(args.run_dir, args.out, args.metric)
        if path is None:
            raise UsageError(f"{args.run_dir}: no progress.json with validation rows (train.py --eval-every)")
        print(path)
        return 0

    return report_errors("python -m baselines.curves", run, (ValueError, ImportError))


if __name__ == "__main__":
    sys.exit(main())
