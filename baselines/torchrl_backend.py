"""MAPPO and IPPO on TorchRL: one policy shared by every robot, a critic per algorithm.

``python train.py --backend torchrl --algo mappo|ippo --out DIR`` (or :func:`train`):

* the env is :func:`swarm_env.parallel_env` behind TorchRL's ``PettingZooWrapper`` (one
  group, ``"robot"``; ``return_state=True`` puts the env's ``state()``, the ``state_space``
  of every robot's global rows ``(N, 14)``, at the root of each step);
* the actor is a ``MultiAgentMLP`` with ``share_params=True`` (one network for all robots)
  on each robot's own observation, a tanh-squashed Gaussian within the action box
  ``[-1, 1]²``;
* the critic is MAPPO's centralised one on the global state (the flattened ``state``, one
  value per robot) or IPPO's local one on the robot's own observation (shared too);
* PPO's clipped loss with GAE (``ClipPPOLoss``), rollouts from a ``Collector``.

What is written into ``DIR``: ``model.pt`` (the actor's and critic's weights only, loaded
with ``weights_only=True``: nothing in it is unpickled as code), ``meta.json`` (the
algorithm, env options and network sizes that rebuild the networks), ``progress.json``
(robot-steps, wall time, the mean episode reward per robot of each batch). The actor
loads as a deterministic policy (:class:`TorchRLPolicy`, the mean action) for
``baselines.evaluation`` beside SB3 and RLlib policies.

Torch runs on the threads given (``torch_threads``, default 1: the batches are small).
"""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from baselines.policies import LearnedPolicy, check_compatible, layout_of
from swarm_env import strict_json

__all__ = ["ALGOS", "TorchRLConfig", "build", "train", "TorchRLPolicy", "load_torchrl_policy",
           "is_torchrl_run"]

ALGOS = ("mappo", "ippo")
GROUP = "robot"


@dataclass(frozen=True)
class TorchRLConfig:
    """PPO's hyperparameters for :func:`train` (the TorchRL multi-agent tutorial's, scaled
    to a swarm of 21): ``frames_per_batch`` env steps per update (each holds every robot),
    ``epochs`` passes over it in ``minibatch`` env steps, discount ``gamma`` and GAE's
    ``lmbda``, ``clip`` ε, ``entropy`` coefficient, ``lr`` Adam's step, ``hidden`` the width
    of both networks' two layers, ``max_grad_norm`` the gradient clip."""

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

    def __post_init__(self):
        for name in ("frames_per_batch", "epochs", "minibatch", "hidden"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} = {v!r}: must be a whole number >= 1")
        if self.minibatch > self.frames_per_batch:
            raise ValueError(f"minibatch = {self.minibatch} > frames_per_batch = {self.frames_per_batch}")
        for name, lo, hi in (("gamma", 0.0, 1.0), ("lmbda", 0.0, 1.0), ("clip", 0.0, 1.0)):
            v = getattr(self, name)
            if not (lo < v <= hi):
                raise ValueError(f"{name} = {v!r}: allowed ({lo}, {hi}]")
        for name in ("entropy", "lr", "max_grad_norm"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0) or (name == "lr" and v == 0):
                raise ValueError(f"{name} = {v!r}: must be finite and {'> 0' if name == 'lr' else '>= 0'}")


def _actor_net(obs_dim: int, act_dim: int, n_agents: int, hidden: int):
    import torch
    from tensordict.nn import NormalParamExtractor
    from torchrl.modules import MultiAgentMLP

    return torch.nn.Sequential(
        MultiAgentMLP(n_agent_inputs=obs_dim, n_agent_outputs=2 * act_dim, n_agents=n_agents,
                      centralised=False, share_params=True, depth=2, num_cells=hidden,
                      activation_class=torch.nn.Tanh),
        NormalParamExtractor())


def _state_critic(state_dim: int, n_agents: int, hidden: int):
    """MAPPO's critic: the flattened global state ``(..., N, S)`` to one value per robot
    ``(..., N, 1)``."""
    import torch

    class _StateCritic(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.n = n_agents
            self.net = torch.nn.Sequential(
                torch.nn.Linear(n_agents * state_dim, hidden), torch.nn.Tanh(),
                torch.nn.Linear(hidden, hidden), torch.nn.Tanh(), torch.nn.Linear(hidden, n_agents))

        def forward(self, state):
            return self.net(state.flatten(-2)).unsqueeze(-1)

    return _StateCritic()


def _critic_net(algo: str, obs_dim: int, state_dim: int, n_agents: int, hidden: int):
    import torch
    from torchrl.modules import MultiAgentMLP

    if algo == "mappo":
        return _state_critic(state_dim, n_agents, hidden), ["state"]
    return (MultiAgentMLP(n_agent_inputs=obs_dim, n_agent_outputs=1, n_agents=n_agents, centralised=False,
                          share_params=True, depth=2, num_cells=hidden, activation_class=torch.nn.Tanh),
            [(GROUP, "observation")])


def make_torchrl_env(options: dict[str, Any], seed: int):
    """The swarm env as a TorchRL env (``PettingZooWrapper``, the global state returned) and
    the task behind it."""
    from torchrl.envs.libs.pettingzoo import PettingZooWrapper

    import swarm_env

    raw = swarm_env.parallel_env(**dict(options))
    return PettingZooWrapper(env=raw, return_state=True, categorical_actions=False, seed=seed), raw.task


def _policy_module(net, spec_low, spec_high):
    from tensordict.nn import TensorDictModule
    from torchrl.modules import ProbabilisticActor, TanhNormal

    module = TensorDictModule(net, in_keys=[(GROUP, "observation")],
                              out_keys=[(GROUP, "loc"), (GROUP, "scale")])
    return ProbabilisticActor(module=module, in_keys=[(GROUP, "loc"), (GROUP, "scale")],
                              out_keys=[(GROUP, "action")], distribution_class=TanhNormal,
                              distribution_kwargs={"low": spec_low, "high": spec_high}, return_log_prob=True)


def build(algo: str, options: dict[str, Any], cfg: TorchRLConfig, seed: int = 0):
    """The env, the shared actor and the critic of ``algo`` ("mappo" or "ippo")."""
    if algo not in ALGOS:
        raise ValueError(f"algo = {algo!r}; allowed {list(ALGOS)}")
    import torch
    from tensordict.nn import TensorDictModule

    torch.manual_seed(seed)
    env, task = make_torchrl_env(options, seed)
    n_agents, obs_dim = env.observation_spec[GROUP, "observation"].shape
    act_dim = env.full_action_spec[GROUP, "action"].shape[-1]
    state_dim = env.observation_spec["state"].shape[-1]
    spec = env.full_action_spec[GROUP, "action"]
    actor = _policy_module(_actor_net(obs_dim, act_dim, n_agents, cfg.hidden), spec.space.low,
                           spec.space.high)
    net, in_keys = _critic_net(algo, obs_dim, state_dim, n_agents, cfg.hidden)
    critic = TensorDictModule(net, in_keys=in_keys, out_keys=[(GROUP, "state_value")])
    meta = {"backend": "torchrl", "algo": algo, "env_options": dict(options), "n_agents": int(n_agents),
            "obs_dim": int(obs_dim), "act_dim": int(act_dim), "state_dim": int(state_dim),
            "hidden": cfg.hidden,
            "critic_inputs": ["state" if k == "state" else "/".join(k) for k in in_keys],
            "action_level": task.action_level, "layout": layout_of(task)}
    return env, actor, critic, meta


def train(algo: str, options: dict[str, Any], total_frames: int, out: Path, *, seed: int = 0,
          cfg: TorchRLConfig | None = None, torch_threads: int = 1, log_every_s: float = 30.0) -> dict:
    """Train ``algo`` for about ``total_frames`` env steps (each steps every robot) and write
    ``out`` (see the module docstring). Returns the last progress row."""
    import torch
    from tensordict.nn import set_composite_lp_aggregate
    from torchrl.collectors import Collector
    from torchrl.data import LazyTensorStorage, SamplerWithoutReplacement, TensorDictReplayBuffer
    from torchrl.objectives import ClipPPOLoss, ValueEstimators

    cfg = cfg or TorchRLConfig()
    if isinstance(total_frames, bool) or not isinstance(total_frames, int) or total_frames < 1:
        raise ValueError(f"total_frames = {total_frames!r}: must be a whole number >= 1")
    torch.set_num_threads(torch_threads)
    set_composite_lp_aggregate(False).set()
    env, actor, critic, meta = build(algo, options, cfg, seed)
    batches = max(1, math.ceil(total_frames / cfg.frames_per_batch))
    if batches * cfg.frames_per_batch != total_frames:
        sys.stderr.write(f"torchrl: {total_frames:,} env steps rounded up to {batches} batches of "
                         f"{cfg.frames_per_batch:,} ({batches * cfg.frames_per_batch:,})\n")
    collector = Collector(env, actor, frames_per_batch=cfg.frames_per_batch,
                          total_frames=batches * cfg.frames_per_batch, device="cpu",
                          auto_register_policy_transforms=False)
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(cfg.frames_per_batch),
                                    sampler=SamplerWithoutReplacement(), batch_size=cfg.minibatch)
    loss = ClipPPOLoss(actor_network=actor, critic_network=critic, clip_epsilon=cfg.clip,
                       entropy_coeff=cfg.entropy, normalize_advantage=False)
    loss.set_keys(reward=(GROUP, "reward"), action=(GROUP, "action"), value=(GROUP, "state_value"),
                  done=(GROUP, "done"), terminated=(GROUP, "terminated"),
                  sample_log_prob=(GROUP, "action_log_prob"))
    loss.make_value_estimator(ValueEstimators.GAE, gamma=cfg.gamma, lmbda=cfg.lmbda)
    optim = torch.optim.Adam(loss.parameters(), cfg.lr)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict] = []
    n = meta["n_agents"]
    t0 = last_log = time.perf_counter()
    frames = 0
    for data in collector:
        with torch.no_grad():
            loss.value_estimator(data, params=loss.critic_network_params,
                                 target_params=loss.target_critic_network_params)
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
        frames += data.numel()
        wall = time.perf_counter() - t0
        reward = float(data["next", GROUP, "reward"].mean())
        rows.append({"robot_steps": frames * n, "wall_s": wall, "reward_per_robot_step": reward})
        if time.perf_counter() - last_log >= log_every_s or frames >= batches * cfg.frames_per_batch:
            last_log = time.perf_counter()
            rate = frames * n / max(wall, 1e-9)
            eta = (batches * cfg.frames_per_batch - frames) * n / max(rate, 1e-9)
            sys.stderr.write(f"[torchrl {algo}] {frames * n:,} robot-steps, {rate:,.0f}/s, ETA {eta:.0f} s, "
                             f"reward per robot-step {reward:.4f}\n")
    collector.shutdown()
    torch.save({"actor": actor.state_dict(), "critic": critic.state_dict()}, out / "model.pt")
    (out / "meta.json").write_text(strict_json.dumps({**meta, "robot_steps": frames * n, "seed": seed,
                                                      "config": cfg.__dict__}, indent=1))
    (out / "progress.json").write_text(strict_json.dumps(rows, indent=1))
    return rows[-1]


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


def is_torchrl_run(path: str | Path) -> bool:
    """Whether ``path`` is a run directory (or its ``model.pt``) of :func:`train`."""
    path = Path(path)
    d = path if path.is_dir() else path.parent
    try:
        return json.loads((d / "meta.json").read_text()).get("backend") == "torchrl"
    except (OSError, ValueError, AttributeError):
        return False


def load_torchrl_policy(path: str | Path, task: Any = None) -> TorchRLPolicy:
    """Load ``model.pt`` + ``meta.json`` of a run directory (or the file) as a
    :class:`TorchRLPolicy`, checked against ``task`` if given (action level, observation
    layout); the weights are read with ``weights_only=True``."""
    import torch

    path = Path(path)
    d = path if path.is_dir() else path.parent
    try:
        meta = json.loads((d / "meta.json").read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"{d}: no readable meta.json of a TorchRL run ({exc})") from None
    if meta.get("backend") != "torchrl":
        raise ValueError(f"{d}: meta.json is not a TorchRL run's")
    net = _actor_net(meta["obs_dim"], meta["act_dim"], meta["n_agents"], meta["hidden"])
    try:
        state = torch.load(d / "model.pt", weights_only=True)
    except Exception as exc:  # noqa: BLE001  (a truncated or foreign file: one line)
        raise ValueError(f"{d / 'model.pt'}: not a readable TorchRL model ({type(exc).__name__})") from None
    prefix = "module.0.module."  # ProbabilisticActor -> TensorDictModule -> the network
    try:
        net.load_state_dict({k[len(prefix):]: v for k, v in state["actor"].items() if k.startswith(prefix)})
    except (RuntimeError, KeyError, TypeError) as exc:
        raise ValueError(f"{d / 'model.pt'}: the weights do not fit the network meta.json describes "
                         f"({str(exc).splitlines()[0]})") from None
    net.eval()
    if task is not None:
        check_compatible(meta, task, str(d))
    return TorchRLPolicy(net, meta, name=d.name)


#: robot-steps of ``train.py --backend torchrl`` when neither --timesteps nor a config says
DEFAULT_TIMESTEPS = 200_000


def main(args: Any, given: set[str]) -> int:
    """``train.py --backend torchrl``: the env options from the flags (as the other
    backends read them), ``--timesteps`` robot-steps (env steps x robots), ``--seed``,
    ``--torch-threads`` (default 1), into ``--out``."""
    from baselines._cli import report_errors
    from baselines.training import env_options_from_args

    def run() -> int:
        if args.algo not in ALGOS:
            raise ValueError(f"--algo {args.algo}: --backend torchrl trains {' or '.join(ALGOS)}")
        for flag in ("resume", "config", "n_worlds"):
            if flag in given:
                raise ValueError(f"--{flag.replace('_', '-')} is not supported with --backend torchrl yet")
        options = env_options_from_args(args, {})
        import swarm_env

        n = swarm_env.parallel_env(**options).max_num_agents
        steps = int(args.timesteps if args.timesteps is not None else DEFAULT_TIMESTEPS)
        out = Path(args.out if args.out is not None else f"results/torchrl_{args.algo}")
        row = train(args.algo, options, max(1, math.ceil(steps / n)), out, seed=args.seed,
                    torch_threads=args.torch_threads or 1)
        print(f"saved {out / 'model.pt'} after {row['robot_steps']} robot-steps in {row['wall_s']:.0f} s")
        return 0

    return report_errors("train.py", run, (ValueError,))
