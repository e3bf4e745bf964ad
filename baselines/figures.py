"""The README's figures: an animation of the formation and the paper-style figures.

    python -m baselines.figures --out docs/figures     (make figures)

Writes ``formation.gif`` (20 s of the formation, seed 0, drawn by the environment's
renderer from the recorded trajectory), ``formation_swarm.png`` and
``formation_robot5.png`` (60 s, like the paper's Figs. 8 and 9) and
``aggregation_swarm.png`` (60 s, like Fig. 10).
"""

from __future__ import annotations

from pathlib import Path

import swarm_env as se
from swarm_env.plotting import plot_robot_series, plot_swarm, require_matplotlib
from swarm_env.render import require_pillow, save_video, trajectory_frames

from .reproduce import OneLineParser, out_arg, seed_arg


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
    formation = se.SwarmConfig.scenario("formation")
    short = se.simulate(formation, 20.0, args.seed)
    save_video(trajectory_frames(short, every=20, size=360, trail=2000), args.out / "formation.gif", fps=10)
    for name, cfg in [("formation", formation), ("aggregation", se.SwarmConfig.scenario("aggregation"))]:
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
    print(f"wrote figures to {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
