"""Training RL controllers with stable-baselines3: the ``sb3`` backend of ``train.py``.

A plug-in of :mod:`baselines.backends` (:func:`train_from_args`, :func:`seed_finished`; its
policies load through :func:`baselines.policies.load_sb3_policy`); the command line is
:mod:`baselines.train_cli`, and what every backend shares (config files, resume rules, the
learning curve) is :mod:`baselines.runs`. Their names stay importable from here too
(``baselines.training.main`` is the command line's ``main``).

One policy is shared by every robot: the environment is :class:`swarm_env.vec_env.SwarmVecEnv`,
in which each robot of each world is one SB3 sub-env. The resolved configuration, the
environment options and the observation layout travel inside the saved ``model.zip``
(attribute ``swarm_env_meta``) together with the observation-normalisation statistics, so a
model is self-contained: :mod:`baselines.policies` loads it for evaluation.

While it trains, a run evaluates its policy on the protocol's validation seeds
(:mod:`baselines.validation`, the rows in ``progress.json``: :mod:`baselines.run_log`),
keeps the best as ``best_model.zip`` and writes progress lines; ``--seeds`` trains one run
per seed into ``OUT/seed_<s>`` (:mod:`baselines.multiseed`) and draws their curves
(:mod:`baselines.curves`). ``docs/training.md`` describes every file.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from swarm_env import strict_json
from swarm_env.parallel import UNDEFINED

from ._cli import DefaultsHelp, UsageError  # noqa: F401  (DefaultsHelp: its old home, kept importable)
from .checkpoints import (  # noqa: F401  (POLICY_NAMES: its old home, kept importable)
    MAX_TIMESTEPS,
    POLICY_NAMES,
    checkpoint_steps,
    load_model,
    load_replay_buffer,
    parse_policy_kwargs,
    read_meta,
    read_progress,
    replay_buffer_path,
    resolve_model_path,
    save_model,
    save_replay_buffer,
)
from .run_log import RunLog, read_validation
from .runs import (  # noqa: F401  (those not used here: their old home, kept importable)
    CONFIG_DIR,
    RESUME_FIXED,
    _shown,
    atomic_write_bytes,
    atomic_write_text,
    default_config,
    env_options_from_args,
    headline_metric,
    load_config,
    plot_learning_curve,
    reference_scores,
    resume_total,
    run_dir_of,
)
from .train_cli import build_parser, explicit_flags, main  # noqa: F401  (their old home, kept importable)
from .validation import default_eval_every

# keys of a config section that are ours, not the SB3 algorithm's
SWARM_KEYS = ("n_timesteps", "n_worlds", "env", "normalize", "normalize_reward", "policy", "residual_over")


def make_vec_env(options: dict[str, Any], n_worlds: int, seed: int):
    from swarm_env.vec_env import SwarmVecEnv

    venv = SwarmVecEnv(n_worlds=n_worlds, **options)
    venv.seed(seed)
    return venv


def _algo_class(algo: str):
    from stable_baselines3 import PPO, SAC

    classes = {"ppo": PPO, "sac": SAC}
    if algo not in classes:
        raise ValueError(f"--algo {algo!r}; allowed {sorted(classes)}")
    return classes[algo]


def algo_kwargs(cfg: dict[str, Any], algo: str = "ppo", source: str = "config") -> dict[str, Any]:
    """The config's keys for the SB3 algorithm's constructor; an unknown key is a
    ``ValueError`` naming it (SB3 would raise a ``TypeError`` deep inside)."""
    import inspect

    kw = {k: v for k, v in cfg.items() if k not in SWARM_KEYS}
    allowed = set(inspect.signature(_algo_class(algo).__init__).parameters) - {"self", "policy", "env"}
    unknown = sorted(set(kw) - allowed)
    if unknown:
        raise ValueError(f"{source}: unknown {algo.upper()} key(s) {unknown}; allowed: {sorted(allowed)} "
                         f"and ours {list(SWARM_KEYS)}")
    if isinstance(kw.get("policy_kwargs"), str):
        try:
            kw["policy_kwargs"] = parse_policy_kwargs(kw["policy_kwargs"])
        except ValueError as exc:
            raise ValueError(f"{source}: {exc}") from None
    return kw


class _Checkpointer:
    """SB3 callback: every ``every`` robot-steps, ``checkpoints/model_<steps>_steps.zip`` with
    the metadata (``attach_meta``) and ``progress.json``, both saved atomically; with
    ``save_buffer`` (SAC) also the checkpoint's replay buffer
    (:func:`baselines.checkpoints.save_replay_buffer`), the previous checkpoint's removed."""

    def __new__(cls, *args, **kwargs):
        from stable_baselines3.common.callbacks import BaseCallback

        class Checkpointer(BaseCallback):
            def __init__(self, out: Path, every: int, attach_meta, recorder, save_buffer: bool = False):
                super().__init__()
                self.dir = out / "checkpoints"
                self.every = every
                self.attach_meta = attach_meta
                self.recorder = recorder
                self.save_buffer = save_buffer
                self.next_at = None

            def _on_training_start(self) -> None:
                self.next_at = (self.num_timesteps // self.every + 1) * self.every

            def _on_step(self) -> bool:
                if self.num_timesteps >= self.next_at:
                    self.attach_meta()
                    path = save_model(self.model, self.dir / f"model_{self.num_timesteps}_steps.zip")
                    if self.save_buffer:  # one buffer on disk: the newest checkpoint's
                        buffer = save_replay_buffer(self.model, path)
                        for old in self.dir.glob("*.replay_buffer.npz"):  # a resumed run's too
                            if old != buffer:
                                old.unlink(missing_ok=True)
                    self.recorder.save_curve()
                    self.next_at = (self.num_timesteps // self.every + 1) * self.every
                return True

        return Checkpointer(*args, **kwargs)


#: the swarm metrics of the training episodes kept in ``progress.json`` (those a world defines)
CURVE_METRICS = ("tracking_rmse_speed", "tracking_rmse_angle", "edge_error_mean",
                 "edge_fraction_within_10pct", "collisions", "effort", "robots_active",
                 "leader_distance_mean", "robots_lost", "goal_reached_fraction", "arrival_time",
                 "obstacle_contacts")


class _Recorder:
    """SB3 callback: learning curve (episode return, swarm metrics) and Ctrl-C handling.

    The episode return is the raw one (before ``VecNormalize``), averaged over the swarm's
    members: a scripted leader and the robots absent from an episode (drawn sizes) earn 0
    and are left out; robots that failed mid-episode count with what they earned."""

    def __new__(cls, *args, **kwargs):
        from stable_baselines3.common.callbacks import BaseCallback

        class Recorder(BaseCallback):
            def __init__(self, log: RunLog, total: int, verbose_lines: bool, t0: float,
                         headline: tuple[str, str, bool] = ("tracking_rmse_speed", "tracking RMSE q̇", True),
                         prefix: str = ""):
                super().__init__()
                self.log = log
                self.total = total  # of the whole run, resumed parts included
                self.verbose_lines = verbose_lines
                self.headline = headline
                self.prefix = f"{prefix}: " if prefix else ""
                self.rows: list[dict[str, float]] = log.training  # a resumed run's rows so far, appended to
                self.returns: np.ndarray | None = None
                self.members: np.ndarray | None = None
                self.swarm = None
                self.t0 = t0  # the run's start on time.time(), earlier parts of a resumed run included

            def _on_training_start(self) -> None:
                self.returns = np.zeros(self.training_env.num_envs)
                venv = self.training_env
                while not hasattr(venv, "world") and hasattr(venv, "venv"):  # VecNormalize, ...
                    venv = venv.venv
                self.swarm = venv if hasattr(venv, "world") else None
                self._snapshot_members()

            def _snapshot_members(self) -> None:
                """The sub-envs that are members this episode (the roles of a leader and of
                absent robots are fixed per episode; stopped robots were members)."""
                from swarm_env.dynamics import ROLE, ROLE_ABSENT, ROLE_LEADER

                if self.swarm is None or self.swarm.world.state is None:
                    self.members = None
                    return
                role = self.swarm.world.state.x[..., ROLE].reshape(-1)
                self.members = (role != ROLE_ABSENT) & (role != ROLE_LEADER)

            def _on_step(self) -> bool:
                rewards = self.locals["rewards"]
                dones = self.locals["dones"]
                infos = self.locals["infos"]
                if hasattr(self.training_env, "get_original_reward"):  # VecNormalize: the raw rewards
                    rewards = self.training_env.get_original_reward()
                self.returns += rewards
                if np.any(dones):
                    ended = [i for i in infos if "swarm_time" in i]
                    who = dones if self.members is None or not np.any(dones & self.members) \
                        else dones & self.members
                    row = {
                        "timesteps": float(self.num_timesteps),
                        "wall_s": time.time() - self.t0,
                        "episode_return": float(self.returns[who].mean()),
                    }
                    for key in CURVE_METRICS:
                        vals = [i[f"swarm_{key}"] for i in ended
                                if f"swarm_{key}" in i and i[f"swarm_{key}"] != UNDEFINED]
                        if vals:
                            row[key] = float(np.nanmean(vals))
                    self.rows.append(row)
                    self.returns[dones] = 0.0
                    self._snapshot_members()  # the worlds have reset: the next episode's
                    key, label, _ = self.headline
                    if self.verbose_lines:  # progress without the optional progress bar
                        value = row.get(key, float("nan"))
                        sys.stderr.write(
                            f"[train] {self.prefix}{self.num_timesteps:>11,d}/{self.total:,d} robot-steps "
                            f"({100 * self.num_timesteps / max(self.total, 1):5.1f} %), "
                            f"{row['wall_s']:6.0f} s, episode return {row['episode_return']:10.2f}, "
                            f"{label.split(' [')[0].split(',')[0]} {value:.3f} (training episodes)\n")
                    self.logger.record("swarm/episode_return", row["episode_return"])
                    if key in row:
                        self.logger.record(f"swarm/{key}", row[key])
                    self.save_curve()
                return True

            def save_curve(self) -> None:
                self.log.save()

        return Recorder(*args, **kwargs)


class _Evaluator:
    """SB3 callback: the evaluation while training and the progress lines.

    Every ``every`` robot-steps (and before the first step of a fresh run) the current
    policy, with the current observation statistics (:class:`baselines.policies.SB3Policy`,
    the path of every evaluation), is scored by ``validator`` on its own environment; the
    row goes into ``log.validation["rows"]``, and a new best (by the validator's primary
    outcome) is saved as ``best/model_<steps>_steps.zip`` and copied to ``best_model.zip``.
    Nothing here draws from a generator of the training run. ``lines``
    (:class:`baselines.validation.ProgressLines`) writes a line at least every ``every_s``
    seconds and after each evaluation."""

    def __new__(cls, *args, **kwargs):
        from stable_baselines3.common.callbacks import BaseCallback

        class Evaluator(BaseCallback):
            def __init__(self, validator, every: int, log: RunLog, lines, out: Path, attach_meta,
                         t0: float, lines_on: bool = True):
                super().__init__()
                self.validator, self.every, self.log, self.lines = validator, every, log, lines
                self.out, self.attach_meta, self.t0, self.lines_on = out, attach_meta, t0, lines_on
                self.next_at = None

            def _on_training_start(self) -> None:
                if self.validator is not None and self.every > 0:
                    self.next_at = (self.num_timesteps // self.every + 1) * self.every
                    if not self.log.validation["rows"]:  # a fresh run: where training starts from
                        self.evaluate("training starts")
                        return
                if self.lines_on:
                    self.lines.line(self.num_timesteps, "training starts")

            def _on_step(self) -> bool:
                if self.next_at is not None and self.num_timesteps >= self.next_at:
                    self.evaluate()
                    self.next_at = (self.num_timesteps // self.every + 1) * self.every
                if self.lines_on:
                    self.lines.tick(self.num_timesteps)
                return True

            def evaluate(self, note: str | None = None) -> None:
                evaluate_now(self.model, self.validator, self.log, self.out, self.attach_meta, self.t0,
                             self.lines if self.lines_on else None, note)

        return Evaluator(*args, **kwargs)


def evaluate_now(model: Any, validator: Any, log: RunLog, out: Path, attach_meta, t0: float,
                 lines: Any = None, note: str | None = None) -> dict[str, Any]:
    """Score ``model`` (SB3, its current weights and observation statistics) on the
    validation seeds, append the row to ``log``, keep a new best and save ``log``."""
    from baselines.policies import META_KEY, SB3Policy

    attach_meta()
    meta = getattr(model, META_KEY)
    steps = int(model.num_timesteps)
    row = validator.row(SB3Policy(model, meta), steps, time.time() - t0)
    val = log.validation
    val["rows"].append(row)
    best = val.get("best")
    if validator.improves(row, None if best is None else best["value"]):
        val["best"] = {"timesteps": steps, "value": validator.value(row)}
        setattr(model, META_KEY, dict(meta, best_on_validation={
            "metric": validator.metric, "better": validator.better, "value": validator.value(row),
            "timesteps": steps, "seeds": list(validator.seeds),
            "episode_seconds": validator.episode_seconds}))
        path = save_model(model, out / "best" / f"model_{steps}_steps.zip")
        atomic_write_bytes(out / "best_model.zip", path.read_bytes())
        attach_meta()
    if lines is not None:
        lines.last_eval = f"{validator.summary(row)} at {steps:,}"
        notes = [n for n in (note, "new best" if val["best"] and val["best"]["timesteps"] == steps else None)
                 if n]
        lines.line(steps, ", ".join(notes) or None)
    log.save()
    return row


def _restore_best(out: Path, run_dir: Path, validation: dict[str, Any], validator: Any, done: int) -> None:
    """A resumed run's best so far: the best of the validation rows it keeps (those up to its
    checkpoint), whose model is ``best/model_<steps>_steps.zip`` (in ``out`` or the resumed
    run's directory), copied back to ``best_model.zip``; the best models of the abandoned
    part after the checkpoint are removed."""
    best = None
    for row in validation["rows"]:
        if validator.improves(row, None if best is None else best["value"]):
            best = {"timesteps": int(row["timesteps"]), "value": validator.value(row)}
    validation["best"] = best
    for d in {out, run_dir}:
        for f in (d / "best").glob("model_*_steps.zip"):
            if checkpoint_steps(f) > done:
                f.unlink(missing_ok=True)
    if best is None:
        (out / "best_model.zip").unlink(missing_ok=True)
        return
    name = f"model_{best['timesteps']}_steps.zip"
    src = next((d / "best" / name for d in (out, run_dir) if (d / "best" / name).is_file()), None)
    if src is None:
        validation["best"] = None
        (out / "best_model.zip").unlink(missing_ok=True)
        sys.stderr.write(f"no best/{name} for the best validation row at {best['timesteps']:,}: the best "
                         "model restarts from the evaluations after the checkpoint\n")
        return
    if src.parent.parent != out:
        atomic_write_bytes(out / "best" / name, src.read_bytes())
    atomic_write_bytes(out / "best_model.zip", src.read_bytes())


def rounded_total(model: Any, done: int, total: int) -> tuple[int, str] | None:
    """Where SB3 stops a run asked for ``total`` robot-steps from ``done``, when that is past
    ``total``: ``(end, why)``, else ``None``. PPO collects whole rollouts of ``n_steps`` per
    sub-env; SAC whole ``train_freq`` steps of every sub-env (a frequency in episodes is not
    known in advance: ``None``)."""
    n_envs = int(model.n_envs)
    if hasattr(model, "n_steps"):
        chunk, why = int(model.n_steps) * n_envs, f"PPO collects whole rollouts of n_steps {model.n_steps}"
    else:
        freq = getattr(model, "train_freq", None)
        unit = getattr(getattr(freq, "unit", None), "value", "step")
        if unit != "step":
            return None
        steps = int(getattr(freq, "frequency", 1))
        chunk, why = steps * n_envs, f"SAC collects train_freq {steps} step(s) of every sub-env at a time"
    remaining = total - done
    if remaining % chunk == 0:
        return None
    end = done + -(-remaining // chunk) * chunk
    return end, f"{why} x {n_envs:,} sub-envs = {chunk:,} robot-steps"


def _resume_plan(args: argparse.Namespace, given: set[str]) -> dict[str, Any]:
    """What a resumed run continues: the checkpoint, its metadata, the remaining steps.
    Refuses (``UsageError``) every flag that the checkpoint fixes."""
    path = resolve_model_path(args.resume)
    data, meta = read_meta(path)
    if "algo" in given and args.algo != meta["algo"]:
        raise UsageError(f"--resume {path}: the checkpoint was trained with --algo {meta['algo']}, "
                         f"not {args.algo}")
    n_worlds = int(meta.get("n_worlds", 16))
    if args.n_worlds is not None and args.n_worlds != n_worlds:
        raise UsageError(f"--resume {path}: --n-worlds {args.n_worlds} differs from the checkpoint's "
                         f"{n_worlds} (the algorithm's buffers are sized by it)")
    done = int(data.get("num_timesteps", 0))
    total = resume_total(path, given, done, args.timesteps, meta.get("timesteps", done))
    return {"path": path, "meta": meta, "done": done, "total": total, "n_worlds": n_worlds}


def _previous_rows(out: Path, done: int, run_dir: Path | None = None) -> list[dict[str, float]]:
    """A resumed run's learning-curve rows up to its checkpoint (``progress.json`` in
    ``out``, else in the resumed run's own directory)."""
    rows = read_progress(out / "progress.json", done)
    if rows is None:
        return _previous_rows(run_dir, done) if run_dir is not None and run_dir != out else []
    return rows


def _residual_base(spec: Any, task: Any) -> dict[str, Any]:
    from baselines.residual import base_meta

    return base_meta(spec, task)


def _say_threads() -> None:
    """One line on stderr: the threads this run computes on (docs/performance.md)."""
    import torch

    from swarm_env import threads

    kernel = (f"up to {threads.max_threads()}, each call's count measured" if threads.adaptive_enabled()
              else f"{threads.max_threads()} (fixed)")
    sys.stderr.write(f"threads: torch {torch.get_num_threads()}, kernel {kernel}; OpenMP wait policy "
                     f"{os.environ.get('OMP_WAIT_POLICY', 'unset (spin)')}\n")


def train_from_args(args: argparse.Namespace, given: set[str], argv: list[str] | None,
                    prefix: str = "") -> int:
    """The backend's ``train`` (:mod:`baselines.backends`): one SB3 run of the command line
    (``given``: the flags set on it), fresh or resumed; ``prefix`` starts its progress lines
    (``--seeds``: which seed)."""
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.vec_env import VecNormalize

    from baselines.policies import META_KEY, layout_of, obs_rms_dict

    if args.torch_threads is not None:
        import torch

        torch.set_num_threads(args.torch_threads)
    # everything that can be refused is checked before the output directory exists
    plan = None
    if args.resume is not None:
        plan = _resume_plan(args, given)
        meta = plan["meta"]
        algo, cfg, options = meta["algo"], meta["hyperparameters"], meta["env_options"]
        n_worlds, timesteps = plan["n_worlds"], plan["total"]
        out = args.out if args.out is not None else run_dir_of(plan["path"])
        seed = args.seed if "seed" in given else int(meta.get("seed", 0))
    else:
        algo = args.algo
        config_file = Path(args.config) if args.config is not None else \
            default_config(algo, args.action_level, args.scenario)
        cfg = load_config(algo, args.action_level, config_file)
        options = env_options_from_args(args, cfg.get("env", {}))
        n_worlds = args.n_worlds if args.n_worlds is not None else int(cfg.get("n_worlds", 16))
        timesteps = int(args.timesteps if args.timesteps is not None else cfg["n_timesteps"])
        out = args.out if args.out is not None else Path("results/train")
        kw = algo_kwargs(cfg, algo, f"--config {config_file}")
        seed = args.seed
    if timesteps < 1:
        raise UsageError(f"--timesteps {args.timesteps}: less than one robot-step")
    if timesteps >= MAX_TIMESTEPS:
        raise UsageError(f"--timesteps {timesteps:.4g} is out of range: allowed [1, 2**53)")
    _algo_class(algo)
    save_buffer = args.save_replay_buffer if args.save_replay_buffer is not None else algo == "sac"
    if save_buffer and algo != "sac":
        raise UsageError(f"--save-replay-buffer: --algo {algo} has no replay buffer")
    # a resumed run's worlds start from new swarms: world w is seeded with seed + done + w
    env_seed = seed + (plan["done"] if plan is not None else 0)
    try:
        venv = make_vec_env(options, n_worlds, env_seed)  # a bad option is a ValueError here
    except TypeError as exc:  # an unknown option name in a file's env section
        raise UsageError(f"{args.resume or args.config or 'env options'}: {exc}") from None
    env = venv
    # learn corrections to an analytic policy (baselines.residual): a resumed run's base is
    # the one its model recorded, never the file its config names now
    residual_over = (plan["meta"].get("residual_over") if plan is not None
                     else None if cfg.get("residual_over") is None
                     else _residual_base(cfg["residual_over"], venv.task))
    if residual_over:
        from baselines.residual import base_policy, residual_vec_env

        env = residual_vec_env(venv, base_policy(residual_over, venv.task))
    if cfg.get("normalize", False) or cfg.get("normalize_reward", False):
        env = VecNormalize(env, norm_obs=bool(cfg.get("normalize", False)),
                           norm_reward=bool(cfg.get("normalize_reward", False)),
                           gamma=float(cfg.get("gamma", 0.99)))
    tb = str(out / "tb") if args.tensorboard else None
    if plan is not None:
        model, meta = load_model(plan["path"], env=env, tensorboard_log=tb)
        rms = meta.get("obs_rms")
        if rms is not None and isinstance(env, VecNormalize):
            env.obs_rms.mean = np.asarray(rms["mean"], dtype=np.float64)
            env.obs_rms.var = np.asarray(rms["var"], dtype=np.float64)
            env.obs_rms.count = float(rms["count"])
        ret = meta.get("ret_rms")
        if ret is not None and isinstance(env, VecNormalize):
            env.ret_rms.mean, env.ret_rms.var, env.ret_rms.count = (float(ret[k])
                                                                   for k in ("mean", "var", "count"))
        if "seed" in given:
            model.set_random_seed(args.seed)
        sys.stderr.write(f"resuming {plan['path']} at {plan['done']:,} of {timesteps:,} robot-steps\n")
        if algo == "sac":
            sys.stderr.write(load_replay_buffer(model, plan["path"]) + "\n")
    else:
        rollout = kw.get("n_steps", 0) * venv.num_envs
        if algo == "ppo" and kw.get("batch_size", 0) > rollout > 0:
            # the shipped batch size assumes 32 worlds x 21 robots; keep whole minibatches
            sys.stderr.write(f"batch_size {kw['batch_size']} > rollout {rollout}: using {rollout}\n")
            kw["batch_size"] = rollout
        model = _algo_class(algo)(cfg.get("policy", "MlpPolicy"), env, seed=args.seed, device="cpu",
                                  tensorboard_log=tb, verbose=0, **kw)
    # evaluation while training: its settings are the checkpoint's in a resumed run
    val_meta = plan["meta"].get("validation") if plan is not None else None
    if args.eval_every is not None:
        eval_every = args.eval_every
    elif plan is not None:
        eval_every = int(val_meta["every"]) if val_meta else 0
    else:
        eval_every = default_eval_every(timesteps)
    validator, previous_val = None, None
    if eval_every > 0:
        from baselines.validation import Validator

        run_dir = run_dir_of(plan["path"]) if plan is not None else out
        if plan is not None:
            previous_val = read_validation(out / "progress.json", plan["done"]) or \
                read_validation(run_dir / "progress.json", plan["done"])
        n_eval = len(val_meta["seeds"]) if val_meta else args.eval_seeds
        eval_seconds = val_meta["episode_seconds"] if val_meta else args.eval_seconds
        same = previous_val is not None and val_meta is not None and \
            previous_val.get("seeds") == val_meta["seeds"] and \
            previous_val.get("episode_seconds") == val_meta["episode_seconds"]
        validator = Validator(options, n_eval, eval_seconds, previous_val["reference"] if same else None)
    _say_threads()
    out.mkdir(parents=True, exist_ok=True)
    command = " ".join(["python train.py"] + (argv if argv is not None else sys.argv[1:]))
    resolved = {
        "algo": algo,
        "hyperparameters": cfg,
        "env_options": options,
        "n_worlds": n_worlds,
        "seed": seed,
        "timesteps": timesteps,
        "layout": layout_of(venv.task),
        "action_level": venv.task.action_level,
        "residual_over": residual_over,
        "config_file": plan["meta"].get("config_file") if plan is not None else _shown(config_file),
        "command": command,
        "commands": (plan["meta"].get("commands", [plan["meta"].get("command")]) if plan else []) + [command],
        # the horizons, so that a table can say when a model is judged on a longer one than it trained on
        "horizon": {"train_episode_seconds": float(venv.task.episode_seconds),
                    "eval_episode_seconds": validator.episode_seconds if validator is not None else None},
        "validation": None if validator is None else {
            **{k: v for k, v in validator.describe().items() if k != "reference"},
            "every": eval_every, "reference_mean": validator.reference["mean"]},
    }

    def attach_meta() -> None:
        meta = dict(resolved)
        meta["timesteps_done"] = int(model.num_timesteps)
        norm = isinstance(env, VecNormalize)
        meta["obs_rms"] = obs_rms_dict(env) if norm and env.norm_obs else None
        meta["ret_rms"] = ({"mean": float(env.ret_rms.mean), "var": float(env.ret_rms.var),
                            "count": float(env.ret_rms.count)} if norm and env.norm_reward else None)
        setattr(model, META_KEY, meta)

    rows = _previous_rows(out, plan["done"], run_dir_of(plan["path"])) if plan is not None else []
    log = RunLog(out, rows)
    if validator is not None:
        kept = list(previous_val["rows"]) if previous_val is not None else []
        log.validation = {**validator.describe(), "every": eval_every, "rows": kept, "best": None}
        if plan is not None:
            _restore_best(out, run_dir_of(plan["path"]), log.validation, validator, plan["done"])
        else:
            (out / "best_model.zip").unlink(missing_ok=True)  # an older run's, in the same directory
            for f in (out / "best").glob("model_*_steps.zip"):
                f.unlink()
    else:
        (out / "best_model.zip").unlink(missing_ok=True)  # not this run's
    # the run's clock: a resumed run continues the earlier parts' wall-clock
    earlier = [r["wall_s"] for r in rows] + [r["wall_s"] + r.get("eval_s", 0.0)
                                             for r in (log.validation or {}).get("rows", [])]
    earlier = [w for w in earlier if math.isfinite(w)]
    run_t0 = time.time() - (max(earlier) if earlier else 0.0)
    headline = headline_metric(options)
    lines_on = not args.progress_bar
    recorder = _Recorder(log, timesteps, lines_on, run_t0, headline, prefix)
    checkpointer = _Checkpointer(out, args.checkpoint_every, attach_meta, recorder, save_buffer)
    from baselines.validation import ProgressLines

    lines = ProgressLines(timesteps, int(model.num_timesteps) if plan is not None else 0, args.progress_every,
                          prefix)
    evaluator = _Evaluator(validator, eval_every, log, lines, out, attach_meta, run_t0, lines_on)
    stopped_by: list[int] = []

    def on_signal(signum, frame):
        stopped_by.append(signum)
        raise KeyboardInterrupt

    old = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    t0 = time.time()
    done_before = int(model.num_timesteps) if plan is not None else 0
    rounded = rounded_total(model, done_before, timesteps)
    if rounded is not None:
        sys.stderr.write(f"--timesteps {timesteps:,}: {rounded[1]}, so the run trains to {rounded[0]:,} "
                         "robot-steps\n")
        lines.total = rounded[0]  # the lines' percentage and ETA count to where SB3 stops
    try:
        model.learn(total_timesteps=timesteps - done_before,
                    callback=CallbackList([recorder, checkpointer, evaluator]),
                    progress_bar=args.progress_bar, reset_num_timesteps=plan is None)
    except KeyboardInterrupt:
        if not stopped_by:
            stopped_by.append(signal.SIGINT)
        sys.stderr.write(f"\n{signal.Signals(stopped_by[0]).name}: saving a checkpoint\n")
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
    interrupted = bool(stopped_by)
    if not interrupted and validator is not None and \
            (not log.validation["rows"] or log.validation["rows"][-1]["timesteps"] != model.num_timesteps):
        evaluate_now(model, validator, log, out, attach_meta, run_t0, lines if lines_on else None, "done")
    elif lines_on:
        lines.line(int(model.num_timesteps), "interrupted" if interrupted else "done")
    wall = time.time() - t0
    resolved["wall_seconds"] = wall + (plan["meta"].get("wall_seconds", 0.0) if plan else 0.0)
    resolved["timesteps_done"] = int(model.num_timesteps)
    resolved["interrupted"] = interrupted
    if validator is not None:
        resolved["validation"]["best"] = log.validation["best"]
    attach_meta()
    name = "interrupted.zip" if interrupted else "model.zip"
    save_model(model, out / name)
    if save_buffer:
        save_replay_buffer(model, out / name)
    elif algo == "sac":
        replay_buffer_path(out / name).unlink(missing_ok=True)  # an older run's, not this model's
    if isinstance(env, VecNormalize):
        env.save(str(out / ".vecnormalize.pkl.tmp"))  # for SB3's own tools; nothing here loads it
        os.replace(out / ".vecnormalize.pkl.tmp", out / "vecnormalize.pkl")
    atomic_write_text(out / "config.json", strict_json.dumps(resolved, indent=2, default=str))
    recorder.save_curve()
    if not interrupted:
        try:
            ref = reference_scores(options, [10_000, 10_001])
            resolved["reference_scores"] = ref
            atomic_write_text(out / "config.json", strict_json.dumps(resolved, indent=2, default=str))
            stage = "PD" if venv.task.action_level == "torque" else "DPD"
            nav = "" if options.get("scenario", "formation") in ("formation", "aggregation") else \
                " with the scenario's terms"
            plot_learning_curve(recorder.rows, out / "learning_curve.png", ref, headline,
                                f"paper's {stage}{nav}, same env")
            if validator is not None:
                from baselines.curves import write_curves

                write_curves(out)
        except ImportError as exc:  # matplotlib missing: the model is saved anyway
            sys.stderr.write(f"no learning-curve figure: {exc}\n")
    best = f"; best on validation: {out / 'best_model.zip'}" if validator is not None and \
        log.validation["best"] is not None else ""
    print(f"saved {out / name} after {model.num_timesteps} robot-steps in {wall:.0f} s{best}")
    return 128 + stopped_by[0] if interrupted else 0


def seed_finished(total: int | None):
    """The SB3 backend's test of a seed's directory for :func:`baselines.multiseed.seed_status`:
    ``None`` with no model file to resume from, ``True`` when its furthest model is a
    ``model.zip`` (not an interrupted run) that reached ``total`` (default: the run's own),
    else ``False``."""
    def finished(directory: Path) -> bool | None:
        try:
            path = resolve_model_path(directory)
        except FileNotFoundError:
            return None
        data, meta = read_meta(path)
        want = int(total if total is not None else meta.get("timesteps", 0))
        return path.name == "model.zip" and not meta.get("interrupted", False) \
            and int(data.get("num_timesteps", 0)) >= want
    return finished
