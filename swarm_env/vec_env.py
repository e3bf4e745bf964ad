"""A native stable-baselines3 ``VecEnv`` over the batched core: one sub-env per robot.

``SwarmVecEnv(n_worlds=E, **options)`` steps ``E`` worlds of ``N`` robots in one numpy
call and presents them to SB3 as ``E · N`` sub-environments (sub-env ``w · N + i`` is
robot ``i`` of world ``w``), so one policy is shared by every robot. It implements what
SB3's algorithms and tools rely on: ``seed`` (world ``w`` is seeded with ``seed + w`` at the
next reset, so it equals ``parallel_env(**options).reset(seed=seed + w)``), auto-reset with
``terminal_observation``, ``TimeLimit.truncated`` and a Monitor-style ``episode`` entry
(``r``, ``l``, ``t``) in ``infos``, ``set_options`` (an
initial swarm per world), ``get_attr`` / ``set_attr`` / ``env_method`` and ``render``.

All worlds step in lock-step and share the episode length, so they all truncate (and
auto-reset) together. Between episode ends ``infos`` holds one shared, read-only empty
``dict`` per sub-env (writing to it raises ``TypeError``); at an episode end each sub-env
gets a dict of its own. Needs the ``train`` extra (stable-baselines3).
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding

try:
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv
except ImportError as exc:  # the train extra is missing: say which, not only the module
    raise ImportError(f"swarm_env.vec_env needs stable-baselines3 ({exc}): pip install 'swarm_env[train]'",
                      name=exc.name) from exc

from .batched import BatchedSwarm
from .config import TaskParams, make_task
from .parallel import UNDEFINED

__all__ = ["SwarmVecEnv"]


class _EmptyInfo(dict):
    """An empty ``dict`` that refuses to be written (shared by all sub-envs between episode
    ends); it copies and pickles as a plain empty dict."""

    def _refuse(self, *args, **kwargs):
        raise TypeError("SwarmVecEnv infos between episode ends are shared and read-only; copy them first")

    __setitem__ = __delitem__ = update = setdefault = pop = popitem = clear = __ior__ = _refuse

    def __reduce__(self):
        return dict, ()

    def copy(self) -> dict:
        return {}


_NO_INFO = _EmptyInfo()


class SwarmVecEnv(VecEnv):
    """``E`` swarm worlds as ``E · N`` SB3 sub-environments.

    Args:
        n_worlds: number of worlds ``E``.
        task: a ready :class:`~swarm_env.config.TaskParams`; or pass the environment's
            keyword ``options`` (see :class:`~swarm_env.parallel.SwarmParallelEnv`).
        render_mode: ``"rgb_array"`` to render world 0.
    """

    def __init__(self, n_worlds: int = 1, task: TaskParams | None = None,
                 render_mode: str | None = None, **options: Any):
        if task is not None and options:
            raise TypeError("SwarmVecEnv: pass either task or options, not both")
        self.task = task if task is not None else make_task(**options)
        self.world = BatchedSwarm(self.task, n_worlds)
        self.layout = self.world.layout
        self.n_worlds, self.n_robots = self.world.E, self.world.N
        obs_space = spaces.Box(self.layout.low, self.layout.high, dtype=np.float32)
        act_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.render_mode = render_mode
        super().__init__(self.n_worlds * self.n_robots, obs_space, act_space)
        self.rngs = [seeding.np_random(None)[0] for _ in range(self.n_worlds)]
        self._world_seeds: list[int | None] = [None] * self.n_worlds
        self._world_options: list[dict[str, Any]] = [{} for _ in range(self.n_worlds)]
        self._actions: np.ndarray | None = None
        self._renderer = None
        self.last_world_info: dict[str, np.ndarray] = {}
        self._no_infos = [_NO_INFO] * self.num_envs

    # ----------------------------------------------------------------- seeding
    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """World ``w`` gets ``seed + w`` at the next reset; returns one seed per sub-env."""
        if seed is None:
            seed = int(np.random.SeedSequence().generate_state(1)[0])
        self._world_seeds = [seed + w for w in range(self.n_worlds)]
        return [s for s in self._world_seeds for _ in range(self.n_robots)]

    def set_options(self, options: list[dict] | dict | None = None) -> None:
        """Options for the next reset, per world (a list of ``E`` dicts) or for all worlds.

        Keys: ``positions`` ``(N, 2)`` and ``headings`` ``(N,)``.
        """
        if options is None:
            options = {}
        opts = list(options) if isinstance(options, (list, tuple)) else [options] * self.n_worlds
        if len(opts) != self.n_worlds:
            raise ValueError(f"set_options: {len(opts)} option dicts for {self.n_worlds} worlds")
        for o in opts:
            unknown = set(o) - {"positions", "headings"}
            if unknown:  # as the ParallelEnv's reset(options=...) does
                warnings.warn(f"set_options: ignoring unknown option(s) {sorted(unknown)}; "
                              "known: 'positions', 'headings'", stacklevel=2)
        self._world_options = [{k: v for k, v in o.items() if k in ("positions", "headings")} for o in opts]

    # -------------------------------------------------------------- reset/step
    def reset(self) -> np.ndarray:
        for w, s in enumerate(self._world_seeds):
            if s is not None:
                self.rngs[w] = seeding.np_random(s)[0]
        self._world_seeds = [None] * self.n_worlds
        positions = headings = None
        if any("positions" in o for o in self._world_options):
            if not all("positions" in o for o in self._world_options):
                raise ValueError("set_options: give positions for every world or for none")
            positions = np.stack([np.asarray(o["positions"], float) for o in self._world_options])
        if any("headings" in o for o in self._world_options):
            if not all("headings" in o for o in self._world_options):
                raise ValueError("set_options: give headings for every world or for none")
            headings = np.stack([np.asarray(o["headings"], float) for o in self._world_options])
        self._world_options = [{} for _ in range(self.n_worlds)]
        obs = self.world.reset(self.rngs, positions, headings)
        self.last_world_info = self.world.world_info()
        self.reset_infos = [{} for _ in range(self.num_envs)]
        self._returns = np.zeros(self.num_envs)
        self._t_start = time.time()
        if self._renderer is not None:
            self._renderer.reset()
            self._record()
        return obs.reshape(self.num_envs, -1)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self):
        if self._actions is None:
            raise RuntimeError("step_wait() without step_async()")
        a = np.asarray(self._actions)
        if a.shape != (self.num_envs, 2):
            raise ValueError(f"actions must have shape ({self.num_envs}, 2), got {a.shape}")
        self._actions = None
        res = self.world.step(a.reshape(self.n_worlds, self.n_robots, 2), info=False)
        obs = res.obs.reshape(self.num_envs, -1)
        rewards = res.reward.reshape(-1).astype(np.float32)
        self._returns += rewards
        done_w = res.truncated
        dones = np.repeat(done_w, self.n_robots)
        if not done_w.any():
            if self._renderer is not None:
                self._record()
            # no news: one shared, read-only empty dict per sub-env (SB3 only reads infos
            # between episode ends; building E·N fresh dicts would cost ~2 ms a step at E = 1024)
            return obs, rewards, dones, list(self._no_infos)
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if done_w.any():
            self.last_world_info = {k: v.copy() for k, v in self.world.world_info().items()}
            if not done_w.all():  # pragma: no cover - all worlds share the episode length
                raise RuntimeError("worlds truncated at different steps")
            length = int(self.world.steps[0])
            elapsed = round(time.time() - self._t_start, 6)
            for k in range(self.num_envs):
                infos[k]["terminal_observation"] = obs[k]
                infos[k]["TimeLimit.truncated"] = True
                # what SB3's Monitor would add: rollout/ep_rew_mean and ep_len_mean work as is
                infos[k]["episode"] = {"r": float(self._returns[k]), "l": length, "t": elapsed}
            world = self.last_world_info
            for w in range(self.n_worlds):
                # flat, as the ParallelEnv's infos: swarm_<metric>, UNDEFINED where undefined
                summary = {f"swarm_{key}": (float(v[w]) if math.isfinite(v[w]) else UNDEFINED)
                           for key, v in world.items()}
                for i in range(self.n_robots):
                    infos[w * self.n_robots + i].update(summary)
            obs = self.reset()
        return obs, rewards, dones, infos

    # ------------------------------------------------------------ SB3 plumbing
    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()

    def _indices_list(self, indices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, int):
            return [indices]
        return list(indices)

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        """The attribute of the environment that every sub-env (robot) belongs to."""
        value = getattr(self, attr_name)
        return [value for _ in self._indices_list(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        """Sets the attribute on the shared environment (it is common to all robots)."""
        setattr(self, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        """Calls the method once on the shared environment; the result is repeated per index."""
        result = getattr(self, method_name)(*method_args, **method_kwargs)
        return [result for _ in self._indices_list(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._indices_list(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [self.render()]

    def render(self, mode: str | None = None) -> np.ndarray | None:
        """An ``rgb_array`` frame of world 0."""
        mode = mode or self.render_mode
        if mode != "rgb_array":
            return None
        if self._renderer is None:
            from .render import SwarmRenderer

            # the task: the goal region and the leader's path; _record: roles and static bodies
            self._renderer = SwarmRenderer(self.task)
            self._record()
        return self._renderer.frame()

    def _record(self) -> None:
        if self._renderer is not None and self.world.state is not None:
            from .dynamics import ROLE

            st = self.world.state
            self._renderer.record(st.pos[0], st.beta[0], roles=st.x[0, :, ROLE], geo=st.geo[0])
