"""A native TorchRL env over the batched engine: ``E`` worlds of ``N`` robots in one call.

:class:`SwarmTorchRLEnv` is a TorchRL ``EnvBase`` over :class:`swarm_env.batched.BatchedSwarm`,
the state behind the PettingZoo ParallelEnv and the SB3 VecEnv: every step advances all
``E`` worlds in one compiled call and hands the arrays to torch without a per-agent dict,
where TorchRL's ``PettingZooWrapper`` over :func:`swarm_env.parallel_env` steps one world
and converts every agent's entries one by one. Its observations, rewards and episode ends
are the ParallelEnv's with ``black_death=True`` (the same engine computes them; only the
bookkeeping of masks and episode ends is repeated here, and
``tests/test_torchrl_batched.py`` checks it step for step against ``E`` ParallelEnvs).

Keys (the ``PettingZooWrapper`` path's, batch first; ``lead`` is ``(E,)``, or ``()`` with
``n_worlds=None``; ``n`` the possible agents: every robot but a scripted leader):

======================================  ============================  ===========================
key                                     shape, dtype                  what
======================================  ============================  ===========================
``("robot", "observation")``            ``lead + (n, D)`` float32     each robot's observation
``("robot", "mask")``                   ``lead + (n,)`` bool          the robot acts now
``("robot", "info", "active")``         ``lead + (n,)`` float32       the same as 1.0 / 0.0
                                                                      (the ParallelEnv's info)
``"state"``                             ``lead + (N, 14)`` float32    the global state, every
                                                                      robot's row (a leader's
                                                                      and absent ones' included;
                                                                      ``batched.STATE_COLUMNS``)
``("robot", "action")``                 ``lead + (n, 2)`` float32     in ``[-1, 1]²`` (the task's
                                                                      action level)
``("robot", "reward")``                 ``lead + (n, 1)`` float32     the step's reward (0 for a
                                                                      robot that does not act)
``("robot", "done" | "terminated" |     ``lead + (n, 1)`` bool        the world's episode end,
"truncated")``                                                        for every robot of it
``"done" | "terminated" | "truncated"`` ``lead + (1,)`` bool          the world's episode end
======================================  ============================  ===========================

Masks (black death): a robot absent from the draw (``n_robots = (lo, hi)``) or failed
(``failure_rate``) stays in the group, observes zeros, earns 0 and its action is ignored
(set to 0 before the engine sees it); ``mask`` is false from the step at which it failed
(that step's observation is still its real one) or for the whole episode it is absent. A
world's episode ends truncated at the time limit, or terminated when its last acting robot
fails; TorchRL then resets that world alone (``"_reset"``), the others carry on.

Seeding: with ``seed`` (or :meth:`set_seed`) world ``w`` is seeded with ``seed + w`` at its
next reset, so it equals ``swarm_env.parallel_env(black_death=True, **options)`` reset with
``seed + w`` (and later episodes, reset without a seed, draw on from the same generator).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from gymnasium.utils import seeding
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from swarm_env.batched import STATE_COLUMNS, BatchedSwarm
from swarm_env.config import make_task

__all__ = ["GROUP", "SwarmTorchRLEnv", "EpisodeReturns"]

GROUP = "robot"


class SwarmTorchRLEnv(EnvBase):
    """``E`` swarm worlds as one TorchRL env of batch size ``[E]`` (the module docstring).

    Args:
        n_worlds: worlds ``E`` stepped together; ``None``: one world without a batch
            dimension (batch size ``[]``, the shapes of the ``PettingZooWrapper`` path).
        seed: world ``w`` is seeded with ``seed + w`` at the first reset (``None``: fresh
            entropy).
        task: a ready :class:`~swarm_env.config.TaskParams`; or the ParallelEnv's keyword
            ``options`` (:func:`swarm_env.parallel_env`; ``black_death`` is always on).
        device: where the tensors live (the engine runs on the CPU).
    """

    batch_locked = True

    def __init__(self, n_worlds: int | None = 1, seed: int | None = None, task: Any = None,
                 device: str | torch.device = "cpu", **options: Any):
        if options.pop("black_death", True) is not True:
            raise ValueError("SwarmTorchRLEnv: black_death is always on (every robot that can be drawn is an "
                             "agent, the idle ones masked)")
        if task is not None and options:
            raise TypeError("SwarmTorchRLEnv: pass either task or options, not both")
        if n_worlds is not None and (isinstance(n_worlds, bool) or not isinstance(n_worlds, int)
                                     or n_worlds < 1):
            raise ValueError(f"n_worlds = {n_worlds!r}: must be a whole number >= 1, or None")
        self.task = task if task is not None else make_task(**options)
        self.batched = n_worlds is not None
        E = int(n_worlds) if self.batched else 1
        lead = (E,) if self.batched else ()
        super().__init__(device=device, batch_size=torch.Size(lead))
        self.world = BatchedSwarm(self.task, E)
        self.E, self.N = E, self.world.N
        self.layout = self.world.layout
        #: the first row that is an agent: 1 when robot 0 is the scripted leader
        self.first = 1 if self.task.scenario.has_leader else 0
        self.n_agents = self.N - self.first
        self.rngs = [seeding.np_random(None)[0] for _ in range(E)]
        self._seeds: list[int | None] = [None] * E
        #: ``(E, N)`` bool: the rows not acting now (a leader's row always)
        self._masked = np.ones((E, self.N), dtype=bool)
        self._make_specs(lead)
        if seed is not None:
            self.set_seed(seed)

    def _make_specs(self, lead: tuple[int, ...]) -> None:
        n, D, dev = self.n_agents, self.layout.size, self.device
        g = lead + (n,)
        low = torch.as_tensor(self.layout.low).expand(*g, D).clone()
        high = torch.as_tensor(self.layout.high).expand(*g, D).clone()

        def flags(shape):
            return {k: Categorical(2, shape=shape, dtype=torch.bool, device=dev)
                    for k in ("done", "terminated", "truncated")}

        self.observation_spec = Composite(
            {GROUP: Composite({
                "observation": Bounded(low, high, shape=g + (D,), dtype=torch.float32, device=dev),
                "mask": Categorical(2, shape=g, dtype=torch.bool, device=dev),
                "info": Composite({"active": Unbounded(shape=g, dtype=torch.float32, device=dev)}, shape=g)},
                shape=g),
             "state": Unbounded(shape=lead + (self.N, len(STATE_COLUMNS)), dtype=torch.float32, device=dev)},
            shape=lead)
        self.action_spec = Composite(
            {GROUP: Composite({"action": Bounded(-1.0, 1.0, shape=g + (2,), dtype=torch.float32, device=dev)},
                              shape=g)}, shape=lead)
        self.reward_spec = Composite(
            {GROUP: Composite({"reward": Unbounded(shape=g + (1,), dtype=torch.float32, device=dev)},
                              shape=g)}, shape=lead)
        self.done_spec = Composite({**flags(lead + (1,)), GROUP: Composite(flags(g + (1,)), shape=g)},
                                   shape=lead)

    # ------------------------------------------------------------------ seeding
    def _set_seed(self, seed: int | None) -> None:
        """World ``w`` gets ``seed + w`` at its next reset."""
        if seed is None:
            seed = int(np.random.SeedSequence().generate_state(1)[0])
        self._seeds = [int(seed) + w for w in range(self.E)]

    def _generator(self, w: int) -> np.random.Generator:
        if self._seeds[w] is not None:
            self.rngs[w] = seeding.np_random(self._seeds[w])[0]
            self._seeds[w] = None
        return self.rngs[w]

    # -------------------------------------------------------------- reset/step
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        worlds = None
        if tensordict is not None:
            flag = tensordict.get("_reset", None)
            if flag is None:
                flag = tensordict.get((GROUP, "_reset"), None)
            if flag is not None:
                worlds = np.flatnonzero(flag.reshape(self.E, -1).any(-1).cpu().numpy())
        if worlds is None or worlds.size == self.E or self.world.state is None:
            worlds = np.arange(self.E)
            self.world.reset([self._generator(w) for w in worlds])
        else:
            self.world.reset_worlds(worlds, [self._generator(w) for w in worlds])
        self._masked[worlds] = ~self.world.members()[worlds]
        zeros = np.zeros(self.E, dtype=bool)
        return self._output(self.world.out.obs, None, zeros, zeros)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        a = tensordict.get((GROUP, "action")).detach().cpu().numpy().reshape(self.E, self.n_agents, 2)
        full = np.zeros((self.E, self.N, 2))
        full[:, self.first:] = a
        full[self._masked] = 0.0  # ignored, as the ParallelEnv ignores a masked robot's
        res = self.world.step(full, info=False)
        stopped = res.stopped
        failed = stopped.any(axis=1)
        if failed.any():
            self._masked |= stopped
        # a world ends terminated when its last acting robot fails (the ParallelEnv's black death)
        ended = failed & self._masked[:, self.first:].all(axis=1)
        truncated = np.asarray(res.truncated, dtype=bool)
        return self._output(res.obs, res.reward, ended & ~truncated, truncated)

    def _output(self, obs: np.ndarray, reward: np.ndarray | None, terminated: np.ndarray,
                truncated: np.ndarray) -> TensorDictBase:
        """The step's (or reset's) tensordict from the engine's ``(E, N, ...)`` arrays."""
        E, n, dev = self.E, self.n_agents, self.device or torch.device("cpu")
        acting = torch.from_numpy(~self._masked[:, self.first:])
        group = {"observation": torch.from_numpy(np.ascontiguousarray(obs[:, self.first:])),
                 "mask": acting, "info": TensorDict({"active": acting.float()}, batch_size=(E, n))}
        term = torch.from_numpy(terminated).reshape(E, 1)
        trunc = torch.from_numpy(truncated).reshape(E, 1)
        done = term | trunc
        out = {"state": torch.from_numpy(self.world.global_state()), "done": done, "terminated": term,
               "truncated": trunc}
        if reward is not None:
            group["reward"] = torch.from_numpy(reward[:, self.first:].astype(np.float32)).unsqueeze(-1)
            for key, v in (("done", done), ("terminated", term), ("truncated", trunc)):
                group[key] = v.unsqueeze(1).expand(E, n, 1).clone()
        else:
            for key in ("done", "terminated", "truncated"):
                group[key] = torch.zeros(E, n, 1, dtype=torch.bool)
        out[GROUP] = TensorDict(group, batch_size=(E, n))
        td = TensorDict(out, batch_size=(E,)).to(dev)
        return td if self.batched else td[0]


class EpisodeReturns:
    """Episode returns per robot across batches, per world: the mean over the robots that
    were members at the episode's start (absent robots left out; failed ones count with
    what they earned), as the SB3 trainer's learning curve counts them.

    :meth:`add` takes a collected batch of shape ``(T,)`` (one world) or ``(E, T)``."""

    def __init__(self, n: int):
        self.n = n
        self.ret: np.ndarray | None = None  # (E, n)
        self.members: list[np.ndarray | None] = []

    def add(self, data) -> list[float]:
        T = data.shape[-1]
        reward = data["next", GROUP, "reward"][..., 0].reshape(-1, T, self.n).numpy().astype(np.float64)
        active = data[GROUP, "info", "active"].reshape(-1, T, self.n).numpy() > 0.5
        ended = data["next", "done"].reshape(-1, T).numpy()
        E = reward.shape[0]
        if self.ret is None:
            self.ret = np.zeros((E, self.n))
            self.members = [None] * E
        out = []
        for t in range(T):  # worlds end at different steps (failures); the order is by time, then world
            self.ret += reward[:, t]
            for w in range(E):
                if self.members[w] is None:
                    self.members[w] = active[w, t]
                if ended[w, t]:
                    if self.members[w].any():
                        out.append(float(self.ret[w, self.members[w]].mean()))
                    self.ret[w] = 0.0
                    self.members[w] = None
        return out
