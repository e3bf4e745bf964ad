"""Reproduce the paper's section 3: swarm formation and swarm aggregation.

Usage::

    python -m baselines.reproduce --out results/paper [--seeds 0 1 2 3] [--seconds 60]

For each experiment and seed it writes ``OUT/<experiment>/seed_<K>/`` with
``trajectory.npz``, ``metrics.json``, ``swarm.png`` (trajectories, initial poses in red
and final poses in blue, like Figs. 8 and 10) and ``robot_series.png`` (robot no. 5:
``v_A, β̇, e_δ, ψ``, like Figs. 9 and 11), and ``OUT/report.md`` putting the figures
beside the paper's claims. Experiments:

* ``formation``: 21 robots, δ = 1.5 m, SR = 1.2 δ, start uniform in a disc of 1.5 m;
* ``formation_sparse``: the same from a disc of 3 m (the result depends on the density
  of the start, which the paper does not give);
* ``aggregation``: 21 robots, δ = 0.15 m (the robot diameter), SR = 3 m;
* ``formation_ideal``, ``aggregation_ideal``: the paper's own model on the same seeds:
  robots that pass through each other, wheels with unlimited grip, the paper's DPD
  (no hysteresis on the proximity zone, no angular ramp), to show what solid bodies and
  traction change (``docs/model.md`` §5).
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path
from typing import NoReturn

import numpy as np

import swarm_env as se
from swarm_env import strict_json
from swarm_env.metrics import trajectory_metrics
from swarm_env.plotting import require_matplotlib

from ._progress import Progress

#: name: (scenario, SwarmParams overrides, in the paper's model). The paper's model is
#: ``SwarmConfig.paper_model()`` (``swarm_env.config.PAPER_MODEL``): no bodies, perfect grip,
#: the paper's DPD without our hysteresis and angular ramp.
EXPERIMENTS = {
    "formation": ("formation", {}, False),
    "formation_sparse": ("formation", {"init_radius": 3.0}, False),
    "aggregation": ("aggregation", {}, False),
    "formation_ideal": ("formation", {}, True),
    "aggregation_ideal": ("aggregation", {}, True),
}
ROBOT = 4  # robot no. 5 of the paper, 0-based


def robot_reach_time(traj: se.Trajectory, robot: int, tol: float) -> float:
    """First time after which robot ``robot``'s ``e_δ`` stays below ``tol`` [s]."""
    from swarm_env.metrics import convergence_time

    return convergence_time(traj.t, traj.e_delta[:, robot : robot + 1], tol)


def run_experiment(name: str, seeds: list[int], seconds: float, out: Path, figures: bool = True):
    scenario, overrides, paper = EXPERIMENTS[name]
    cfg = se.SwarmConfig.scenario(scenario, **overrides)
    if paper:
        cfg = cfg.paper_model()
    n_periods = int(round(seconds / cfg.sim.control_period)) + 1
    t0 = time.time()
    with Progress(n_periods, desc=f"{name:17s} ({len(seeds)} seeds)") as bar:
        trajs = se.simulate_batch(cfg, seconds, seeds, progress=lambda k, n: bar.update(1))
    wall = time.time() - t0
    rows = []
    for seed, tr in zip(seeds, trajs, strict=True):
        d = out / name / f"seed_{seed}"
        d.mkdir(parents=True, exist_ok=True)
        tr.save(d / "trajectory.npz")
        m = trajectory_metrics(tr)
        m["seed"] = seed
        m["robot5_reach_time"] = robot_reach_time(tr, ROBOT, m["convergence_tol"])
        m["init_radius"] = cfg.swarm.init_radius
        m["overlap_mm"] = 1e3 * m["overlap_max"]
        (d / "metrics.json").write_text(strict_json.dumps(m, indent=2))
        if figures:
            from swarm_env.plotting import save_figures

            save_figures(tr, d, robot=ROBOT)
        rows.append(m)
    return cfg, rows, wall


def _fmt(v) -> str:
    if isinstance(v, float):
        return "—" if math.isnan(v) else f"{v:.3g}"
    return str(v)


def _nanmean(values) -> float:
    """The mean of the defined values; nan, without numpy's warning, where none is defined."""
    v = np.asarray(values, dtype=float)
    return float(np.nanmean(v)) if np.any(~np.isnan(v)) else float("nan")


def _table(rows, cols) -> list[str]:
    lines = ["| " + " | ".join(c for c, _ in cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        lines.append("| " + " | ".join(_fmt(r[k]) for _, k in cols) + " |")
    mean = {k: _nanmean([r[k] for r in rows]) for _, k in cols if k != "seed"}
    lines.append("| mean | " + " | ".join(_fmt(mean[k]) for _, k in cols if k != "seed") + " |")
    return lines


FORMATION_COLS = [
    ("seed", "seed"), ("robot 5: e_δ < tol after [s]", "robot5_reach_time"),
    ("all robots: max e_δ < tol after [s]", "convergence_time"),
    ("mean edge error \\|l−δ\\|/δ", "edge_error_mean"), ("edges within 10 %", "edge_fraction_within_10pct"),
    ("neighbours / robot", "neighbours_mean"), ("min distance [m]", "min_distance"),
    ("collisions", "collisions"), ("deepest overlap [mm]", "overlap_mm"),
    ("wheel-time slipping", "slip_fraction"), ("peak slip [m/s]", "slip_speed_max"),
    ("tracking RMSE q̇ [rad/s]", "tracking_rmse_speed"),
]
AGG_COLS = [
    ("seed", "seed"), ("robot 5: e_δ < tol after [s]", "robot5_reach_time"),
    ("radius of gyration [m]", "radius_of_gyration"),
    ("mean nearest neighbour [m]", "nearest_neighbour_mean"),
    ("min distance [m]", "min_distance"), ("deepest overlap [mm]", "overlap_mm"),
    ("collisions", "collisions"), ("contact time [pair·s]", "contact_time"),
    ("peak contact force [N]", "contact_force_max"), ("wheel-time slipping", "slip_fraction"),
    ("robots still pushing", "pushing_final"),
]


def write_report(out: Path, results: dict, seconds: float) -> Path:
    lines = [
        "# Reproduction of the paper's section 3",
        "",
        f"Generated by `python -m baselines.reproduce --out {out}` "
        f"({seconds:g} s of simulated time per run, full wheel and motor dynamics, "
        "physics step and control period as in `SimParams`). Robot no. 5 is index 4.",
        "The convergence tolerance on e_δ is 2.5 ε_p (robots stop inside the proximity zone ε_p "
        "and coast a little beyond it).",
        "",
    ]
    for name, (cfg, rows, wall) in results.items():
        sw = cfg.swarm
        lines += [
            f"## {name}",
            "",
            f"N = {sw.n_robots}, δ = {sw.delta} m, SR = {sw.sr:g} m, start uniform in a disc of radius "
            f"{sw.init_radius} m (min separation {cfg.robot.diameter} m), random headings; "
            f"{len(rows)} seeds simulated together in {wall:.1f} s of wall time.",
            "",
        ]
        if name.endswith("_ideal"):
            lines += ["The paper's model: no bodies, perfect grip, the paper's DPD.", ""]
        lines += _table(rows, AGG_COLS if name.startswith("aggregation") else FORMATION_COLS)
        s0 = rows[0]["seed"]
        lines += [
            "",
            f"![{name} seed {s0}]({name}/seed_{s0}/swarm.png) "
            f"![{name} seed {s0} robot 5]({name}/seed_{s0}/robot_series.png)",
            "",
        ]
    if "formation" in results:
        _, rows, _ = results["formation"]
        reach = _nanmean([r["robot5_reach_time"] for r in rows])
        frac = np.mean([r["edge_fraction_within_10pct"] for r in rows])
        err = np.mean([r["edge_error_mean"] for r in rows])
        ideal_t = ideal = ""
        if "formation_ideal" in results:
            _, irows, _ = results["formation_ideal"]
            i_reach = _nanmean([r["robot5_reach_time"] for r in irows])
            i_frac = np.mean([r["edge_fraction_within_10pct"] for r in irows])
            i_err = np.mean([r["edge_error_mean"] for r in irows])
            ideal_t = f" (the paper's model on the same seeds: {i_reach:.1f} s)"
            ideal = f" (the paper's model: {100 * i_frac:.0f} %, {100 * i_err:.0f} %)"
        lines += [
            "## Beside the paper's claims",
            "",
            "| paper (section 3.1) | here, with solid bodies and wheel traction |",
            "|---|---|",
            f"| e_δ of robot 5 reaches 0 after about 12 s | robot 5 enters the tolerance after {reach:.1f} s "
            f"on average over the seeds{ideal_t} |",
            "| mostly equilateral triangles of side 1.5 m | "
            f"{100 * frac:.0f} % of sensed edges within 10 % of δ, mean edge error "
            f"{100 * err:.0f} %{ideal} |",
            "| some edges on the rim shorter than 1.5 m | see the figures: the start is dense, and the "
            "swarm freezes in balanced but compressed configurations (short edges), more so than "
            "from the sparser start of `formation_sparse` |",
            "| ψ reaches 0 in finite time | ψ settles once the robot stops in the proximity zone |",
        ]
    if "aggregation" in results:
        acfg, rows, _ = results["aggregation"]
        rg = np.mean([r["radius_of_gyration"] for r in rows])
        push = np.mean([r["pushing_final"] for r in rows])
        slip = np.mean([r["slip_fraction"] for r in rows])
        over = max(r["overlap_mm"] for r in rows)
        ideal = ""
        if "aggregation_ideal" in results:
            _, irows, _ = results["aggregation_ideal"]
            ideal = (f" The paper's model, whose robots pass through each other, packs them to "
                     f"{np.mean([r['radius_of_gyration'] for r in irows]):.3f} m with centres "
                     f"{np.mean([r['min_distance'] for r in irows]):.3f} m apart at the closest.")
        lines += [
            f"| aggregation (section 3.2): robots converge near one point | they gather into a jammed "
            f"cluster of radius of gyration {rg:.3f} m: with every robot sensing all others (SR = 3 m), "
            "the springs of rest length δ = 0.15 m balance only in a cluster tighter than the bodies "
            f"allow, so the robots never stop pushing: {push:.0f} of {acfg.swarm.n_robots} still press on "
            f"a neighbour at the end, their wheels slip {100 * slip:.0f} % of the time, and no two "
            f"overlap by more than {over:.2f} mm.{ideal} |",
        ]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


class OneLineParser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line on stderr (exit status 2), never a
    usage block or a traceback; :meth:`fail` does the same for errors found after parsing.
    Flags are never abbreviated (``allow_abbrev=False``): a prefix is an unknown flag."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> NoReturn:
        self.fail(f"{message} (see --help)", status=2)

    def fail(self, message: str, status: int = 1) -> NoReturn:
        self.exit(status, f"{self.prog}: error: {message}\n")

    def make_out(self, out: Path) -> None:
        """Create the output directory ``out``, or fail in one line; call it only once every
        other check has passed, so that a failed start leaves no empty directory behind."""
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            self.fail(f"argument --out: cannot create {out}: {exc.strerror or exc}")


def seed_arg(text: str) -> int:
    """A seed of ``numpy.random.default_rng``: a non-negative integer (argparse ``type``)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid seed {text!r}: a non-negative integer is needed") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"invalid seed {value}: a non-negative integer is needed")
    return value


def out_arg(text: str) -> Path:
    """An output directory: a path that is a directory or does not exist yet (argparse ``type``)."""
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} exists and is not a directory")
    return path


#: Shortest and longest simulated run [s]: at least one control period (two samples, so that
#: every metric is defined) and at most 10 min (4 seeds then record about 2 GB).
SECONDS_RANGE = (se.SimParams().control_period, 600.0)


def seconds_arg(text: str) -> float:
    """The simulated time per run, in ``SECONDS_RANGE`` (argparse ``type``)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid number of seconds {text!r}") from None
    lo, hi = SECONDS_RANGE
    if not lo <= value <= hi:  # NaN fails too
        raise argparse.ArgumentTypeError(f"{text} s is out of range: allowed [{lo:g}, {hi:g}] s")
    return value


def main(argv: list[str] | None = None) -> int:
    ap = OneLineParser(
        prog="python -m baselines.reproduce",
        description="Reproduce the paper's formation and aggregation simulations (section 3).",
    )
    ap.add_argument("--out", type=out_arg, required=True,
                    help="output directory (created once the arguments are checked)")
    ap.add_argument("--seeds", type=seed_arg, nargs="+", default=[0, 1, 2, 3],
                    help="seeds of the random initial swarms, distinct non-negative integers "
                         "(default: 0 1 2 3)")
    ap.add_argument("--seconds", type=seconds_arg, default=60.0,
                    help=f"simulated time per run, {SECONDS_RANGE[0]:g} to {SECONDS_RANGE[1]:g} s "
                         "(default 60)")
    ap.add_argument("--experiments", nargs="+", default=list(EXPERIMENTS), choices=list(EXPERIMENTS),
                    help="which experiments to run (default: all)")
    ap.add_argument("--no-figures", action="store_true",
                    help="skip the PNG figures (the run then needs no matplotlib)")
    args = ap.parse_args(argv)
    if len(set(args.seeds)) != len(args.seeds):
        ap.error(f"argument --seeds: {args.seeds} repeats a seed (each writes seed_<K>/)")
    if not args.no_figures:  # before anything is simulated or written
        try:
            require_matplotlib()
        except ImportError as exc:
            ap.fail(f"{exc}; or pass --no-figures")
    ap.make_out(args.out)
    results = {}
    for name in args.experiments:
        results[name] = run_experiment(name, args.seeds, args.seconds, args.out, not args.no_figures)
    report = write_report(args.out, results, args.seconds)
    print(f"wrote {report}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
