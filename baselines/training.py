"""Training RL controllers with stable-baselines3; the logic behind ``train.py``.

One policy is shared by every robot: the environment is :class:`swarm_env.vec_env.SwarmVecEnv`,
in which each robot of each world is one SB3 sub-env. The resolved configuration, the
environment options and the observation layout travel inside the saved ``model.zip``
(attribute ``swarm_env_meta``) together with the observation-normalisation statistics, so a
model is self-contained: :mod:`baselines.policies` loads it for evaluation.
"""

from __future__ import annotations

import argparse
import ast
import copy
import json
import signal
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

CONFIG_DIR = Path(__file__).parent / "configs"
# keys of a config section that are ours, not the SB3 algorithm's
SWARM_KEYS = ("n_timesteps", "n_worlds", "env", "normalize", "policy")


def load_config(algo: str, action_level: str, path: str | Path | None = None) -> dict[str, Any]:
    """The hyperparameters for ``algo`` at ``action_level`` from a YAML file (rl-zoo3 style)."""
    import yaml

    path = Path(path) if path is not None else CONFIG_DIR / f"{algo}.yaml"
    with open(path) as f:
        data = yaml.safe_load(f)
    if action_level not in data:
        raise ValueError(f"{path}: no section {action_level!r}; sections: {sorted(data)}")
    return copy.deepcopy(data[action_level])


def env_options_from_args(args: argparse.Namespace, base: dict[str, Any]) -> dict[str, Any]:
    """Environment options: the config's ``env`` section overridden by command-line flags."""
    opts = dict(base)
    opts["action_level"] = args.action_level
    if args.scenario is not None:
        opts["scenario"] = args.scenario
    if args.n_robots is not None:
        opts["n_robots"] = args.n_robots
    if args.episode_seconds is not None:
        opts["episode_seconds"] = args.episode_seconds
    for name in ("range_noise", "bearing_noise", "dropout"):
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


def algo_kwargs(cfg: dict[str, Any]) -> dict[str, Any]:
    kw = {k: v for k, v in cfg.items() if k not in SWARM_KEYS}
    if isinstance(kw.get("policy_kwargs"), str):
        kw["policy_kwargs"] = _eval_policy_kwargs(kw["policy_kwargs"])
    return kw


def _eval_policy_kwargs(expr: str) -> dict[str, Any]:
    """Evaluate an rl-zoo3 ``policy_kwargs`` string such as ``dict(net_arch=[64, 64])``."""
    tree = ast.parse(expr, mode="eval")
    allowed = {"dict": dict, "list": list}
    import torch.nn as nn

    allowed.update({"nn": nn})
    return eval(compile(tree, "<policy_kwargs>", "eval"), {"__builtins__": {}}, allowed)  # noqa: S307


class _Recorder:
    """SB3 callback: learning curve (episode return, swarm metrics) and Ctrl-C handling."""

    def __new__(cls, *args, **kwargs):
        from stable_baselines3.common.callbacks import BaseCallback

        class Recorder(BaseCallback):
            def __init__(self, out: Path, total: int, verbose_lines: bool):
                super().__init__()
                self.out = out
                self.total = total
                self.verbose_lines = verbose_lines
                self.rows: list[dict[str, float]] = []
                self.returns: np.ndarray | None = None
                self.t0 = time.time()

            def _on_training_start(self) -> None:
                self.returns = np.zeros(self.training_env.num_envs)

            def _on_step(self) -> bool:
                rewards = self.locals["rewards"]
                dones = self.locals["dones"]
                infos = self.locals["infos"]
                self.returns += rewards
                if np.any(dones):
                    sw = [i["swarm"] for i in infos if "swarm" in i]
                    row = {
                        "timesteps": float(self.num_timesteps),
                        "wall_s": time.time() - self.t0,
                        "episode_return": float(self.returns[dones].mean()),
                    }
                    for key in ("tracking_rmse_speed", "tracking_rmse_angle", "edge_error_mean",
                                "collisions", "effort"):
                        vals = [s[key] for s in sw if s.get(key) is not None]
                        if vals:
                            row[key] = float(np.nanmean(vals))
                    self.rows.append(row)
                    self.returns[dones] = 0.0
                    if self.verbose_lines:  # progress without the optional progress bar
                        rmse = row.get("tracking_rmse_speed", float("nan"))
                        sys.stderr.write(
                            f"[train] {self.num_timesteps:>11,d}/{self.total:,d} robot-steps "
                            f"({100 * self.num_timesteps / max(self.total, 1):5.1f} %), "
                            f"{row['wall_s']:6.0f} s, episode return {row['episode_return']:10.2f}, "
                            f"tracking RMSE q̇ {rmse:.3f} rad/s\n")
                    self.logger.record("swarm/episode_return", row["episode_return"])
                    if "tracking_rmse_speed" in row:
                        self.logger.record("swarm/tracking_rmse_speed", row["tracking_rmse_speed"])
                    self.save_curve()
                return True

            def save_curve(self) -> None:
                with open(self.out / "progress.json", "w") as f:
                    json.dump(self.rows, f, indent=1)

        return Recorder(*args, **kwargs)


def plot_learning_curve(rows: list[dict[str, float]], path: Path, reference: dict[str, float] | None = None):
    from swarm_env.plotting import require_matplotlib

    plt = require_matplotlib()
    if not rows:
        return None
    t = np.array([r["timesteps"] for r in rows])
    fig, axs = plt.subplots(1, 2, figsize=(10, 3.8))
    axs[0].plot(t, [r["episode_return"] for r in rows], ".-")
    axs[0].set_xlabel("timesteps (robot-steps)")
    axs[0].set_ylabel("mean episode return per robot")
    key = "tracking_rmse_speed"
    if key in rows[0]:
        axs[1].plot(t, [r.get(key, np.nan) for r in rows], ".-", label="learned policy (training episodes)")
        if reference and key in reference:
            axs[1].axhline(reference[key], color="k", ls="--", label="paper's PD, same env")
        axs[1].set_ylabel("tracking RMSE of q̇ [rad/s]")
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
        description=(
            "Train a controller shared by all robots with stable-baselines3. At action level "
            "'torque' the policy replaces the paper's PD tracking stage (it outputs both wheels' "
            "normalised voltages); at 'velocity' it replaces the DPD stage (it outputs u_v, u_beta)."
        ),
        formatter_class=DefaultsHelp,
    )
    ap.add_argument("--algo", default="ppo", choices=["ppo", "sac"], help="RL algorithm")
    ap.add_argument("--action-level", default="torque", choices=["torque", "velocity"],
                    help="which stage of the paper's controller the policy replaces")
    ap.add_argument("--timesteps", type=float, default=None,
                    help="robot-steps to train for (default: the config's n_timesteps)")
    ap.add_argument("--n-worlds", type=int, default=None,
                    help="worlds simulated in parallel (default: the config's n_worlds)")
    ap.add_argument("--n-robots", type=int, default=None, help="robots per world (default: scenario's 21)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the algorithm and of world w (seed + w)")
    ap.add_argument("--config", default=None,
                    help="YAML of hyperparameters, rl-zoo3 style (default: baselines/configs/<algo>.yaml)")
    ap.add_argument("--out", type=Path, default=Path("results/train"), help="output directory")
    ap.add_argument("--resume", type=Path, default=None,
                    help="continue training a saved model.zip (its env options are reused)")
    ap.add_argument("--progress-bar", action="store_true", help="show SB3's progress bar (tqdm + rich)")
    ap.add_argument("--tensorboard", action="store_true", help="log to OUT/tb for TensorBoard")
    ap.add_argument("--checkpoint-every", type=int, default=500_000,
                    help="save a checkpoint every this many robot-steps")
    env = ap.add_argument_group("environment options (override the config's env section)")
    env.add_argument("--scenario", default=None, choices=["formation", "aggregation"], help="scenario")
    env.add_argument("--episode-seconds", type=float, default=None, help="episode length [s]")
    env.add_argument("--range-noise", type=float, default=None, help="range noise std [m]")
    env.add_argument("--bearing-noise", type=float, default=None, help="bearing noise std [rad]")
    env.add_argument("--dropout", type=float, default=None, help="neighbour dropout probability")
    env.add_argument("--randomize-mass", type=float, default=None, help="mass ± fraction, e.g. 0.3")
    env.add_argument("--randomize-inertia", type=float, default=None, help="yaw inertia ± fraction")
    env.add_argument("--randomize-friction", type=float, nargs=2, default=None, metavar=("LO", "HI"),
                     help="rolling friction factor range, e.g. 0.5 2.0")
    env.add_argument("--randomize-motor", type=float, default=None, help="motor constants ± fraction")
    return ap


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
    args = build_parser().parse_args(argv)
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback
    from stable_baselines3.common.vec_env import VecNormalize

    from baselines.policies import META_KEY, layout_of, obs_rms_dict

    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    algo_cls = _algo_class(args.algo)
    if args.resume is not None:
        model_probe = algo_cls.load(args.resume, device="cpu")
        meta = getattr(model_probe, META_KEY)
        cfg = meta["hyperparameters"]
        options = meta["env_options"]
        del model_probe
    else:
        cfg = load_config(args.algo, args.action_level, args.config)
        options = env_options_from_args(args, cfg.get("env", {}))
    n_worlds = args.n_worlds or int(cfg.get("n_worlds", 16))
    timesteps = int(args.timesteps if args.timesteps is not None else cfg["n_timesteps"])
    venv = make_vec_env(options, n_worlds, args.seed)
    env = VecNormalize(venv, norm_obs=True, norm_reward=False) if cfg.get("normalize", False) else venv
    tb = str(out / "tb") if args.tensorboard else None
    if args.resume is not None:
        model = algo_cls.load(args.resume, env=env, device="cpu", tensorboard_log=tb)
        rms = getattr(model, META_KEY).get("obs_rms")
        if rms is not None and isinstance(env, VecNormalize):
            env.obs_rms.mean = np.asarray(rms["mean"])
            env.obs_rms.var = np.asarray(rms["var"])
            env.obs_rms.count = rms["count"]
    else:
        kw = algo_kwargs(cfg)
        rollout = kw.get("n_steps", 0) * venv.num_envs
        if args.algo == "ppo" and kw.get("batch_size", 0) > rollout > 0:
            # the shipped batch size assumes 32 worlds x 21 robots; keep whole minibatches
            sys.stderr.write(f"batch_size {kw['batch_size']} > rollout {rollout}: using {rollout}\n")
            kw["batch_size"] = rollout
        model = algo_cls(cfg.get("policy", "MlpPolicy"), env, seed=args.seed, device="cpu",
                         tensorboard_log=tb, verbose=0, **kw)
    resolved = {
        "algo": args.algo,
        "hyperparameters": cfg,
        "env_options": options,
        "n_worlds": n_worlds,
        "seed": args.seed,
        "timesteps": timesteps,
        "layout": layout_of(venv.task),
        "action_level": venv.task.action_level,
        "command": " ".join(["python train.py"] + (argv if argv is not None else sys.argv[1:])),
    }

    def attach_meta() -> None:
        meta = dict(resolved)
        meta["obs_rms"] = obs_rms_dict(env) if isinstance(env, VecNormalize) else None
        setattr(model, META_KEY, meta)

    recorder = _Recorder(out, timesteps, not args.progress_bar)
    every = max(1, int(args.checkpoint_every // venv.num_envs))
    ckpt = CheckpointCallback(save_freq=every, save_path=str(out / "checkpoints"), name_prefix="model",
                              save_vecnormalize=isinstance(env, VecNormalize))
    interrupted = False

    def on_sigint(signum, frame):
        raise KeyboardInterrupt

    old = signal.signal(signal.SIGINT, on_sigint)
    t0 = time.time()
    try:
        model.learn(total_timesteps=timesteps, callback=CallbackList([recorder, ckpt]),
                    progress_bar=args.progress_bar, reset_num_timesteps=args.resume is None)
    except KeyboardInterrupt:
        interrupted = True
        sys.stderr.write("\ninterrupted: saving a checkpoint\n")
    finally:
        signal.signal(signal.SIGINT, old)
    wall = time.time() - t0
    resolved["wall_seconds"] = wall
    resolved["timesteps_done"] = int(model.num_timesteps)
    resolved["interrupted"] = interrupted
    attach_meta()
    name = "interrupted.zip" if interrupted else "model.zip"
    model.save(out / name)
    if isinstance(env, VecNormalize):
        env.save(str(out / "vecnormalize.pkl"))
    (out / "config.json").write_text(json.dumps(resolved, indent=2, default=str))
    recorder.save_curve()
    try:
        ref = reference_scores(options, [10_000, 10_001])
        resolved["reference_scores"] = ref
        (out / "config.json").write_text(json.dumps(resolved, indent=2, default=str))
        plot_learning_curve(recorder.rows, out / "learning_curve.png", ref)
    except ImportError as exc:  # matplotlib missing: the model is saved anyway
        sys.stderr.write(f"no learning-curve figure: {exc}\n")
    print(f"saved {out / name} after {model.num_timesteps} robot-steps in {wall:.0f} s")
    return 130 if interrupted else 0
