"""The ``train.py`` command line: its flags, and the dispatch to the backend it names.

It knows no backend: ``--backend`` picks one of :data:`baselines.backends.BACKENDS`, whose
``train`` runs the parsed command line; ``--seeds`` (where the backend has a ``finished``
test) trains one run per seed through the same ``train`` (:func:`train_seeds`,
:mod:`baselines.multiseed`). ``baselines.training.main`` is this module's :func:`main`.
"""

from __future__ import annotations

import argparse
import copy
import sys
from pathlib import Path

from swarm_env.config import SCENARIOS

from ._cli import (
    DefaultsHelp,
    UsageError,
    failure_rate,
    non_negative_float,
    non_negative_int,
    positive_float,
    positive_int,
    report_errors,
    robot_count,
)
from .backends import BACKENDS, Backend, function
from .runs import RESUME_FIXED

__all__ = ["build_parser", "explicit_flags", "main", "train_seeds"]


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python train.py",
        allow_abbrev=False,  # --timestep 100 is an error, not --timesteps 100
        description=(
            "Train a controller shared by all robots with stable-baselines3. At action level "
            "'torque' the policy replaces the paper's PD tracking stage (it outputs both wheels' "
            "normalised voltages); at 'velocity' it replaces the DPD stage (it outputs u_v, u_beta)."
        ),
        formatter_class=DefaultsHelp,
    )
    ap.add_argument("--backend", default="sb3", choices=list(BACKENDS),
                    help="stable-baselines3 on this machine, Ray RLlib's PPO (the rllib extra), locally "
                         "or on a Ray cluster, or TorchRL's MAPPO/IPPO (--algo mappo|ippo)")
    ap.add_argument("--algo", default=None, choices=["ppo", "sac", "mappo", "ippo"],
                    help="RL algorithm (default: ppo; torchrl: mappo)")
    ap.add_argument("--action-level", default="torque", choices=["torque", "velocity"],
                    help="which stage of the paper's controller the policy replaces")
    ap.add_argument("--timesteps", type=positive_float, default=None,
                    help="robot-steps to train for, in all (with --resume: the whole run's total; "
                         "default: the config's n_timesteps, or the resumed run's)")
    ap.add_argument("--n-worlds", type=positive_int, default=None,
                    help="worlds simulated in parallel (default: the config's n_worlds; rllib: worlds "
                         "per env runner; torchrl: worlds stepped together, a divisor of the config's "
                         "frames_per_batch)")
    ap.add_argument("--n-robots", type=robot_count, default=None, metavar="N|LO:HI",
                    help="robots per world, or a range LO:HI drawn at each reset (absent robots observe "
                         "zeros and earn 0) (default: the scenario's: 21, 12 in obstacles)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the algorithm and of world w (seed + w); "
                    "the run is written into OUT itself")
    ap.add_argument("--seeds", type=int, nargs="+", default=None, metavar="S",
                    help="train one run per seed, one after the other, each into OUT/seed_<S>/ (a complete "
                         "run directory, as --seed writes into OUT), with OUT/seeds.json naming them and, at "
                         "the end, OUT/validation_curves.png: every seed's validation curve and the band "
                         "across seeds. --resume OUT then resumes the unfinished seeds and skips the "
                         "finished ones (sb3 backend)")
    ap.add_argument("--config", default=None,
                    help="YAML of hyperparameters, rl-zoo3 style (default: baselines/configs/<algo>.yaml; "
                         "rllib: rllib_ppo.yaml; torchrl: torchrl_<algo>.yaml)")
    ap.add_argument("--out", type=Path, default=None,
                    help="output directory (default: results/train; with --resume: the resumed run's)")
    ap.add_argument("--resume", type=Path, default=None,
                    help="continue a run: a model.zip, a checkpoint, or a run directory (its model.zip, "
                         "interrupted.zip or newest checkpoint; torchrl: model.pt, interrupted.pt, "
                         "checkpoints/*.pt). Its env options, config and algorithm are used, and flags that "
                         "would change them are refused")
    ap.add_argument("--progress-bar", action="store_true", help="show SB3's progress bar (tqdm + rich)")
    ap.add_argument("--tensorboard", action="store_true", help="log to OUT/tb for TensorBoard")
    ap.add_argument("--checkpoint-every", type=positive_int, default=500_000,
                    help="save a checkpoint every this many robot-steps")
    ap.add_argument("--progress-every", type=non_negative_float, default=30.0, metavar="SECONDS",
                    help="a progress line on stderr at least every this many seconds (robot-steps, steps/s, "
                         "ETA, the last validation against the reference), besides one at the start, after "
                         "each evaluation and at each training episode's end; 0: only those")
    val = ap.add_argument_group("evaluation while training (sb3 backend; docs/training.md)")
    val.add_argument("--eval-every", type=non_negative_int, default=None, metavar="STEPS",
                     help="evaluate the current policy deterministically every this many robot-steps "
                          "(and before the first step, and at the end) on the validation seeds, beside the "
                          "paper's controller on the same seeds, into progress.json; keep the best as "
                          "best_model.zip; 0: never (default: a tenth of the run's total)")
    val.add_argument("--eval-seeds", type=positive_int, default=8, metavar="K",
                     help="validation seeds per evaluation: baselines.protocol.seeds('validation', K), "
                          "20000..20000+K-1")
    val.add_argument("--eval-seconds", type=positive_float, default=None, metavar="T",
                     help="length of the evaluation episodes [s] (default: the training episodes')")
    ap.add_argument("--save-replay-buffer", action=argparse.BooleanOptionalAction, default=None,
                    help="SAC: save the replay buffer beside the newest checkpoint and the final model "
                         "(<name>.replay_buffer.npz, plain arrays; up to buffer_size transitions, about "
                         "0.25 kB each) and load it on --resume (default: on for SAC)")
    ap.add_argument("--torch-threads", type=positive_int, default=None,
                    help="torch threads (default: torch's, the cores; torchrl: 1; on a shared 2-core machine "
                         "1 thread trained the scenarios' minibatches several times faster than 2)")
    ray = ap.add_argument_group("Ray RLlib (--backend rllib)")
    ray.add_argument("--ray-address", default=None,
                     help="address of a running Ray cluster, e.g. auto or HEAD_IP:6379, with train.py "
                          "run on a cluster node (default: start a local Ray instance)")
    ray.add_argument("--num-env-runners", type=non_negative_int, default=None,
                     help="RLlib env runners sampling in parallel (default: 0, sample in the driver)")
    env = ap.add_argument_group("environment options (override the config's env section)")
    env.add_argument("--scenario", default=None, choices=list(SCENARIOS),
                     help="scenario: formation, aggregation, leader or obstacles")
    env.add_argument("--episode-seconds", type=positive_float, default=None, help="episode length [s]")
    env.add_argument("--failure-rate", type=failure_rate, default=None, metavar="R",
                     help="robots that stop per minute per world, in [0, 10000] (a stopped robot observes "
                          "zeros and earns 0 until its world resets) (default: the config's, else 0)")
    nonneg = non_negative_float
    env.add_argument("--range-noise", type=nonneg, default=None, help="range noise std [m]")
    env.add_argument("--bearing-noise", type=nonneg, default=None, help="bearing noise std [rad]")
    env.add_argument("--dropout", type=nonneg, default=None, help="neighbour dropout probability")
    env.add_argument("--randomize-mass", type=nonneg, default=None, help="mass ± fraction, e.g. 0.3")
    env.add_argument("--randomize-inertia", type=nonneg, default=None, help="yaw inertia ± fraction")
    env.add_argument("--randomize-friction", type=positive_float, nargs=2, default=None, metavar=("LO", "HI"),
                     help="rolling friction factor range, e.g. 0.5 2.0")
    env.add_argument("--randomize-motor", type=nonneg, default=None, help="motor constants ± fraction")
    return ap


def explicit_flags(parser: argparse.ArgumentParser, argv: list[str] | None) -> set[str]:
    """The destinations of the flags given on the command line (not left at a default)."""
    quiet = copy.deepcopy(parser)
    for action in quiet._actions:
        action.default = argparse.SUPPRESS
    ns, _ = quiet.parse_known_args(argv if argv is not None else sys.argv[1:])
    return set(vars(ns))


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    given = explicit_flags(parser, argv)
    backend = BACKENDS[args.backend]
    # a flag the chosen backend would ignore is refused, not dropped
    ignored = sorted(f"--{d.replace('_', '-')}" for d in given & backend.unused_flags)
    if ignored:
        sys.stderr.write(f"train.py: error: {', '.join(ignored)} has no effect with "
                         f"--backend {args.backend}\n")
        return 2
    args.algo = args.algo or backend.default_algo
    owner = next((b for b in BACKENDS.values() if args.algo in b.only_here), backend)
    if owner is not backend:
        sys.stderr.write(f"train.py: error: --algo {args.algo} trains on --backend {owner.name}\n")
        return 2
    if backend.finished is not None:
        from .multiseed import is_multiseed

        if args.seeds is not None or (args.resume is not None and is_multiseed(args.resume)):
            return report_errors("train.py", lambda: train_seeds(parser, args, given, argv, backend),
                                 (ValueError,))
    return report_errors("train.py", lambda: backend.call("train", args, given, argv), (ValueError,))


def train_seeds(parser: argparse.ArgumentParser, args: argparse.Namespace, given: set[str],
                argv: list[str] | None, backend: Backend) -> int:
    """``--seeds S ...``: one run per seed into ``OUT/seed_<S>``, one after the other; and
    ``--resume OUT`` of such a run (:mod:`baselines.multiseed`).

    Each run is ``backend``'s ``train(args, given, argv, prefix)`` (fresh, or resumed from
    ``args.resume``); its ``finished(total)`` is the test of a seed's directory
    (:func:`baselines.multiseed.seed_status`)."""
    train_one = function(backend.train)
    finished_test = function(backend.finished)
    from .multiseed import is_multiseed, read_plan, seed_dir, seed_status, write_plan

    argv = list(argv if argv is not None else sys.argv[1:])
    resuming = args.resume is not None
    if resuming:
        top = Path(args.resume)
        if not is_multiseed(top):
            raise UsageError(f"--resume {top} --seeds: {top} is a single run (no seeds.json); resume it "
                             "without --seeds")
        for flag, why in (("seeds", "the run's seeds are in its seeds.json"),
                          ("seed", "the run's seeds are in its seeds.json"),
                          ("out", "a multi-seed run resumes in its own directory")):
            if flag in given:
                raise UsageError(f"--resume {top}: --{flag} cannot be given ({why}); leave it out")
        fixed = sorted(f"--{d.replace('_', '-')}" for d in given & set(RESUME_FIXED))
        if fixed:
            raise UsageError(f"--resume {top}: {', '.join(fixed)} cannot change in a resumed run (its "
                             "checkpoints fix them); leave them out")
        plan = read_plan(top)
        stored = list(plan["argv"])
        base_args, base_given = parser.parse_args(stored), explicit_flags(parser, stored)
        if "n_worlds" in given and args.n_worlds != base_args.n_worlds:
            raise UsageError(f"--resume {top}: --n-worlds {args.n_worlds} differs from the run's "
                             f"{base_args.n_worlds} (the algorithm's buffers are sized by it)")
        seeds = [int(s) for s in plan["seeds"]]
    else:
        if "seed" in given:
            raise UsageError("--seed and --seeds: give one (--seed s writes one run into OUT, --seeds "
                             "one run per seed into OUT/seed_<s>)")
        seeds = list(args.seeds)
        if len(set(seeds)) != len(seeds):
            raise UsageError(f"--seeds {' '.join(map(str, seeds))}: a seed is repeated")
        top = args.out if args.out is not None else Path("results/train")
        stored, base_args, base_given = argv, args, given
        write_plan(top, seeds, argv, args.backend)
    free = given - {"resume", "out", "seeds", "seed"} if resuming else set()
    finished = finished_test(args.timesteps if resuming and args.timesteps is not None else None)
    for i, s in enumerate(seeds):
        d = seed_dir(top, s)
        prefix = f"seed {s} ({i + 1} of {len(seeds)})"
        status = seed_status(d, finished) if resuming else "new"
        if status == "finished":
            sys.stderr.write(f"[train] {prefix}: {d} is finished, skipped\n")
            continue
        if status == "started":
            a = copy.copy(args)
            a.resume, a.out, a.seeds = d, None, None
            code = train_one(a, given - {"seeds"}, argv, prefix)
        else:
            a = copy.copy(base_args)
            a.resume, a.seeds, a.seed, a.out = None, None, s, d
            a.algo = a.algo or backend.default_algo
            g = (base_given - {"seeds"}) | {"seed", "out"}
            for dest in free:  # the free flags of the resuming command (--timesteps, --torch-threads, ...)
                setattr(a, dest, getattr(args, dest))
                g.add(dest)
            sys.stderr.write(f"[train] {prefix}: training into {d}\n")
            code = train_one(a, g, stored, prefix)
        if code != 0:
            sys.stderr.write(f"[train] {prefix} stopped (exit {code}); `python train.py --resume {top}` "
                             "resumes it and trains the seeds after it\n")
            return code
    try:
        from baselines.curves import write_curves

        png = write_curves(top)
        if png is not None:
            print(f"validation curves of {len(seeds)} seeds: {png}")
    except ImportError as exc:  # matplotlib missing: the runs are saved anyway
        sys.stderr.write(f"no validation-curve figure: {exc}\n")
    return 0
