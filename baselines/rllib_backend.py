"""Training with Ray RLlib's PPO on the new API stack (``python train.py --backend rllib``), and
loading its checkpoints as policies.

One RLModule, ``"shared"``, acts for every robot: the environment is
:func:`swarm_env.parallel_env` behind RLlib's ``ParallelPettingZooEnv``, and every agent maps
to the one module. It runs on a local Ray instance, or on a cluster with ``--ray-address``;
``--num-env-runners`` scales sampling and ``--n-worlds`` sets the worlds each env runner
steps. ``--timesteps`` counts robot-steps (agent steps) of the whole run, as the
stable-baselines3 trainer does. Everything is written into ``--out``:

=========================  ============================================================
``checkpoint/``            the run's latest RLlib checkpoint (``Algorithm.save_to_path``)
``checkpoints/step_*/``    one every ``--checkpoint-every`` robot-steps, and at the end
``config.json``            the resolved options, timing, the commands, the reference's scores
``progress.json``          one row per iteration that finished episodes (kept on resume)
``learning_curve.png``     from ``progress.json``, when matplotlib is installed
=========================  ============================================================

Each checkpoint directory also holds ``swarm_env_meta.json`` (environment options, action
level, observation layout, hyperparameters, seed, robot-steps done), so a checkpoint is
self-contained: :func:`load_rllib_policy` loads only its RLModule, without a Ray cluster,
and ``--resume`` continues it. Checkpoints are written to a temporary directory and
renamed, JSON files to a temporary file and renamed (``os.replace``). SIGINT or SIGTERM
finishes the current iteration, saves a checkpoint and exits with 128 + the signal
(130, 143). Ray is imported lazily: this module imports without it.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import math
import os
import pickle
import shutil
import signal
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from swarm_env import strict_json

from ._cli import StopRequest
from .policies import LearnedPolicy

__all__ = ["ALGO", "META_FILE", "MODULE_ID", "RLlibPolicy", "RunPlan", "is_rllib_checkpoint",
           "load_rllib_policy", "main", "plan_run", "read_meta", "resolve_checkpoint", "run_dir_of",
           "train_from_args"]

ALGO = "rllib_ppo"
META_FILE = "swarm_env_meta.json"
MODULE_ID = "shared"
ENV_NAME = "swarm_env_parallel"
CONFIG_FILE = Path(__file__).parent / "configs" / "rllib_ppo.yaml"
CONFIG_SECTION = "rllib"
# keys of the config section; everything else is refused
CONFIG_KEYS = ("n_timesteps", "env", "num_envs_per_env_runner", "metrics_num_episodes_for_smoothing",
               "model", "training")
# where Algorithm.save_to_path puts the shared module (ray 2.4x-2.6x)
MODULE_SUBDIR = ("learner_group", "learner", "rl_module", MODULE_ID)
STEP_PREFIX = "step_"
RAY_MISSING = ("Ray RLlib is not installed: pip install torch==2.13.0 && pip install -e '.[rllib]' "
               "(ray pins gymnasium, so use a venv of its own, e.g. make test-rllib's .venv-rllib)")


def _require_ray():
    """``ray`` with RLlib, or ``ImportError`` with the install command."""
    try:
        import ray
        import ray.rllib  # noqa: F401
    except ImportError as exc:
        raise ImportError(RAY_MISSING) from exc
    return ray


# ------------------------------------------------------------------ checkpoint files


def _write_json(path: Path, data: Any) -> None:
    """Write ``data`` as JSON atomically (a temporary file, then ``os.replace``)."""
    from baselines.checkpoints import atomic_write_text

    atomic_write_text(path, strict_json.dumps(data, indent=1, default=_json_default))


def _json_default(x: Any) -> Any:
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)


def read_meta(path: str | Path) -> dict[str, Any]:
    """The ``swarm_env_meta.json`` of an RLlib checkpoint directory written by ``train.py``.

    Raises ``FileNotFoundError`` or ``ValueError`` naming the directory."""
    path = Path(path)
    f = path / META_FILE
    if not path.is_dir():
        raise FileNotFoundError(f"no RLlib checkpoint directory at {path}")
    if not f.is_file():
        raise ValueError(f"{path} has no {META_FILE}: not a checkpoint written by train.py --backend rllib")
    try:
        meta = json.loads(f.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{f}: not JSON ({exc})") from None
    if not isinstance(meta, dict) or meta.get("algo") != ALGO:
        raise ValueError(f"{f}: algo {meta.get('algo') if isinstance(meta, dict) else None!r}, "
                         f"expected {ALGO!r}")
    from baselines.checkpoints import MAX_TIMESTEPS

    for key in ("timesteps", "timesteps_done"):
        v = meta.get(key, 0)
        if not (isinstance(v, int) and not isinstance(v, bool) and 0 <= v < MAX_TIMESTEPS):
            raise ValueError(f"{f}: {key} = {v!r} is out of range: allowed integers in [0, 2**53)")
    return meta


def is_rllib_checkpoint(path: str | Path) -> bool:
    """True for a directory holding RLlib checkpoint files and a ``swarm_env_meta.json`` of
    ``algo: "rllib_ppo"`` (what ``train.py --backend rllib`` writes)."""
    path = Path(path)
    if not (path.is_dir() and (path / "rllib_checkpoint.json").is_file()):
        return False
    try:
        read_meta(path)
    except (OSError, ValueError):
        return False
    return True


def rllib_checkpoint_of(path: str | Path) -> Path | None:
    """The RLlib checkpoint a path names: the checkpoint itself, or of a run directory of
    ``train.py --backend rllib`` (``checkpoint/``, ``checkpoints/step_*/``) the newest
    (:func:`resolve_checkpoint`); ``None`` for anything else. Imports no ray."""
    path = Path(path)
    if not path.is_dir():
        return None
    if is_rllib_checkpoint(path):
        return path
    if is_rllib_checkpoint(path / "checkpoint") or any(
            is_rllib_checkpoint(c) for c in (path / "checkpoints").glob(f"{STEP_PREFIX}*")):
        return resolve_checkpoint(path)
    return None


def is_rllib_run(path: str | Path) -> bool:
    """The backend's ``is_run`` (:mod:`baselines.backends`): an RLlib checkpoint or a run
    directory holding one."""
    return rllib_checkpoint_of(path) is not None


def load_rllib_run(path: str | Path, task: Any = None) -> RLlibPolicy:
    """The backend's ``load``: :func:`load_rllib_policy` of the checkpoint ``path`` names (a
    run directory: its newest)."""
    return load_rllib_policy(rllib_checkpoint_of(path) or path, task)


def resolve_checkpoint(path: str | Path) -> Path:
    """The checkpoint a path names: the checkpoint directory itself, or in a run directory
    the newest (most robot-steps) of ``checkpoint/`` and ``checkpoints/step_*/``."""
    p = Path(path)
    if is_rllib_checkpoint(p):
        return p
    if not p.is_dir():
        raise FileNotFoundError(f"no RLlib checkpoint or run directory at {p}")
    found = [c for c in [p / "checkpoint", *sorted((p / "checkpoints").glob(f"{STEP_PREFIX}*"))]
             if is_rllib_checkpoint(c)]
    if not found:
        raise ValueError(f"{p} has no {META_FILE}: not a checkpoint written by train.py --backend rllib, "
                         "nor a run directory holding one")
    return max(found, key=lambda c: int(read_meta(c).get("timesteps_done", 0)))


def run_dir_of(checkpoint: Path) -> Path:
    """The run directory a checkpoint belongs to (``run/checkpoint``, ``run/checkpoints/step_*``)."""
    checkpoint = checkpoint.resolve()
    return checkpoint.parent.parent if checkpoint.parent.name == "checkpoints" else checkpoint.parent


def _swap_in(tmp: Path, dest: Path) -> None:
    """Move the finished directory ``tmp`` to ``dest``, replacing an older ``dest``."""
    old = dest.with_name(f".{dest.name}.{os.getpid()}.old")
    if dest.exists():
        os.replace(dest, old)
    os.replace(tmp, dest)
    shutil.rmtree(old, ignore_errors=True)


def save_checkpoint(algo: Any, dest: Path, meta: dict[str, Any]) -> Path:
    """``algo.save_to_path`` into a temporary directory, add the metadata, then rename it ``dest``."""
    dest = dest.resolve()
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = dest.with_name(f".{dest.name}.{os.getpid()}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    algo.save_to_path(str(tmp))
    _write_json(tmp / META_FILE, meta)
    _swap_in(tmp, dest)
    return dest


def _copy_checkpoint(src: Path, dest: Path) -> Path:
    tmp = dest.with_name(f".{dest.name}.{os.getpid()}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    shutil.copytree(src, tmp)
    _swap_in(tmp, dest)
    return dest


# ------------------------------------------------------------------ environment and config


def runner_cpus() -> int | None:
    """The CPUs Ray assigned to this process if it is a Ray worker (an env runner), else
    ``None`` (the driver, or Ray not running)."""
    try:
        import ray
    except ImportError:
        return None
    if not ray.is_initialized():
        return None
    ctx = ray.get_runtime_context()
    if ctx.worker.mode != ray.WORKER_MODE:
        return None
    return max(1, int(ctx.get_assigned_resources().get("CPU", 1.0)))


def fit_threads_to_runner() -> int | None:
    """Cap the kernel's threads (``swarm_env.threads.limit_threads``) and torch's at this env
    runner's CPU share (``num_cpus_per_env_runner``, 1 by default), so that runners on one
    machine do not oversubscribe its cores (Ray sets ``OMP_NUM_THREADS`` in its workers, yet
    torch came up with two threads in a 1-CPU runner here: the share is set explicitly).
    Returns the cap, or ``None`` outside a Ray worker."""
    n = runner_cpus()
    if n is None:
        return None
    import torch

    from swarm_env.threads import limit_threads

    limit_threads(n)
    torch.set_num_threads(n)
    return n


def make_env(env_config: dict[str, Any]):
    """The RLlib env creator: :func:`swarm_env.parallel_env` of the options in ``env_config``,
    wrapped as an RLlib ``MultiAgentEnv``."""
    import gymnasium as gym
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    import swarm_env

    fit_threads_to_runner()
    # the swarm's metrics reach RLlib's callbacks through the agents' infos
    env = ParallelPettingZooEnv(swarm_env.parallel_env(**{"infos": "full", **dict(env_config)}))
    # RLlib's wrapper takes its agents and spaces from one reset; with drawn sizes
    # (n_robots=(lo, hi)) the agents differ from reset to reset: declare every possible one
    par = env.par_env
    env.possible_agents = list(par.possible_agents)
    env._agent_ids = set(par.possible_agents)
    env.observation_space = gym.spaces.Dict({a: par.observation_space(a) for a in par.possible_agents})
    env.action_space = gym.spaces.Dict({a: par.action_space(a) for a in par.possible_agents})
    return env


def shared_policy(agent_id: str, *args: Any, **kwargs: Any) -> str:
    """Every robot acts with the one module (the policy mapping function)."""
    return MODULE_ID


def _swarm_value(info: dict[str, Any], key: str) -> float | None:
    """A swarm metric from a robot's flat info ``swarm_<key>``; ``None`` where undefined
    (``swarm_env.UNDEFINED``)."""
    from swarm_env.parallel import UNDEFINED

    v = info.get(f"swarm_{key}")
    return None if v is None or v == UNDEFINED or not math.isfinite(v) else float(v)


def record_swarm_metrics(*, episode: Any, metrics_logger: Any = None, window: int = 10,
                         **kwargs: Any) -> None:
    """RLlib ``on_episode_end`` callback: log the swarm's tracking RMSE of the finished episode
    (a mean over the last ``window`` episodes, as RLlib's episode return)."""
    if metrics_logger is None:
        return
    infos = episode.get_infos(-1)
    info = next(iter(infos.values()), None) if isinstance(infos, dict) else None
    if not isinstance(info, dict):
        return
    for key in ("tracking_rmse_speed", "tracking_rmse_angle"):
        v = _swarm_value(info, key)
        if v is not None:
            metrics_logger.log_value(f"swarm_{key}", v, reduce="mean", window=window)


def load_rllib_config(path: str | Path | None) -> dict[str, Any]:
    """The ``rllib`` section of ``path`` (default ``baselines/configs/rllib_ppo.yaml``), checked."""
    from baselines.runs import load_config

    path = Path(path) if path is not None else CONFIG_FILE
    cfg = load_config(ALGO, CONFIG_SECTION, path)
    unknown = sorted(set(cfg) - set(CONFIG_KEYS))
    if unknown:
        raise ValueError(f"{path}: unknown key(s) {unknown} in section {CONFIG_SECTION!r}; "
                         f"allowed {list(CONFIG_KEYS)}")
    n = cfg.get("n_timesteps")
    if isinstance(n, bool) or not isinstance(n, (int, float)) or not n >= 1:
        raise ValueError(f"{path}: n_timesteps = {n!r}; a number of robot-steps >= 1 is required")
    for part in ("env", "model", "training"):
        if not isinstance(cfg.get(part) or {}, dict):
            raise ValueError(f"{path}: {part} must be a mapping, got {cfg[part]!r}")
    for key, v in (cfg.get("training") or {}).items():
        if isinstance(v, str) and _is_number(v):  # YAML 1.1 reads 1e6 and 1.0e6 as strings
            raise ValueError(f"{path}: training.{key} = {v!r} is a string; write !!float {v} or 1.0e+6")
    _check_rllib_names(cfg, path)
    return cfg


def _check_rllib_names(cfg: dict[str, Any], path: Path) -> None:
    """Refuse ``model`` keys that are not ``DefaultModelConfig`` fields and ``training`` keys
    that ``PPOConfig.training`` does not take (RLlib would raise a bare ``TypeError``)."""
    import inspect

    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    training = set()  # PPOConfig.training passes **kwargs on to AlgorithmConfig.training
    for cls in PPOConfig.__mro__:
        if "training" in vars(cls):
            training |= set(inspect.signature(vars(cls)["training"]).parameters)
    allowed = {"model": {f.name for f in dataclasses.fields(DefaultModelConfig)},
               "training": training - {"self", "kwargs"}}
    for part, names in allowed.items():
        unknown = sorted(set(cfg.get(part) or {}) - names)
        if unknown:
            raise ValueError(f"{path}: unknown {part} key(s) {unknown} (see RLlib's "
                             f"{'DefaultModelConfig' if part == 'model' else 'PPOConfig.training'})")


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def build_ppo_config(cfg: dict[str, Any], options: dict[str, Any], *, seed: int, num_env_runners: int,
                     num_envs_per_env_runner: int):
    """The ``PPOConfig`` (new API stack) for one shared module on the swarm environment."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
    from ray.tune.registry import register_env

    register_env(ENV_NAME, make_env)
    smoothing = int(cfg.get("metrics_num_episodes_for_smoothing", 10))
    return (
        PPOConfig()
        .api_stack(enable_rl_module_and_learner=True, enable_env_runner_and_connector_v2=True)
        .environment(ENV_NAME, env_config=dict(options))
        .framework("torch")
        .multi_agent(policies={MODULE_ID}, policy_mapping_fn=shared_policy, count_steps_by="agent_steps")
        .env_runners(num_env_runners=num_env_runners, num_envs_per_env_runner=num_envs_per_env_runner)
        .learners(num_learners=0)
        .training(**dict(cfg.get("training") or {}))
        .rl_module(model_config=DefaultModelConfig(**dict(cfg.get("model") or {})))
        .callbacks(on_episode_end=functools.partial(record_swarm_metrics, window=smoothing))
        .reporting(metrics_num_episodes_for_smoothing=smoothing)
        .debugging(seed=seed)
    )


def _agent_steps(env_runners: dict[str, Any], n_robots: int) -> int:
    """Robot-steps sampled in one iteration (all robots act every control period)."""
    per_agent = env_runners.get("num_agent_steps_sampled")
    if isinstance(per_agent, dict) and per_agent:
        return int(sum(float(v) for v in per_agent.values()))
    return int(env_runners.get("num_env_steps_sampled", 0)) * n_robots


def _lifetime_agent_steps(env_runners: dict[str, Any]) -> int | None:
    """RLlib's own count of robot-steps over the whole run (restored with a checkpoint)."""
    per_agent = env_runners.get("num_agent_steps_sampled_lifetime")
    if isinstance(per_agent, dict) and per_agent:
        return int(sum(float(v) for v in per_agent.values()))
    return None


def _episode_return(env_runners: dict[str, Any], n_robots: int) -> float:
    """Mean episode return per robot over RLlib's smoothing window (NaN when no episode
    finished in this iteration)."""
    per_agent = env_runners.get("agent_episode_returns_mean")
    if isinstance(per_agent, dict) and per_agent:
        return float(np.mean([float(v) for v in per_agent.values()]))
    v = env_runners.get("episode_return_mean")
    return float("nan") if v is None else float(v) / n_robots


# ------------------------------------------------------------------ the trainer


@dataclasses.dataclass(frozen=True)
class RunPlan:
    """Everything a run is resolved to before Ray starts: a new run, or one resumed."""

    cfg: dict[str, Any]  # the config section (hyperparameters)
    options: dict[str, Any]  # environment options
    task: Any  # swarm_env.config.TaskParams of the options
    out: Path
    seed: int
    done: int  # robot-steps already done (0, or the checkpoint's)
    total: int  # robot-steps of the whole run
    num_env_runners: int
    n_worlds: int  # worlds per env runner
    command: str
    resume: Path | None = None  # the checkpoint continued
    previous: dict[str, Any] = dataclasses.field(default_factory=dict)  # its metadata


def main(args: argparse.Namespace, argv: list[str] | None = None) -> int:
    """``train.py --backend rllib``: train, or continue, RLlib PPO. Returns 0, 2 after a one-line
    error, or 128 + the signal (130, 143) when stopped by SIGINT or SIGTERM."""
    from baselines._cli import report_errors
    from baselines.train_cli import build_parser, explicit_flags

    given = explicit_flags(build_parser(), argv)
    return report_errors("train.py", lambda: train_from_args(args, given, argv), (ValueError,))


def plan_run(args: argparse.Namespace, given: set[str], argv: list[str] | None) -> RunPlan:
    """Resolve the command line (``given``: the flags set explicitly) into a :class:`RunPlan`.

    With ``--resume`` the checkpoint's options, hyperparameters and seed are used and every
    flag it fixes is refused (``UsageError``), as the sb3 backend does."""
    from baselines._cli import UsageError
    from baselines.runs import RESUME_FIXED, env_options_from_args, resume_total
    from swarm_env.config import make_task

    if args.algo != "ppo":
        raise UsageError(f"--algo {args.algo}: the rllib backend trains PPO only")
    if args.tensorboard:
        raise UsageError("--tensorboard is for the sb3 backend (the rllib backend's curve is progress.json)")
    num_env_runners = 0 if args.num_env_runners is None else int(args.num_env_runners)
    if num_env_runners < 0:
        raise UsageError(f"--num-env-runners must be >= 0, got {num_env_runners}")
    command = " ".join(["python train.py"] + (argv if argv is not None else sys.argv[1:]))
    if args.resume is not None:
        path = resolve_checkpoint(args.resume).resolve()
        meta = read_meta(path)
        done = int(meta["timesteps_done"])
        total = resume_total(path, given, done, args.timesteps, meta.get("timesteps", done),
                             tuple(f for f in RESUME_FIXED if f != "backend"))
        cfg, options = meta["hyperparameters"], meta["env_options"]
        seed = args.seed if "seed" in given else int(meta["seed"])
        out = args.out if args.out is not None else run_dir_of(path)
    else:
        path, meta = None, {}
        cfg = load_rllib_config(args.config)
        options = env_options_from_args(args, cfg.get("env") or {})
        done, seed = 0, int(args.seed)
        total = int(args.timesteps if args.timesteps is not None else cfg["n_timesteps"])
        out = args.out if args.out is not None else Path("results/train")
    n_worlds = int(args.n_worlds if args.n_worlds is not None else cfg.get("num_envs_per_env_runner", 1))
    return RunPlan(cfg=cfg, options=options, task=make_task(**options), out=Path(out), seed=seed, done=done,
                   total=total, num_env_runners=num_env_runners, n_worlds=n_worlds, command=command,
                   resume=path, previous=meta)


def _rows_upto(directory: Path, done: int) -> list[dict[str, Any]]:
    from baselines.checkpoints import read_progress

    return read_progress(directory / "progress.json", done) or []


def _previous_rows(plan: RunPlan) -> list[dict[str, Any]]:
    """A resumed run's learning-curve rows up to its checkpoint, from ``--out`` or else the run's
    directory (rows past the checkpoint, from a later part that is being redone, are dropped)."""
    if plan.resume is None:
        return []
    return _rows_upto(plan.out, plan.done) or _rows_upto(run_dir_of(plan.resume), plan.done)


def train_from_args(args: argparse.Namespace, given: set[str], argv: list[str] | None,
                    prefix: str = "") -> int:
    """The backend's ``train`` (:mod:`baselines.backends`): train, or continue, RLlib PPO as
    the command line says; ``prefix`` goes unused (``--seeds`` is not this backend's)."""
    from baselines._cli import UsageError

    try:
        ray = _require_ray()
    except ImportError as exc:
        raise UsageError(str(exc)) from None
    plan = plan_run(args, given, argv)  # everything that can be refused, before Ray starts
    started_ray = False
    if not ray.is_initialized():
        if args.ray_address is None:
            ray.init(address="local", num_cpus=max(os.cpu_count() or 1, plan.num_env_runners + 1),
                     include_dashboard=False)
        else:
            ray.init(address=args.ray_address)
        started_ray = True
    try:
        return _run(ray, plan, args)
    finally:
        if started_ray:
            ray.shutdown()


def _run(ray: Any, plan: RunPlan, args: argparse.Namespace) -> int:
    # a resumed run seeds its env runners past the first run's seeds: it does not replay its swarms
    run_seed = plan.seed + plan.done
    algo = build_ppo_config(plan.cfg, plan.options, seed=run_seed, num_env_runners=plan.num_env_runners,
                            num_envs_per_env_runner=plan.n_worlds).build_algo()
    try:
        return _loop(algo, ray, plan, args, run_seed)
    finally:
        algo.stop()
        logdir = getattr(algo, "logdir", None)
        if logdir and os.path.isdir(logdir) and not os.listdir(logdir):
            os.rmdir(logdir)  # the empty ~/ray_results/<date> directory every Algorithm makes


def _loop(algo: Any, ray: Any, plan: RunPlan, args: argparse.Namespace, run_seed: int) -> int:
    """Train ``algo`` to the plan's total; checkpoints, progress rows, config.json and the curve."""
    from baselines.policies import layout_of
    from baselines.runs import plot_learning_curve, reference_scores

    n_robots = plan.task.config.n
    if plan.resume is not None:
        algo.restore_from_path(str(plan.resume))
        sys.stderr.write(f"[train] resuming {plan.resume} at {plan.done:,} of {plan.total:,} robot-steps\n")
    out = plan.out
    out.mkdir(parents=True, exist_ok=True)
    commands = plan.previous.get("commands", [plan.previous["command"]] if "command" in plan.previous else [])
    resolved: dict[str, Any] = {
        "algo": ALGO,
        "backend": "rllib",
        "hyperparameters": plan.cfg,
        "env_options": plan.options,
        "action_level": plan.task.action_level,
        "layout": layout_of(plan.task),
        "seed": plan.seed,
        "env_runner_seed": run_seed,
        "timesteps": plan.total,
        "num_env_runners": plan.num_env_runners,
        "num_envs_per_env_runner": plan.n_worlds,
        "ray_address": args.ray_address,
        "ray_version": ray.__version__,
        "resumed_from": None if plan.resume is None else str(plan.resume),
        "command": plan.command,
        "commands": [*commands, plan.command],
    }
    done = plan.done

    def meta(interrupted: bool = False) -> dict[str, Any]:
        return {**resolved, "timesteps_done": done, "interrupted": interrupted}

    rows = _previous_rows(plan)
    iteration = int(rows[-1].get("iteration", 0)) if rows else 0
    every = int(args.checkpoint_every)
    next_ckpt = (done // every + 1) * every
    stop = StopRequest("iteration")
    t0 = time.time()
    sys.stderr.write(f"[train] RLlib PPO, {n_robots} robots, {plan.num_env_runners} env runner(s) x "
                     f"{plan.n_worlds} world(s), to {plan.total:,} robot-steps, out {out}\n")
    try:
        with stop:
            while done < plan.total and stop.signum is None:
                result = algo.train()
                iteration += 1
                er = result.get("env_runners", {})
                done += _agent_steps(er, n_robots)
                row = {"iteration": iteration, "timesteps": float(done), "wall_s": time.time() - t0,
                       "episode_return": _episode_return(er, n_robots),
                       "episodes": float(er.get("num_episodes_lifetime", float("nan"))),
                       "rllib_agent_steps_lifetime": _lifetime_agent_steps(er)}
                for key in ("tracking_rmse_speed", "tracking_rmse_angle"):
                    v = er.get(f"swarm_{key}")
                    if v is not None and math.isfinite(float(v)):
                        row[key] = float(v)
                if math.isfinite(row["episode_return"]):
                    rows.append(row)
                    _write_json(out / "progress.json", rows)
                    rmse = row.get("tracking_rmse_speed", float("nan"))
                    episodes = (f"mean episode return {row['episode_return']:10.2f} per robot, "
                                f"tracking RMSE q̇ {rmse:.3f} rad/s")
                else:
                    episodes = "no episode finished in this iteration"
                sys.stderr.write(
                    f"[train] iteration {iteration:4d}: {done:>11,d}/{plan.total:,d} robot-steps "
                    f"({100 * done / plan.total:5.1f} %), {row['wall_s']:6.0f} s, {episodes}\n")
                if next_ckpt <= done < plan.total:
                    save_checkpoint(algo, out / "checkpoints" / f"{STEP_PREFIX}{done:012d}", meta())
                    next_ckpt = (done // every + 1) * every
    except KeyboardInterrupt:  # a second signal (or one that reached Python another way)
        stop.signum = stop.signum or signal.SIGINT
        sys.stderr.write("\n[train] interrupted: saving a checkpoint\n")
    stopped_by = stop.signum
    interrupted = stopped_by is not None
    wall = time.time() - t0
    resolved["wall_seconds"] = wall + float(plan.previous.get("wall_seconds", 0.0))
    last = save_checkpoint(algo, out / "checkpoints" / f"{STEP_PREFIX}{done:012d}", meta(interrupted))
    final = _copy_checkpoint(last, (out / "checkpoint").resolve())
    resolved.update(timesteps_done=done, interrupted=interrupted)
    _write_json(out / "config.json", resolved)
    _write_json(out / "progress.json", rows)
    if not interrupted:
        try:
            ref = reference_scores(plan.options, [10_000, 10_001])
            resolved["reference_scores"] = ref
            _write_json(out / "config.json", resolved)
            plot_learning_curve(rows, out / "learning_curve.png", ref)
        except ImportError as exc:  # matplotlib missing: the checkpoint is saved anyway
            sys.stderr.write(f"no learning-curve figure: {exc}\n")
    print(f"saved {final} after {done} robot-steps in {wall:.0f} s"
          + (f" ({signal.Signals(stopped_by).name})" if interrupted else ""))
    return 128 + int(stopped_by) if interrupted else 0


# ------------------------------------------------------------------ evaluation


class RLlibPolicy(LearnedPolicy):
    """The shared RLModule of an RLlib checkpoint acting on raw environment observations.

    ``predict(obs (M, obs_dim))`` returns the deterministic action (the mean of the action
    distribution) clipped to [-1, 1], shape ``(M, 2)`` float32; torch inference on the CPU.
    """

    def __init__(self, module: Any, meta: dict[str, Any], name: str = "rllib"):
        self.module = module
        self.meta = meta
        self.name = name
        self.action_level = meta["action_level"]
        self._dist_cls = module.get_inference_action_dist_cls()

    def act(self, obs: np.ndarray) -> np.ndarray:
        import torch
        from ray.rllib.core.columns import Columns

        obs = np.asarray(obs, dtype=np.float32)
        single = obs.ndim == 1
        batch = torch.from_numpy(np.ascontiguousarray(obs.reshape(1, -1) if single else obs))
        with torch.no_grad():
            out = self.module.forward_inference({Columns.OBS: batch})
            dist = self._dist_cls.from_logits(out[Columns.ACTION_DIST_INPUTS])
            a = dist.to_deterministic().sample().cpu().numpy()
        a = np.clip(a, -1.0, 1.0).astype(np.float32)
        return a[0] if single else a


def _module_dir(path: Path) -> Path:
    d = path.joinpath(*MODULE_SUBDIR)
    if not d.is_dir():
        raise ValueError(f"{path}: no RLModule {MODULE_ID!r} at {'/'.join(MODULE_SUBDIR)}")
    return d


# what a module_state.pkl of numpy arrays needs; anything else is refused, not unpickled
_STATE_GLOBALS = frozenset({
    ("collections", "OrderedDict"), ("numpy", "dtype"), ("numpy", "ndarray"),
    ("numpy._core.numeric", "_frombuffer"), ("numpy.core.numeric", "_frombuffer"),
    ("numpy._core.multiarray", "_reconstruct"), ("numpy.core.multiarray", "_reconstruct"),
    ("numpy._core.multiarray", "scalar"), ("numpy.core.multiarray", "scalar"),
})


class _ArraysOnly(pickle.Unpickler):
    """Unpickles a dict of numpy arrays and nothing else (no other class, no function)."""

    def find_class(self, module: str, name: str) -> Any:
        if (module, name) in _STATE_GLOBALS:
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"refusing to unpickle {module}.{name} "
                                     "(a module state holds arrays only)")


def read_module_state(module_dir: Path) -> dict[str, np.ndarray]:
    """The network weights in ``module_state.pkl``, read without running code from the file."""
    f = module_dir / "module_state.pkl"
    if not f.is_file():
        raise ValueError(f"{module_dir}: no module_state.pkl")
    try:
        with open(f, "rb") as fh:
            state = _ArraysOnly(fh).load()
    except (pickle.UnpicklingError, EOFError, AttributeError, TypeError, ValueError) as exc:
        raise ValueError(f"{f}: {exc}") from None
    if not (isinstance(state, dict) and all(isinstance(v, np.ndarray) for v in state.values())):
        raise ValueError(f"{f}: not a dict of arrays")
    return dict(state)


def build_module(meta: dict[str, Any]) -> Any:
    """A fresh PPO RLModule of the network and spaces that ``meta`` describes (untrained)."""
    from gymnasium import spaces
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.algorithms.ppo.ppo_catalog import PPOCatalog
    from ray.rllib.algorithms.ppo.torch.default_ppo_torch_rl_module import DefaultPPOTorchRLModule
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec

    from swarm_env.config import make_task
    from swarm_env.observation import ObsLayout

    layout = ObsLayout(make_task(**meta["env_options"]))
    model = dict(meta["hyperparameters"].get("model") or {})
    # the model config as training resolved it: PPO's own defaults under the config's
    model_config = PPOConfig().rl_module(model_config=DefaultModelConfig(**model)).model_config
    spec = RLModuleSpec(module_class=DefaultPPOTorchRLModule, catalog_class=PPOCatalog,
                        observation_space=spaces.Box(layout.low, layout.high, dtype=np.float32),
                        action_space=spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32),
                        model_config=model_config, inference_only=False)
    return spec.build()


def load_rllib_policy(path: str | Path, task: Any = None) -> RLlibPolicy:
    """Load the shared RLModule of a checkpoint written by ``train.py --backend rllib``.

    Checks it against ``task`` (action level and observation layout) if given. Only the
    module is loaded, and no Ray cluster is started. Nothing in the checkpoint is unpickled
    but its arrays of weights: the network is rebuilt from ``swarm_env_meta.json`` and the
    weights must fit it exactly. Torch runs on one thread (the batches are one swarm's
    robots) unless ``OMP_NUM_THREADS`` is set. Raises ``FileNotFoundError`` or
    ``ValueError`` naming the directory.
    """
    path = Path(path)
    meta = read_meta(path)
    if task is not None:
        from baselines.policies import check_compatible

        check_compatible(meta, task, str(path))
    _require_ray()
    import torch

    if "OMP_NUM_THREADS" not in os.environ:
        torch.set_num_threads(1)
    state = read_module_state(_module_dir(path))
    module = build_module(meta)
    want = set(module.state_dict())
    if set(state) != want:
        raise ValueError(f"{path}: the weights do not fit the network its metadata describes (missing "
                         f"{sorted(want - set(state))}, unexpected {sorted(set(state) - want)})")
    try:
        module.set_state(state)
    except RuntimeError as exc:  # a shape that differs
        raise ValueError(f"{path}: the weights do not fit the network its metadata describes: "
                         f"{exc}") from None
    module.eval()
    name = path.resolve().parent.name if path.resolve().name == "checkpoint" else path.resolve().name
    return RLlibPolicy(module, meta, name=name)
