"""What every backend's training run shares: files written whole, the config files, the
command line's environment options, the resume rules, the run directory of a model, the
reference's scores and the learning curve.

The backends (:mod:`baselines.backends`) and the shared code (:mod:`baselines.train_cli`,
:mod:`baselines.run_log`, :mod:`baselines.multiseed`, :mod:`baselines.curves`,
:mod:`baselines.checkpoints`) import from here; this module imports none of them.
"""

from __future__ import annotations

import argparse
import copy
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from ._cli import UsageError

__all__ = ["atomic_write_bytes", "atomic_write_text", "CONFIG_DIR", "default_config", "load_config",
           "env_options_from_args", "RESUME_FIXED", "resume_total", "run_dir_of", "reference_scores",
           "headline_metric", "plot_learning_curve"]


def atomic_write_bytes(path: Path, payload: bytes) -> None:
    """Write ``payload`` to ``path`` atomically (temporary file beside it, then ``os.replace``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(payload)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically (temporary file, then ``os.replace``)."""
    atomic_write_bytes(Path(path), text.encode("utf-8"))


CONFIG_DIR = Path(__file__).parent / "configs"


def default_config(algo: str, action_level: str, scenario: str | None = None) -> Path:
    """The shipped config for ``algo`` at ``action_level``: ``configs/<algo>_<scenario>.yaml``
    where it exists and has that section (the scenarios' own recipes), else
    ``configs/<algo>.yaml``."""
    import yaml

    if scenario is not None:
        path = CONFIG_DIR / f"{algo}_{scenario}.yaml"
        if path.is_file():
            data = yaml.safe_load(path.read_text())
            if isinstance(data, dict) and action_level in data:
                return path
    return CONFIG_DIR / f"{algo}.yaml"


def load_config(algo: str, action_level: str, path: str | Path | None = None,
                scenario: str | None = None) -> dict[str, Any]:
    """The hyperparameters for ``algo`` at ``action_level`` from a YAML file (rl-zoo3 style;
    default: :func:`default_config`, which knows the scenarios' own files).

    Raises ``FileNotFoundError`` or ``ValueError`` naming the file for a missing file,
    invalid YAML or a missing section.
    """
    import yaml

    path = Path(path) if path is not None else default_config(algo, action_level, scenario)
    if not path.is_file():
        raise FileNotFoundError(f"--config {path}: no such file")
    try:
        data = yaml.safe_load(path.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise ValueError(f"--config {path}: not valid YAML ({' '.join(str(exc).split())})") from None
    if not isinstance(data, dict) or action_level not in data:
        have = sorted(data) if isinstance(data, dict) else type(data).__name__
        raise ValueError(f"--config {path}: no section {action_level!r}; sections: {have}")
    if not isinstance(data[action_level], dict):
        raise ValueError(f"--config {path}: section {action_level!r} is not a mapping")
    return copy.deepcopy(data[action_level])


def _shown(path: Path) -> str:
    """A shipped config's path from the repository root (``baselines/configs/...``), any other
    as given."""
    try:
        return str(Path(path).resolve().relative_to(CONFIG_DIR.resolve().parents[1]))
    except ValueError:
        return str(path)


def env_options_from_args(args: argparse.Namespace, base: dict[str, Any]) -> dict[str, Any]:
    """Environment options: the config's ``env`` section overridden by command-line flags."""
    opts = dict(base)
    opts["action_level"] = args.action_level
    if args.scenario is not None:
        opts["scenario"] = args.scenario
    if args.n_robots is not None:  # N, or a (lo, hi) range drawn at each reset (a list in JSON)
        opts["n_robots"] = list(args.n_robots) if isinstance(args.n_robots, tuple) else args.n_robots
    if args.episode_seconds is not None:
        opts["episode_seconds"] = args.episode_seconds
    for name in ("range_noise", "bearing_noise", "dropout", "failure_rate"):
        v = getattr(args, name)
        if v is not None:
            opts[name] = v
    rand = dict(opts.get("randomize") or {})
    for name in ("mass", "inertia", "motor"):
        v = getattr(args, f"randomize_{name}")
        if v is not None:
            rand[name] = v
    if args.randomize_friction is not None:
        rand["friction"] = list(args.randomize_friction)
    if rand:
        opts["randomize"] = rand
    return opts


#: flags a resumed run cannot honour: the checkpoint fixes them
RESUME_FIXED = ("backend", "action_level", "config", "scenario", "n_robots", "episode_seconds",
                "failure_rate", "range_noise", "bearing_noise", "dropout", "randomize_mass",
                "randomize_inertia", "randomize_friction", "randomize_motor", "eval_seeds", "eval_seconds",
                "seeds")


def resume_total(path: Path, given: set[str], done: int, timesteps: float | None, planned: int,
                 fixed: tuple[str, ...] = RESUME_FIXED) -> int:
    """The whole run's robot-steps for ``--resume path`` from ``done``: ``--timesteps`` or the
    run's ``planned`` total. Refuses (``UsageError``, one line) a flag of ``fixed`` given on
    the command line (the checkpoint fixes it) and a total not past ``done``; the backends
    share it."""
    flags = sorted(f"--{d.replace('_', '-')}" for d in given & set(fixed))
    if flags:
        raise UsageError(f"--resume {path}: {', '.join(flags)} cannot change in a resumed run (its "
                         "checkpoint fixes them); leave them out")
    total = int(timesteps if timesteps is not None else planned)
    if total <= done:
        raise UsageError(f"--resume {path}: the checkpoint has {done:,} robot-steps of a run of "
                         f"{total:,}; pass a larger --timesteps (the whole run's total)")
    return total


def run_dir_of(model_path: Path) -> Path:
    """The run directory a model file belongs to (``run/model.zip``, ``run/checkpoints/x.zip``)."""
    return model_path.parent.parent if model_path.parent.name == "checkpoints" else model_path.parent


def reference_scores(options: dict[str, Any], seeds: list[int]) -> dict[str, float]:
    """Mean metrics of the paper's controller on the training env (for the learning curve)."""
    import warnings

    from baselines.evaluation import evaluate
    from baselines.reference import ReferencePolicy
    from swarm_env.config import make_task

    task = make_task(**options)
    res = evaluate(ReferencePolicy(task), task, seeds)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN metrics (never converged)
        return {k: float(np.nanmean(v)) for k, v in res.metrics.items()}


def headline_metric(options: dict[str, Any]) -> tuple[str, str, bool]:
    """The metric of the learning curve's second panel and of the progress lines, its label
    and whether a log scale suits it: the scenario's outcome where it has one, else the
    tracking error."""
    scenario = options.get("scenario", "formation")
    if scenario == "obstacles":
        return "goal_reached_fraction", "robots in the goal at the episode's end", False
    if scenario == "leader":
        return "leader_distance_mean", "followers' centroid to the leader, time mean [m]", False
    return "tracking_rmse_speed", "tracking RMSE of q̇ [rad/s]", True


def plot_learning_curve(rows: list[dict[str, float]], path: Path, reference: dict[str, float] | None = None,
                        headline: tuple[str, str, bool] = ("tracking_rmse_speed",
                                                           "tracking RMSE of q̇ [rad/s]", True),
                        reference_label: str = "paper's PD, same env"):
    from swarm_env.plotting import require_matplotlib

    plt = require_matplotlib()
    if not rows:
        return None
    t = np.array([r["timesteps"] for r in rows])
    fig, axs = plt.subplots(1, 2, figsize=(10, 3.8))
    axs[0].plot(t, [r["episode_return"] for r in rows], ".-", label="learned policy (training episodes)")
    if reference and math.isfinite(reference.get("episode_return", math.nan)):
        axs[0].axhline(reference["episode_return"], color="k", ls="--", label=reference_label)
        axs[0].legend(fontsize=8)
    axs[0].set_xlabel("timesteps (robot-steps)")
    axs[0].set_ylabel("mean episode return per robot")
    key, label, log = headline
    if any(key in r for r in rows):
        axs[1].plot(t, [r.get(key, np.nan) for r in rows], ".-", label="learned policy (training episodes)")
        if reference and key in reference and math.isfinite(reference[key]):
            axs[1].axhline(reference[key], color="k", ls="--", label=reference_label)
        axs[1].set_ylabel(label)
        if log:
            axs[1].set_yscale("log")
        axs[1].legend(fontsize=8)
    axs[1].set_xlabel("timesteps (robot-steps)")
    for ax in axs:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
