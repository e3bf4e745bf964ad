"""The README's figures: animations of the formation and the scenarios, and the paper-style figures.

    python -m baselines.figures --out docs/figures     (make figures)

Writes ``formation.gif`` (20 s of the formation, seed 0, drawn by the environment's
renderer from the recorded trajectory), ``formation_swarm.png`` and
``formation_robot5.png`` (60 s, like the paper's Figs. 8 and 9) and
``aggregation_swarm.png`` (60 s, like Fig. 10); and for the scenarios "leader" and
"obstacles" (60 s of the reference controller, :func:`swarm_env.sim.simulate_task`)
``<scenario>.gif`` (every 10th period), ``<scenario>_paths.png`` (every path, the
leader's track and scripted path, the obstacles and the goal region, the final
formation) and ``<scenario>_series.png`` (the world metrics over time).
"""

from __future__ import annotations

import time
from pathlib import Path

import swarm_env as se
from swarm_env.plotting import plot_robot_series, plot_swarm, require_matplotlib, save_scenario_figures
from swarm_env.render import require_pillow, save_video, trajectory_frames
from swarm_env.sim import simulate_task

from ._progress import Progress
from .reproduce import OneLineParser, out_arg, seed_arg

#: the scenarios animated and plotted besides the paper's, their length [s] and GIF options
SCENARIO_FIGURES = ("leader", "obstacles")
SCENARIO_SECONDS = 60.0
GIF_EVERY, GIF_SIZE, GIF_FPS, GIF_TRAIL = 10, 300, 10, 1500


def scenario_figures(name: str, out: Path, seed: int, *, seconds: float = SCENARIO_SECONDS,
                     every: int = GIF_EVERY, size: int = GIF_SIZE) -> list[Path]:
    """Simulate ``seconds`` of scenario ``name``'s reference controller and write its GIF,
    paths and time-series figures into ``out``; prints progress on stderr."""
    task = se.make_task(scenario=name)
    periods = int(round(seconds / task.config.sim.control_period)) + 1
    with Progress(periods, desc=f"{name}: {seconds:g} s") as bar:
        traj = simulate_task(task, seconds, seed, progress=lambda k, n: bar.update(1))
    n_frames = len(range(0, len(traj.t), every))
    with Progress(n_frames, desc=f"{name}.gif frames") as bar:
        frames = trajectory_frames(traj, every=every, size=size, trail=GIF_TRAIL,
                                   progress=lambda k, n: bar.update(1))
    gif = save_video(frames, out / f"{name}.gif", fps=GIF_FPS)
    return [gif, *save_scenario_figures(traj, out, name)]


def main(argv: list[str] | None = None) -> int:
    ap = OneLineParser(prog="python -m baselines.figures", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=out_arg, default=Path("docs/figures"),
                    help="output directory (created once the arguments and matplotlib are checked)")
    ap.add_argument("--seed", type=seed_arg, default=0,
                    help="seed of the initial swarms, a non-negative integer (default 0)")
    args = ap.parse_args(argv)
    try:  # before anything is simulated or written
        plt = require_matplotlib()
        require_pillow()
    except ImportError as exc:
        ap.fail(str(exc))
    ap.make_out(args.out)
    t0 = time.time()
    print("formation.gif (20 s) ...", flush=True)
    formation = se.SwarmConfig.scenario("formation")
    short = se.simulate(formation, 20.0, args.seed)
    save_video(trajectory_frames(short, every=20, size=360, trail=2000), args.out / "formation.gif", fps=10)
    for name, cfg in [("formation", formation), ("aggregation", se.SwarmConfig.scenario("aggregation"))]:
        print(f"{name}_swarm.png (60 s) ...", flush=True)
        traj = se.simulate(cfg, 60.0, args.seed)
        fig, ax = plt.subplots(figsize=(6.5, 6.5))
        plot_swarm(traj, ax)
        fig.tight_layout()
        fig.savefig(args.out / f"{name}_swarm.png", dpi=120)
        plt.close(fig)
        if name == "formation":
            fig = plot_robot_series(traj, robot=4)
            fig.savefig(args.out / "formation_robot5.png", dpi=120)
            plt.close(fig)
    for name in SCENARIO_FIGURES:
        paths = scenario_figures(name, args.out, args.seed)
        mb = paths[0].stat().st_size / 1e6
        print(f"{name}: wrote {', '.join(p.name for p in paths)} (GIF {mb:.2f} MB)", flush=True)
    print(f"wrote figures to {args.out} in {time.time() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
