"""MAPPO and IPPO on TorchRL: one policy shared by every robot, a critic per algorithm.

``python train.py --backend torchrl --algo mappo|ippo --out DIR`` (or :func:`train`):

* the env is :class:`baselines.torchrl_batched.SwarmTorchRLEnv`, ``n_worlds`` worlds of
  the batched engine in one call, with the keys and values of :func:`swarm_env.parallel_env`
  with ``black_death=True`` behind TorchRL's ``PettingZooWrapper`` (``make_torchrl_env(...,
  wrapper=True)``; one group, ``"robot"``; the env's ``state()``, every robot's global rows
  ``(N, 14)``, at the root of each step): every possible agent is in the group all episode,
  so drawn sizes (``n_robots = (lo, hi)``) and failures (``failure_rate``) train, the robots
  that do not act masked;
* the actor is a ``MultiAgentMLP`` with ``share_params=True`` (one network for all robots)
  on each robot's own observation, a tanh-squashed Gaussian within the action box
  ``[-1, 1]²``;
* the critic is MAPPO's centralised one on the global state (the flattened ``state``, one
  value per robot) or IPPO's local one on the robot's own observation (shared too);
* PPO's clipped loss with GAE (``ClipPPOLoss``), rollouts from a ``Collector``. A robot
  that does not act at a step (absent from the draw, or failed: the env's ``active`` info
  is 0) is left out of every term of the loss (``loss_mask_key``), and a robot that fails
  during a step is terminated there for GAE, so no value is bootstrapped past its failure.

What is written into ``DIR``, as the SB3 and RLlib backends write theirs:

=================================  =========================================================
``model.pt``                       the final checkpoint (``interrupted.pt`` after SIGINT or
                                   SIGTERM, which exits with 130 or 143)
``checkpoints/model_<N>_steps.pt`` every ``--checkpoint-every`` robot-steps
``config.json``                    the resolved run: algorithm, hyperparameters, env options,
                                   seed, commands, timing, the reference's scores
``progress.json``                  one row per batch in which episodes ended (robot-steps,
                                   wall time, mean episode return per robot, reward per
                                   acting robot-step); kept on resume
``learning_curve.png``             from ``progress.json``, when matplotlib is installed
=================================  =========================================================

Each ``.pt`` is self-contained: the actor's, critic's and Adam's state, the robot-steps done
and the run's metadata (a JSON string: env options, observation layout, network sizes), all
plain tensors and Python values, read back with ``torch.load(weights_only=True)``, so
nothing in it is unpickled as code. Files are written to a temporary name and renamed.
``--resume DIR`` continues from the newest readable checkpoint (a truncated one is passed
over with a warning naming it). The actor loads as a deterministic policy
(:class:`TorchRLPolicy`, the mean action) for ``baselines.evaluation`` beside SB3 and
RLlib policies.

Torch runs on the threads given (``torch_threads``, default 1: the batches are small).
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from baselines.checkpoints import (
    MAX_TIMESTEPS,
    _one_line,
    atomic_write_bytes,
    atomic_write_text,
    newest_readable,
)
from baselines.policies import LearnedPolicy, check_compatible, layout_of
from swarm_env import strict_json

__all__ = ["ALGOS", "TorchRLConfig", "build", "train", "resume", "TorchRLPolicy", "load_torchrl_policy",
           "is_torchrl_run", "read_checkpoint", "resolve_checkpoint", "train_from_args"]

ALGOS = ("mappo", "ippo")
GROUP = "robot"
#: the ``format`` entry of every checkpoint this module writes
FORMAT = "swarm_env.torchrl/1"
#: a run directory's final and interrupted checkpoints (then ``checkpoints/model_<N>_steps.pt``)
FINAL, INTERRUPTED = "model.pt", "interrupted.pt"


@dataclass(frozen=True)
class TorchRLConfig:
    """PPO's hyperparameters for :func:`train` (the TorchRL multi-agent tutorial's, scaled
    to a swarm of 21): ``frames_per_batch`` env steps per update (each holds every robot),
    ``epochs`` passes over it in ``minibatch`` env steps, discount ``gamma`` and GAE's
    ``lmbda``, ``clip`` ε, ``entropy`` coefficient, ``lr`` Adam's step, ``hidden`` the width
    of both networks' two layers, ``max_grad_norm`` the gradient clip; ``n_worlds`` worlds
    stepped together (:class:`baselines.torchrl_batched.SwarmTorchRLEnv`, a divisor of
    ``frames_per_batch``; ``None``: one world without a batch dimension); ``reward_scale``
    multiplies the rewards that GAE and the critic see (> 0; the logged rewards stay the
    env's), and ``normalize_advantage`` standardises each minibatch's advantages, what
    SB3's PPO does by default and its ``VecNormalize`` does for the rewards; ``init_scale``
    is the actor's initial exploration scale (the Gaussian's before the tanh, at a zero
    output; SB3's ``log_std_init`` as a scale: 0.135 for −2), small for a residual that
    should start near its base."""

    frames_per_batch: int = 1000
    epochs: int = 4
    minibatch: int = 250
    gamma: float = 0.95
    lmbda: float = 0.9
    clip: float = 0.2
    entropy: float = 1e-3
    lr: float = 3e-4
    hidden: int = 64
    max_grad_norm: float = 1.0
    n_worlds: int | None = None
    reward_scale: float = 1.0
    normalize_advantage: bool = False
    init_scale: float = 1.0

    def __post_init__(self):
        for name in ("frames_per_batch", "epochs", "minibatch", "hidden"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} = {v!r}: must be a whole number >= 1")
        w = self.n_worlds
        if w is not None and (isinstance(w, bool) or not isinstance(w, int) or w < 1
                              or self.frames_per_batch % w):
            raise ValueError(f"n_worlds = {w!r}: must be a whole number >= 1 that divides frames_per_batch = "
                             f"{self.frames_per_batch}, or null")
        if self.minibatch > self.frames_per_batch:
            raise ValueError(f"minibatch = {self.minibatch} > frames_per_batch = {self.frames_per_batch}")
        if not isinstance(self.normalize_advantage, bool):
            raise ValueError(f"normalize_advantage = {self.normalize_advantage!r}: must be true or false")
        for name in ("gamma", "lmbda", "clip", "entropy", "lr", "max_grad_norm", "reward_scale",
                     "init_scale"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ValueError(f"{name} = {v!r}: must be a number")
        for name, lo, hi in (("gamma", 0.0, 1.0), ("lmbda", 0.0, 1.0), ("clip", 0.0, 1.0)):
            v = getattr(self, name)
            if not (lo < v <= hi):
                raise ValueError(f"{name} = {v!r}: allowed ({lo}, {hi}]")
        for name in ("entropy", "lr", "max_grad_norm", "reward_scale", "init_scale"):
            v = getattr(self, name)
            positive = name in ("lr", "reward_scale", "init_scale")
            if not (math.isfinite(v) and v >= 0) or (positive and v == 0):
                raise ValueError(f"{name} = {v!r}: must be finite and {'> 0' if positive else '>= 0'}")

    @classmethod
    def from_section(cls, section: dict[str, Any], source: str) -> TorchRLConfig:
        """The config of a YAML section's hyperparameters (every key but ``n_timesteps`` and
        ``env``); an unknown key or a bad value is a ``ValueError`` naming ``source``."""
        kw = {k: v for k, v in section.items() if k not in CONFIG_OWN_KEYS}
        fields = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(kw) - set(fields))
        if unknown:
            raise ValueError(f"{source}: unknown key(s) {unknown}; allowed: {fields} and ours "
                             f"{list(CONFIG_OWN_KEYS)}")
        try:
            return cls(**kw)
        except ValueError as exc:
            raise ValueError(f"{source}: {exc}") from None


#: keys of a config section that are ours, not the hyperparameters'
CONFIG_OWN_KEYS = ("n_timesteps", "env")


def _actor_net(obs_dim: int, act_dim: int, n_agents: int, hidden: int, init_scale: float = 1.0):
    """The shared actor: an MLP to the location and scale of each action's Gaussian (before
    the tanh); the scale is a softplus biased so that a zero output gives ``init_scale``."""
    import torch
    from tensordict.nn import NormalParamExtractor
    from torchrl.modules import MultiAgentMLP

    return torch.nn.Sequential(
        MultiAgentMLP(n_agent_inputs=obs_dim, n_agent_outputs=2 * act_dim, n_agents=n_agents,
                      centralised=False, share_params=True, depth=2, num_cells=hidden,
                      activation_class=torch.nn.Tanh),
        NormalParamExtractor(scale_mapping=f"biased_softplus_{float(init_scale)}"))


def _state_critic(state_rows: int, state_dim: int, n_agents: int, hidden: int):
    """MAPPO's critic: the flattened global state ``(..., R, S)`` (every robot's row, a
    leader's and the absent robots' included) to one value per agent ``(..., N, 1)``."""
    import torch

    class _StateCritic(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.net = torch.nn.Sequential(
                torch.nn.Linear(state_rows * state_dim, hidden), torch.nn.Tanh(),
                torch.nn.Linear(hidden, hidden), torch.nn.Tanh(), torch.nn.Linear(hidden, n_agents))

        def forward(self, state):
            return self.net(state.flatten(-2)).unsqueeze(-1)

    return _StateCritic()


def _critic_net(algo: str, obs_dim: int, state_rows: int, state_dim: int, n_agents: int, hidden: int):
    import torch
    from torchrl.modules import MultiAgentMLP

    if algo == "mappo":
        return _state_critic(state_rows, state_dim, n_agents, hidden), ["state"]
    return (MultiAgentMLP(n_agent_inputs=obs_dim, n_agent_outputs=1, n_agents=n_agents, centralised=False,
                          share_params=True, depth=2, num_cells=hidden, activation_class=torch.nn.Tanh),
            [(GROUP, "observation")])


def _active_infos(raw):
    """``raw`` with each agent's info cut to its ``active`` mask: TorchRL's wrapper converts
    every entry of every agent's info to a tensor at every step (24 robot keys: about a
    quarter of its step time here), and training reads only the mask."""
    from pettingzoo.utils.wrappers import BaseParallelWrapper

    class ActiveInfos(BaseParallelWrapper):
        def reset(self, seed=None, options=None):
            obs, infos = self.env.reset(seed=seed, options=options)
            return obs, {a: {"active": i["active"]} for a, i in infos.items()}

        def step(self, actions):
            obs, rewards, terminated, truncated, infos = self.env.step(actions)
            return obs, rewards, terminated, truncated, {a: {"active": i["active"]} for a, i in infos.items()}

    return ActiveInfos(raw)


def make_torchrl_env(options: dict[str, Any], seed: int, n_worlds: int | None = None, wrapper: bool = False):
    """The swarm env as a TorchRL env and the task behind it: by default the batched env
    over the engine (:class:`baselines.torchrl_batched.SwarmTorchRLEnv`, ``n_worlds``
    worlds); with ``wrapper`` one world through TorchRL's ``PettingZooWrapper`` (the global
    state returned, ``black_death=True``; the infos cut to the mask,
    ``("robot", "info", "active")``), the same keys, kept as the reference it is tested on."""
    if not wrapper:
        from baselines.torchrl_batched import SwarmTorchRLEnv

        env = SwarmTorchRLEnv(n_worlds, seed=seed, **dict(options))
        return env, env.task
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    import swarm_env

    raw = swarm_env.parallel_env(black_death=True, **dict(options))
    env = PettingZooWrapper(env=_active_infos(raw), return_state=True, categorical_actions=False, seed=seed)
    return env, raw.task


def _policy_module(net, spec_low, spec_high):
    from tensordict.nn import TensorDictModule
    from torchrl.modules import ProbabilisticActor, TanhNormal

    module = TensorDictModule(net, in_keys=[(GROUP, "observation")],
                              out_keys=[(GROUP, "loc"), (GROUP, "scale")])
    return ProbabilisticActor(module=module, in_keys=[(GROUP, "loc"), (GROUP, "scale")],
                              out_keys=[(GROUP, "action")], distribution_class=TanhNormal,
                              distribution_kwargs={"low": spec_low, "high": spec_high}, return_log_prob=True)


def build(algo: str, options: dict[str, Any], cfg: TorchRLConfig, seed: int = 0):
    """The env, the shared actor and the critic of ``algo`` ("mappo" or "ippo"), and the
    metadata that rebuilds the networks."""
    if algo not in ALGOS:
        raise ValueError(f"algo = {algo!r}; allowed {list(ALGOS)}")
    import torch
    from tensordict.nn import TensorDictModule

    torch.manual_seed(seed)
    env, task = make_torchrl_env(options, seed, cfg.n_worlds)
    n_agents, obs_dim = env.observation_spec[GROUP, "observation"].shape[-2:]
    act_dim = env.full_action_spec[GROUP, "action"].shape[-1]
    state_rows, state_dim = env.observation_spec["state"].shape[-2:]
    box = env.full_action_spec[GROUP, "action"].space
    world = (0,) * len(env.batch_size)  # one world's bounds: the distribution broadcasts them
    actor = _policy_module(_actor_net(obs_dim, act_dim, n_agents, cfg.hidden, cfg.init_scale), box.low[world],
                           box.high[world])
    net, in_keys = _critic_net(algo, obs_dim, state_rows, state_dim, n_agents, cfg.hidden)
    critic = TensorDictModule(net, in_keys=in_keys, out_keys=[(GROUP, "state_value")])
    meta = {"backend": "torchrl", "algo": algo, "env_options": dict(options), "n_agents": int(n_agents),
            "obs_dim": int(obs_dim), "act_dim": int(act_dim), "state_rows": int(state_rows),
            "state_dim": int(state_dim), "hidden": cfg.hidden,
            "critic_inputs": ["state" if k == "state" else "/".join(k) for k in in_keys],
            "action_level": task.action_level, "layout": layout_of(task)}
    return env, actor, critic, meta


# ------------------------------------------------------------------ checkpoints


def _save_checkpoint(path: Path, actor, critic, optim, done: int, meta: dict[str, Any]) -> Path:
    """Write a checkpoint (weights, Adam's state, robot-steps, metadata as JSON) atomically."""
    import torch

    buf = io.BytesIO()
    torch.save({"format": FORMAT, "robot_steps": int(done), "meta": strict_json.dumps(meta),
                "actor": actor.state_dict(), "critic": critic.state_dict(), "optim": optim.state_dict()}, buf)
    atomic_write_bytes(Path(path), buf.getvalue())
    return Path(path)


def read_checkpoint(path: str | Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(state, meta)`` of a checkpoint written by this module, read with
    ``torch.load(weights_only=True)`` (plain tensors and Python values only: nothing is
    unpickled as code). A truncated, foreign or inconsistent file is a one-line
    ``ValueError`` naming it."""
    import torch

    path = Path(path)
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: no such checkpoint") from None
    except Exception as exc:  # noqa: BLE001  (truncated, random bytes, a pickle of code: one line)
        raise ValueError(f"{path}: not a readable TorchRL checkpoint (truncated, or not written by train.py: "
                         f"{_one_line(exc)})") from None
    if not isinstance(state, dict) or state.get("format") != FORMAT:
        raise ValueError(f"{path}: not a TorchRL checkpoint of train.py (no format {FORMAT!r})")
    steps = state.get("robot_steps")
    if isinstance(steps, bool) or not isinstance(steps, int) or not 0 <= steps < MAX_TIMESTEPS:
        raise ValueError(f"{path}: corrupt checkpoint: robot_steps = {steps!r} is not an integer in "
                         "[0, 2**53)")
    try:
        meta = json.loads(state.get("meta"))
    except (TypeError, ValueError):
        meta = None
    checks = {"algo": lambda v: v in ALGOS, "action_level": lambda v: v in ("torque", "velocity"),
              "env_options": lambda v: isinstance(v, dict), "hyperparameters": lambda v: isinstance(v, dict),
              "layout": lambda v: isinstance(v, dict)}
    checks.update({k: lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 1
                   for k in ("n_agents", "obs_dim", "act_dim", "state_rows", "state_dim", "hidden")})
    bad = "meta is not a JSON object" if not isinstance(meta, dict) else next(
        (f"{k} = {meta.get(k)!r}" for k, ok in checks.items() if not ok(meta.get(k))), None)
    if bad is None:
        bad = next((f"no {k}" for k in ("actor", "critic", "optim") if not isinstance(state.get(k), dict)),
                   None)
    if bad is not None:
        raise ValueError(f"{path}: corrupt checkpoint: {bad}")
    return state, meta


def resolve_checkpoint(path: str | Path) -> Path:
    """The checkpoint a path names: the ``.pt`` itself, or of a run directory's ``model.pt``,
    ``interrupted.pt`` and ``checkpoints/model_<N>_steps.pt`` the readable one trained
    furthest (an unreadable one is passed over with a warning naming it and why)."""
    p = Path(path)
    if p.is_dir():
        return newest_readable(p, (FINAL, INTERRUPTED), ".pt", lambda f: read_checkpoint(f)[0]["robot_steps"],
                               "checkpoints")
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no such checkpoint")
    return p


def is_torchrl_run(path: str | Path) -> bool:
    """Whether ``path`` is a checkpoint (``.pt``) or a run directory of :func:`train`."""
    p = Path(path)
    if p.is_file():
        return p.suffix == ".pt"
    base = p.parent if p.name == "checkpoints" else p
    return (base / FINAL).is_file() or (base / INTERRUPTED).is_file() or any(
        base.glob("checkpoints/model_*_steps.pt"))


# ------------------------------------------------------------------ training


@dataclass
class RunPlan:
    """Everything a run is resolved to before it starts: a new run, or one resumed."""

    algo: str
    options: dict[str, Any]
    cfg: TorchRLConfig
    total: int  # robot-steps of the whole run
    out: Path
    seed: int
    checkpoint_every: int = 500_000
    commands: list[str] = dataclasses.field(default_factory=list)
    config_file: str | None = None
    state: dict[str, Any] | None = None  # the checkpoint resumed, or None
    resumed_from: Path | None = None
    previous: dict[str, Any] = dataclasses.field(default_factory=dict)  # its metadata

    @property
    def done(self) -> int:
        return 0 if self.state is None else int(self.state["robot_steps"])


def train(algo: str, options: dict[str, Any], timesteps: int, out: Path, *, seed: int = 0,
          cfg: TorchRLConfig | None = None, torch_threads: int = 1, log_every_s: float = 30.0,
          checkpoint_every: int = 500_000) -> dict:
    """Train ``algo`` for about ``timesteps`` robot-steps (env steps x possible agents) and
    write ``out`` (see the module docstring). Returns the run's summary."""
    if isinstance(timesteps, bool) or not isinstance(timesteps, int) or timesteps < 1:
        raise ValueError(f"timesteps = {timesteps!r}: must be a whole number >= 1")
    plan = RunPlan(algo=algo, options=dict(options), cfg=cfg or TorchRLConfig(), total=timesteps,
                   out=Path(out), seed=seed, checkpoint_every=checkpoint_every)
    return run(plan, torch_threads=torch_threads, log_every_s=log_every_s)


def resume(path: str | Path, timesteps: int | None = None, out: Path | None = None, *,
           torch_threads: int = 1, log_every_s: float = 30.0, checkpoint_every: int = 500_000) -> dict:
    """Continue the run of a checkpoint or run directory (its newest readable checkpoint) to
    ``timesteps`` robot-steps in all (default: its planned total), into ``out`` (default: its
    run directory)."""
    plan = plan_resume(Path(path), timesteps, out, checkpoint_every, set())
    return run(plan, torch_threads=torch_threads, log_every_s=log_every_s)


def plan_resume(path: Path, timesteps: float | None, out: Path | None, checkpoint_every: int, given: set[str],
                seed: int | None = None, command: str | None = None) -> RunPlan:
    """The :class:`RunPlan` that continues ``path``'s newest readable checkpoint; ``given``
    the flags set on the command line (those the checkpoint fixes are refused)."""
    from baselines.runs import RESUME_FIXED, resume_total, run_dir_of

    file = resolve_checkpoint(path)
    state, meta = read_checkpoint(file)
    done = state["robot_steps"]
    total = resume_total(file, given, done, timesteps, meta.get("timesteps", done),
                         tuple(f for f in RESUME_FIXED if f != "backend"))
    cfg = TorchRLConfig.from_section(meta["hyperparameters"], str(file))
    commands = list(meta.get("commands", []))
    return RunPlan(algo=meta["algo"], options=meta["env_options"], cfg=cfg, total=total,
                   out=Path(out) if out is not None else run_dir_of(file),
                   seed=int(meta.get("seed", 0)) if seed is None else seed, checkpoint_every=checkpoint_every,
                   commands=commands + ([command] if command else []), config_file=meta.get("config_file"),
                   state=state, resumed_from=file, previous=meta)


def make_loss(actor, critic, cfg: TorchRLConfig):
    """PPO's clipped loss with GAE on the group's keys; the robots that do not act at a step
    (``(robot, "acting")`` false: absent, or failed) are in none of its terms."""
    from torchrl.objectives import ClipPPOLoss, ValueEstimators

    loss = ClipPPOLoss(actor_network=actor, critic_network=critic, clip_epsilon=cfg.clip,
                       entropy_coeff=cfg.entropy, normalize_advantage=cfg.normalize_advantage)
    loss.set_keys(reward=(GROUP, "reward"), action=(GROUP, "action"), value=(GROUP, "state_value"),
                  done=(GROUP, "done"), terminated=(GROUP, "terminated"),
                  sample_log_prob=(GROUP, "action_log_prob"))
    loss.loss_mask_key = (GROUP, "acting")
    loss.make_value_estimator(ValueEstimators.GAE, gamma=cfg.gamma, lmbda=cfg.lmbda)
    loss.reward_scale = float(cfg.reward_scale)  # read by advantages()
    return loss


def advantages(loss, data) -> None:
    """GAE's advantages and value targets of a collected batch ``(T,)``, in place, after
    marking which robots act (``(robot, "acting")``: the env's ``active`` info before the
    step, the loss's mask) and terminating a robot in the step in which it failed (active
    before, not after), so that no value is bootstrapped past its failure."""
    import torch

    active = data[GROUP, "info", "active"] > 0.5
    failed = active & ~(data["next", GROUP, "info", "active"] > 0.5)
    data[GROUP, "acting"] = active.unsqueeze(-1)
    for key in ("terminated", "done"):
        data["next", GROUP, key] = data["next", GROUP, key] | failed.unsqueeze(-1)
    scale = getattr(loss, "reward_scale", 1.0)
    reward = data["next", GROUP, "reward"]
    if scale != 1.0:  # what GAE and the critic's targets see; the batch keeps the env's rewards
        data["next", GROUP, "reward"] = reward * scale
    try:
        with torch.no_grad():
            loss.value_estimator(data, params=loss.critic_network_params,
                                 target_params=loss.target_critic_network_params)
    finally:
        data["next", GROUP, "reward"] = reward


def run(plan: RunPlan, *, torch_threads: int = 1, log_every_s: float = 30.0) -> dict:
    """Train (or continue) ``plan``; checkpoints, progress rows, config.json and the curve.
    Returns the summary written to ``config.json``."""
    import torch
    from tensordict.nn import set_composite_lp_aggregate
    from torchrl.collectors import Collector
    from torchrl.data import LazyTensorStorage, SamplerWithoutReplacement, TensorDictReplayBuffer

    from baselines._cli import StopRequest
    from baselines.checkpoints import read_progress
    from baselines.runs import headline_metric, plot_learning_curve, reference_scores

    cfg, done = plan.cfg, plan.done
    torch.set_num_threads(torch_threads)
    set_composite_lp_aggregate(False).set()
    # a resumed run samples new swarms: its env and its sampling are seeded past the first run's
    env, actor, critic, meta = build(plan.algo, plan.options, cfg, plan.seed + done)
    n = meta["n_agents"]
    loss = make_loss(actor, critic, cfg)
    optim = torch.optim.Adam(loss.parameters(), cfg.lr)
    if plan.state is not None:
        src = plan.resumed_from
        try:
            actor.load_state_dict(plan.state["actor"])
            critic.load_state_dict(plan.state["critic"])
            optim.load_state_dict(plan.state["optim"])
        except (RuntimeError, KeyError, ValueError, TypeError) as exc:
            raise ValueError(f"{src}: the weights do not fit the networks its metadata describes "
                             f"({str(exc).splitlines()[0]})") from None
        sys.stderr.write(f"[train] resuming {src} at {done:,} of {plan.total:,} robot-steps\n")
    frames = max(1, math.ceil((plan.total - done) / n))
    batches = math.ceil(frames / cfg.frames_per_batch)
    end = done + batches * cfg.frames_per_batch * n
    if end != plan.total:
        sys.stderr.write(f"[train] --timesteps {plan.total:,}: TorchRL collects whole batches of "
                         f"frames_per_batch {cfg.frames_per_batch:,} env steps x {n} robots, so the run "
                         f"trains to {end:,} robot-steps\n")
    collector = Collector(env, actor, frames_per_batch=cfg.frames_per_batch,
                          total_frames=batches * cfg.frames_per_batch, device="cpu",
                          auto_register_policy_transforms=False)
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(cfg.frames_per_batch),
                                    sampler=SamplerWithoutReplacement(), batch_size=cfg.minibatch)
    out = plan.out
    out.mkdir(parents=True, exist_ok=True)
    resolved: dict[str, Any] = {
        **meta, "hyperparameters": dataclasses.asdict(cfg), "seed": plan.seed, "timesteps": plan.total,
        "config_file": plan.config_file, "commands": plan.commands,
        "command": plan.commands[-1] if plan.commands else None,
        "resumed_from": None if plan.resumed_from is None else str(plan.resumed_from)}
    previous_wall = float(plan.previous.get("wall_seconds", 0.0))
    rows: list[dict[str, Any]] = []
    if plan.resumed_from is not None:
        from baselines.runs import run_dir_of

        rows = read_progress(out / "progress.json", done)
        if rows is None and run_dir_of(plan.resumed_from) != out:
            rows = read_progress(run_dir_of(plan.resumed_from) / "progress.json", done)
        rows = rows or []
    from baselines.torchrl_batched import EpisodeReturns

    returns = EpisodeReturns(n)  # per world
    every = int(plan.checkpoint_every)
    next_ckpt = (done // every + 1) * every
    stop = StopRequest("batch")
    t0 = last_log = time.time()

    def summary(interrupted: bool) -> dict[str, Any]:
        return {**resolved, "timesteps_done": done, "interrupted": interrupted,
                "wall_seconds": previous_wall + time.time() - t0}

    sys.stderr.write(f"[train] TorchRL {plan.algo.upper()}, {n} robots, batches of {cfg.frames_per_batch:,} "
                     f"env steps, to {end:,} robot-steps, out {out}\n")
    try:
        with stop:
            for data in collector:
                advantages(loss, data)
                buffer.extend(data.reshape(-1))
                for _ in range(cfg.epochs):
                    for _ in range(cfg.frames_per_batch // cfg.minibatch):
                        parts = loss(buffer.sample())
                        total = parts["loss_objective"] + parts["loss_critic"] + parts["loss_entropy"]
                        total.backward()
                        torch.nn.utils.clip_grad_norm_(loss.parameters(), cfg.max_grad_norm)
                        optim.step()
                        optim.zero_grad()
                collector.update_policy_weights_()
                done += data.numel() * n
                acting = data[GROUP, "acting"]
                reward = float(data["next", GROUP, "reward"][acting].mean()) if acting.any() else 0.0
                episodes = returns.add(data)
                wall = previous_wall + time.time() - t0
                if episodes:
                    rows.append({"timesteps": float(done), "wall_s": wall,
                                 "episode_return": float(np.mean(episodes)), "episodes": float(len(episodes)),
                                 "reward_per_robot_step": reward})
                    atomic_write_text(out / "progress.json", strict_json.dumps(rows, indent=1))
                if next_ckpt <= done < end:
                    _save_checkpoint(out / "checkpoints" / f"model_{done}_steps.pt", actor, critic, optim,
                                     done, summary(False))
                    next_ckpt = (done // every + 1) * every
                if time.time() - last_log >= log_every_s or done >= end:
                    last_log = time.time()
                    rate = (done - plan.done) / max(time.time() - t0, 1e-9)
                    sys.stderr.write(f"[train] {done:>11,d}/{end:,d} robot-steps, {rate:,.0f}/s, ETA "
                                     f"{(end - done) / max(rate, 1e-9):.0f} s, reward per robot-step "
                                     f"{reward:.4f}\n")
                if stop.signum is not None:
                    break
    except KeyboardInterrupt:  # a second signal, or one that reached Python another way
        stop.signum = stop.signum or signal.SIGINT
        sys.stderr.write("\n[train] interrupted: saving a checkpoint\n")
    finally:
        collector.shutdown()
    interrupted = stop.signum is not None
    result = summary(interrupted)
    final = _save_checkpoint(out / (INTERRUPTED if interrupted else FINAL), actor, critic, optim, done,
                             result)
    atomic_write_text(out / "config.json", strict_json.dumps(result, indent=2))
    atomic_write_text(out / "progress.json", strict_json.dumps(rows, indent=1))
    if not interrupted:
        try:
            ref = reference_scores(plan.options, [10_000, 10_001])
            result["reference_scores"] = ref
            atomic_write_text(out / "config.json", strict_json.dumps(result, indent=2))
            if rows:
                plot_learning_curve(rows, out / "learning_curve.png", ref, headline_metric(plan.options))
        except ImportError as exc:  # matplotlib missing: the checkpoint is saved anyway
            sys.stderr.write(f"no learning-curve figure: {exc}\n")
    result["path"] = str(final)
    result["signum"] = stop.signum
    return result


# ------------------------------------------------------------------ evaluation


class TorchRLPolicy(LearnedPolicy):
    """A trained TorchRL actor as a deterministic policy: ``act(obs)`` maps observations
    ``(..., obs_dim)`` (any leading shape) to the mean action, ``tanh(loc)`` within
    ``[-1, 1]``, as numpy float32."""

    def __init__(self, net, meta: dict, name: str = "torchrl"):
        self.net, self.meta, self.name = net, meta, name
        self.action_level = meta.get("action_level")

    def act(self, obs: np.ndarray) -> np.ndarray:
        import torch

        obs = np.asarray(obs, np.float32)
        lead, d = obs.shape[:-1], obs.shape[-1]
        if d != self.meta["obs_dim"]:
            raise ValueError(f"{self.name}: observations of {d} entries, the policy takes "
                             f"{self.meta['obs_dim']}")
        # the shared network acts on each robot alike (no centralisation): any number of
        # robots, padded to whole rows of the n_agents it was built with
        n = self.meta["n_agents"]
        flat = obs.reshape(-1, d)
        rows = -(-len(flat) // n) * n
        x = np.zeros((rows, d), np.float32)
        x[: len(flat)] = flat
        with torch.no_grad():
            loc, _ = self.net(torch.from_numpy(x).reshape(-1, n, d))
        return np.tanh(loc.reshape(rows, -1)[: len(flat)].numpy()).reshape(*lead, -1).astype(np.float32)


def load_torchrl_policy(path: str | Path, task: Any = None) -> TorchRLPolicy:
    """Load a checkpoint (a ``.pt``, or a run directory's newest readable one) as a
    :class:`TorchRLPolicy`, checked against ``task`` if given (action level, observation
    layout); read with ``weights_only=True``."""
    file = resolve_checkpoint(path)
    state, meta = read_checkpoint(file)
    net = _actor_net(meta["obs_dim"], meta["act_dim"], meta["n_agents"], meta["hidden"])
    prefix = "module.0.module."  # ProbabilisticActor -> TensorDictModule -> the network
    try:
        net.load_state_dict({k[len(prefix):]: v for k, v in state["actor"].items() if k.startswith(prefix)})
    except (RuntimeError, KeyError, TypeError) as exc:
        raise ValueError(f"{file}: the weights do not fit the network its metadata describes "
                         f"({str(exc).splitlines()[0]})") from None
    net.eval()
    if task is not None:
        check_compatible(meta, task, str(file))
    from baselines.runs import run_dir_of

    name = run_dir_of(file).name if file.name in (FINAL, INTERRUPTED) else file.stem
    return TorchRLPolicy(net, meta, name=name)


# ------------------------------------------------------------------ train.py --backend torchrl

#: robot-steps of ``train.py --backend torchrl`` when neither --timesteps nor a config says
DEFAULT_TIMESTEPS = 200_000


def main(args: Any, given: set[str], argv: list[str] | None = None) -> int:
    """``train.py --backend torchrl``: :func:`train_from_args`, its refusals one line. Returns
    0, 2 after a one-line error, or 128 + the signal (130, 143) after SIGINT or SIGTERM."""
    from baselines._cli import report_errors

    return report_errors("train.py", lambda: train_from_args(args, given, argv), (ValueError,))


def train_from_args(args: Any, given: set[str], argv: list[str] | None = None, prefix: str = "") -> int:
    """The backend's ``train`` (:mod:`baselines.backends`): a new run (the env options from the
    config's ``env`` section and the flags, as the other backends read them; the
    hyperparameters from ``--config``, default ``baselines/configs/torchrl_<algo>.yaml``), or
    ``--resume``; everything that can be refused (``UsageError``, ``ValueError``) is, before
    the output directory exists. ``prefix`` goes unused (``--seeds`` is not this backend's)."""
    p = _plan(args, given, argv)
    result = run(p, torch_threads=args.torch_threads or 1)
    print(f"saved {result['path']} after {result['timesteps_done']} robot-steps in "
          f"{result['wall_seconds']:.0f} s")
    return 128 + int(result["signum"]) if result["signum"] is not None else 0


def _plan(args: Any, given: set[str], argv: list[str] | None) -> RunPlan:
    """The :class:`RunPlan` of train.py's command line."""
    from baselines._cli import UsageError
    from baselines.runs import _shown, default_config, env_options_from_args, load_config

    if args.algo not in ALGOS:
        raise UsageError(f"--algo {args.algo}: --backend torchrl trains {' or '.join(ALGOS)}")
    command = " ".join(["python train.py"] + (argv if argv is not None else sys.argv[1:]))
    if args.resume is not None:
        if "n_worlds" in given:
            raise UsageError(f"--resume {args.resume}: --n-worlds cannot change in a resumed run (the run's "
                             "config fixes it)")
        if "algo" in given:
            file = resolve_checkpoint(args.resume)
            algo = read_checkpoint(file)[1]["algo"]
            if algo != args.algo:
                raise UsageError(f"--resume {file}: the checkpoint was trained with --algo {algo}, "
                                 f"not {args.algo}")
        return plan_resume(args.resume, args.timesteps, args.out, args.checkpoint_every, given,
                           seed=args.seed if "seed" in given else None, command=command)
    name = f"torchrl_{args.algo}"
    file = Path(args.config) if args.config is not None else \
        default_config(name, args.action_level, args.scenario)
    section = load_config(name, args.action_level, file)
    if "n_worlds" in given:  # the worlds stepped together, instead of the config's
        section = {**section, "n_worlds": args.n_worlds}
    try:
        cfg = TorchRLConfig.from_section(section, f"--config {file}")
    except ValueError as exc:
        if "n_worlds" in given and "n_worlds =" in str(exc):
            fpb = section.get("frames_per_batch")
            raise UsageError(f"--n-worlds {args.n_worlds}: must be a whole number >= 1 that divides "
                             f"frames_per_batch = {fpb} (--config {file})") from None
        raise
    options = env_options_from_args(args, section.get("env") or {})
    if options.pop("black_death", True) is not True:  # the backend's env always has it
        raise UsageError(f"--config {file}: env.black_death must be true (or left out) with --backend "
                         "torchrl: every robot that can be drawn is an agent, the idle ones masked")
    try:
        import swarm_env

        swarm_env.parallel_env(**options)  # a bad option is refused before anything is written
    except TypeError as exc:
        raise UsageError(f"--config {file}: {exc}") from None
    total = section.get("n_timesteps", DEFAULT_TIMESTEPS) if args.timesteps is None else args.timesteps
    if not (isinstance(total, (int, float)) and math.isfinite(total) and 1 <= total < MAX_TIMESTEPS):
        raise UsageError(f"--timesteps {total!r}: allowed [1, 2**53) robot-steps")
    out = Path(args.out if args.out is not None else f"results/torchrl_{args.algo}")
    return RunPlan(algo=args.algo, options=options, cfg=cfg, total=int(total), out=out, seed=args.seed,
                   checkpoint_every=args.checkpoint_every, commands=[command], config_file=_shown(file))
