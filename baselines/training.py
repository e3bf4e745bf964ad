"""Training RL controllers with stable-baselines3; the logic behind ``train.py``.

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
import ast
import copy
import math
import os
import signal
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from swarm_env import strict_json
from swarm_env.config import SCENARIOS
from swarm_env.parallel import UNDEFINED

from ._cli import (
    UsageError,
    failure_rate,
    non_negative_float,
    non_negative_int,
    positive_float,
    positive_int,
    report_errors,
    robot_count,
)
from .checkpoints import (
    MAX_TIMESTEPS,
    atomic_write_bytes,
    atomic_write_text,
    checkpoint_steps,
    load_model,
    load_replay_buffer,
    read_meta,
    read_progress,
    replay_buffer_path,
    resolve_model_path,
    save_model,
    save_replay_buffer,
)
from .run_log import RunLog, read_validation
from .validation import default_eval_every

CONFIG_DIR = Path(__file__).parent / "configs"
# keys of a config section that are ours, not the SB3 algorithm's
SWARM_KEYS = ("n_timesteps", "n_worlds", "env", "normalize", "normalize_reward", "policy", "residual_over")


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


#: the names a ``policy_kwargs`` expression may use besides literals, ``dict`` and ``list``
POLICY_NAMES = ("nn.ReLU", "nn.Tanh", "nn.ELU", "nn.LeakyReLU", "nn.SiLU", "nn.GELU", "nn.Sigmoid")


def parse_policy_kwargs(expr: str) -> dict[str, Any]:
    """Parse an rl-zoo3 ``policy_kwargs`` string such as
    ``dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh)`` without ``eval``.

    The grammar: numbers, strings, ``True``/``False``/``None``, lists, tuples, ``{...}`` and
    ``dict(key=value, ...)``, and the activation names of :data:`POLICY_NAMES`. Anything else
    (a call, an attribute, an import) is a ``ValueError`` naming what was refused.
    """
    try:
        tree = ast.parse(expr, mode="eval")
    except SyntaxError as exc:
        raise ValueError(f"policy_kwargs {expr!r}: not an expression ({exc.msg})") from None

    def refuse(node):
        raise ValueError(f"policy_kwargs {expr!r}: {ast.unparse(node)!r} is not allowed; use literals, "
                         f"dict(...), lists and {', '.join(POLICY_NAMES)}")

    def value(node):
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float, str, bool, type(None))):
            return node.value
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, ast.USub) \
                and isinstance(node.operand, ast.Constant) and type(node.operand.value) in (int, float):
            return -node.operand.value
        if isinstance(node, (ast.List, ast.Tuple)):
            return [value(e) for e in node.elts]
        if isinstance(node, ast.Dict):
            if any(k is None for k in node.keys):
                refuse(node)
            keys = [value(k) for k in node.keys]
            for k, key in zip(node.keys, keys, strict=True):
                if not isinstance(key, str):  # {[1]: 2} would be "unhashable type" deep inside
                    raise ValueError(f"policy_kwargs {expr!r}: the key {ast.unparse(k)} is not a string; "
                                     "keys name SB3 policy arguments")
            return {key: value(v) for key, v in zip(keys, node.values, strict=True)}
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "dict" \
                and not node.args and all(k.arg is not None for k in node.keywords):
            return {k.arg: value(k.value) for k in node.keywords}
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) \
                and f"{node.value.id}.{node.attr}" in POLICY_NAMES:
            import torch.nn as nn

            return getattr(nn, node.attr)
        refuse(node)

    out = value(tree.body)
    if not isinstance(out, dict):
        raise ValueError(f"policy_kwargs {expr!r}: must be a dict, got {type(out).__name__}")
    return out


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


class DefaultsHelp(argparse.ArgumentDefaultsHelpFormatter):
    """Shows a flag's default unless it is None or the help already says it."""

    def _get_help_string(self, action):
        if action.default is None or action.required or "default" in (action.help or ""):
            return action.help
        return super()._get_help_string(action)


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
    ap.add_argument("--backend", default="sb3", choices=["sb3", "rllib", "torchrl"],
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
                         "per env runner; torchrl: one world, the flag is refused)")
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


#: flags a resumed run cannot honour: the checkpoint fixes them
RESUME_FIXED = ("backend", "action_level", "config", "scenario", "n_robots", "episode_seconds",
                "failure_rate", "range_noise", "bearing_noise", "dropout", "randomize_mass",
                "randomize_inertia", "randomize_friction", "randomize_motor", "eval_seeds", "eval_seconds",
                "seeds")


def explicit_flags(parser: argparse.ArgumentParser, argv: list[str] | None) -> set[str]:
    """The destinations of the flags given on the command line (not left at a default)."""
    quiet = copy.deepcopy(parser)
    for action in quiet._actions:
        action.default = argparse.SUPPRESS
    ns, _ = quiet.parse_known_args(argv if argv is not None else sys.argv[1:])
    return set(vars(ns))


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


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    given = explicit_flags(parser, argv)
    # a flag the chosen backend would ignore is refused, not dropped
    sb3_only = {"seeds", "eval_every", "eval_seeds", "eval_seconds", "progress_every"}
    other = {"sb3": {"ray_address", "num_env_runners"},
             "rllib": {"progress_bar", "torch_threads", "save_replay_buffer"} | sb3_only,
             "torchrl": {"ray_address", "num_env_runners", "progress_bar", "tensorboard",
                         "save_replay_buffer"} | sb3_only}[args.backend]
    ignored = sorted(f"--{d.replace('_', '-')}" for d in given & other)
    if ignored:
        sys.stderr.write(f"train.py: error: {', '.join(ignored)} has no effect with "
                         f"--backend {args.backend}\n")
        return 2
    if args.backend == "torchrl":
        from baselines.torchrl_backend import main as torchrl_main

        args.algo = args.algo or "mappo"
        return torchrl_main(args, given, argv)
    args.algo = args.algo or "ppo"
    if args.algo in ("mappo", "ippo"):
        sys.stderr.write(f"train.py: error: --algo {args.algo} trains on --backend torchrl\n")
        return 2
    if args.backend == "rllib":
        from baselines.rllib_backend import main as rllib_main

        return rllib_main(args, argv)
    from .multiseed import is_multiseed

    if args.seeds is not None or (args.resume is not None and is_multiseed(args.resume)):
        return report_errors("train.py", lambda: _train_seeds(parser, args, given, argv), (ValueError,))
    return report_errors("train.py", lambda: _train(args, given, argv), (ValueError,))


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


def _shown(path: Path) -> str:
    """A shipped config's path from the repository root (``baselines/configs/...``), any other
    as given."""
    try:
        return str(Path(path).resolve().relative_to(CONFIG_DIR.resolve().parents[1]))
    except ValueError:
        return str(path)


def _previous_rows(out: Path, done: int, run_dir: Path | None = None) -> list[dict[str, float]]:
    """A resumed run's learning-curve rows up to its checkpoint (``progress.json`` in
    ``out``, else in the resumed run's own directory)."""
    rows = read_progress(out / "progress.json", done)
    if rows is None:
        return _previous_rows(run_dir, done) if run_dir is not None and run_dir != out else []
    return rows


def _say_threads() -> None:
    """One line on stderr: the threads this run computes on (docs/performance.md)."""
    import torch

    from swarm_env import threads

    kernel = (f"up to {threads.max_threads()}, each call's count measured" if threads.adaptive_enabled()
              else f"{threads.max_threads()} (fixed)")
    sys.stderr.write(f"threads: torch {torch.get_num_threads()}, kernel {kernel}; OpenMP wait policy "
                     f"{os.environ.get('OMP_WAIT_POLICY', 'unset (spin)')}\n")


def _train(args: argparse.Namespace, given: set[str], argv: list[str] | None, prefix: str = "") -> int:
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
    residual_over = None
    if cfg.get("residual_over") is not None:  # learn corrections to an analytic policy (baselines.residual)
        from baselines.residual import base_meta, base_policy, residual_vec_env

        residual_over = (plan["meta"]["residual_over"] if plan is not None
                         else base_meta(cfg["residual_over"], venv.task))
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


def _sb3_finished(total: int | None):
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


def _train_seeds(parser: argparse.ArgumentParser, args: argparse.Namespace, given: set[str],
                 argv: list[str] | None, train_one=None, finished_test=None) -> int:
    """``--seeds S ...``: one run per seed into ``OUT/seed_<S>``, one after the other; and
    ``--resume OUT`` of such a run (:mod:`baselines.multiseed`).

    The backend comes in as ``train_one(args, given, argv, prefix) -> exit status`` (one
    run, fresh or resumed from ``args.resume``) and ``finished_test(total)``, the test of a
    seed's directory (:func:`baselines.multiseed.seed_status`); SB3's by default."""
    train_one = train_one or _train
    finished_test = finished_test or _sb3_finished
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
            a.algo = a.algo or "ppo"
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
