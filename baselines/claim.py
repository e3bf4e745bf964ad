"""The paper's claim, tested: "the lower the tracking error is, the faster and more accurate
is the swarm self-organisation".

    python -m baselines.claim --inputs docs/results/compare_nominal docs/results/compare_randomized \\
        --out docs/figures/claim.png

Reads the ``comparison.json`` of each ``baselines.compare`` run (every controller on the
same seeded swarms), and puts each seed's outcome against its tracking error: the time to
settle and the share of edges within 10 % of δ against the RMS wheel-speed error, every
controller and every condition in one figure. Prints Spearman's rank correlation over
all the (policy, seed) points with its p-value, for each outcome, and writes them beside
the figure as JSON.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from swarm_env import strict_json

from ._cli import DefaultsHelp, UsageError, report_errors

OUTCOMES = [("convergence_time", "time to settle [s]"),
            ("edge_fraction_within_10pct", "edges within 10 % of δ")]
X = ("tracking_rmse_speed", "tracking RMSE of q̇ [rad/s]")


def load_points(inputs: list[Path], exclude: tuple[str, ...] = ()) -> list[dict]:
    """One row per (condition, policy, seed): the tracking error and the outcomes; policies
    named in ``exclude`` are left out."""
    rows = []
    for d in inputs:
        path = d / "comparison.json" if d.is_dir() else d
        try:
            data = json.loads(path.read_text())
        except FileNotFoundError:
            raise FileNotFoundError(f"{path}: no comparison.json (run baselines.compare first)") from None
        except json.JSONDecodeError as exc:
            raise UsageError(f"{path}: not valid JSON ({exc})") from None
        if not isinstance(data, dict) or not isinstance(data.get("policies"), dict) \
                or not isinstance(data.get("seeds"), list):
            raise UsageError(f"{path}: not a comparison.json of baselines.compare (no policies and seeds)")
        cond = path.parent.name
        for name, pol in data["policies"].items():
            if name in exclude:
                continue
            m = pol["metrics"]
            for k, seed in enumerate(data["seeds"]):
                row = {"condition": cond, "policy": name, "seed": seed}
                for key in [X[0]] + [o for o, _ in OUTCOMES]:
                    v = m[key]["values"][k]
                    row[key] = math.nan if v is None else float(v)
                rows.append(row)
    return rows


def correlations(rows: list[dict]) -> dict[str, dict[str, float]]:
    """Spearman's ρ of each outcome against the tracking error, over the points where both are
    defined (a run that never settles is left out of the settle-time test, and counted)."""
    from scipy.stats import spearmanr

    out = {}
    for key, _ in OUTCOMES:
        x = np.array([r[X[0]] for r in rows])
        y = np.array([r[key] for r in rows])
        ok = np.isfinite(x) & np.isfinite(y)
        rho, p = spearmanr(x[ok], y[ok]) if ok.sum() > 2 else (math.nan, math.nan)
        out[key] = {"rho": float(rho), "p": float(p), "points": int(ok.sum()), "undefined": int((~ok).sum())}
    return out


def figure(rows: list[dict], stats: dict, out: Path) -> Path:
    from swarm_env.plotting import require_matplotlib

    plt = require_matplotlib()
    policies = list(dict.fromkeys(r["policy"] for r in rows))
    conditions = list(dict.fromkeys(r["condition"] for r in rows))
    markers = "os^Dv<>"
    fig, axs = plt.subplots(1, 2, figsize=(12, 4.6))
    for ax, (key, label) in zip(axs, OUTCOMES, strict=True):
        for i, pol in enumerate(policies):
            for j, cond in enumerate(conditions):
                pts = [(r[X[0]], r[key]) for r in rows if r["policy"] == pol and r["condition"] == cond]
                pts = [p for p in pts if np.isfinite(p[0]) and np.isfinite(p[1])]
                if pts:
                    xs, ys = zip(*pts, strict=True)
                    ax.scatter(xs, ys, color=f"C{i}", marker=markers[j % len(markers)], alpha=0.75, s=28,
                               label=f"{pol[:28]}, {cond}")
        s = stats[key]
        ax.set_title(f"{label}: Spearman ρ = {s['rho']:.2f} (p = {s['p']:.2g}, {s['points']} runs"
                     + (f", {s['undefined']} never settled" if s["undefined"] else "") + ")", fontsize=9)
        ax.set_xscale("log")
        from matplotlib.ticker import LogLocator, NullFormatter, ScalarFormatter

        ax.xaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
        ax.xaxis.set_major_formatter(ScalarFormatter())
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel(X[1])
        ax.set_ylabel(label)
        if key == "edge_fraction_within_10pct":
            ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
    axs[1].legend(fontsize=7, loc="center left", bbox_to_anchor=(1.02, 0.5))
    fig.suptitle("\"The lower the tracking error, the faster and more accurate the self-organisation\"",
                 fontsize=10)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m baselines.claim", allow_abbrev=False,
                                 formatter_class=DefaultsHelp,
                                 description="Outcomes against tracking error across controllers and "
                                             "conditions (the paper's claim).")
    ap.add_argument("--inputs", type=Path, nargs="+", required=True,
                    help="baselines.compare output directories (or their comparison.json)")
    ap.add_argument("--out", type=Path, required=True, help="figure to write (.png); the JSON goes beside it")
    ap.add_argument("--exclude", nargs="*", default=["zero"],
                    help="policies left out (the do-nothing floor tracks nothing: it is not a tracker)")
    args = ap.parse_args(argv)

    def run() -> int:
        rows = load_points(args.inputs, tuple(args.exclude))
        stats = correlations(rows)
        per = {c: correlations([r for r in rows if r["condition"] == c])
               for c in dict.fromkeys(r["condition"] for r in rows)}
        path = figure(rows, stats, args.out)
        side = args.out.with_suffix(".json")
        side.write_text(strict_json.dumps({"correlations": stats, "per_condition": per, "points": rows},
                                          indent=1))
        for where, st in [("all", stats)] + list(per.items()):
            for key, label in OUTCOMES:
                s = st[key]
                print(f"{where}: {label}: Spearman rho = {s['rho']:.3f}, p = {s['p']:.3g} over {s['points']} "
                      f"runs ({s['undefined']} undefined)")
        print(f"wrote {path}, {side}")
        return 0

    return report_errors("baselines.claim", run, (ValueError, ImportError, KeyError))


if __name__ == "__main__":
    raise SystemExit(main())
