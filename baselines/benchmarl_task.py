"""The swarm's scenarios as a BenchMARL task (the ``benchmarl`` extra, in a venv of its own:
``make test-benchmarl``; BenchMARL pins ``torchrl<0.12``, the main venv has a newer one).

Each scenario of :data:`swarm_env.SCENARIOS` is a member of :class:`SwarmTask`; its config
is the env's keyword options (``n_robots``, ``episode_seconds``, ``action_level``, ...),
empty by default (the scenario's own defaults)::

    from benchmarl.algorithms import MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models import MlpConfig

    from baselines.benchmarl_task import SwarmTask

    task = SwarmTask.FORMATION.get_task({"n_robots": 6, "episode_seconds": 5.0})
    Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(),
               model_config=MlpConfig.get_from_yaml(), critic_model_config=MlpConfig.get_from_yaml(),
               seed=0, config=ExperimentConfig.get_from_yaml()).run()

The env is the one ``train.py --backend torchrl`` trains on, one world of it
(:func:`baselines.torchrl_backend.make_torchrl_env` with ``wrapper=True``; the backend steps
many worlds in one call, BenchMARL batches envs itself): ``swarm_env.parallel_env(...,
black_death=True)`` behind TorchRL's ``PettingZooWrapper``, one group ``"robot"`` with every
possible robot, the global state ``(N, 14)`` at ``"state"`` (MAPPO's critic takes it), the
robots' ``active`` mask at ``("robot", "info", "active")``. BenchMARL's losses have no
per-agent mask: with a drawn size or failures the robots that do not act are in its batches
with zero observations and rewards, as in SB3's and RLlib's. Continuous actions only.

The tasks are built in Python (``SwarmTask.<SCENARIO>.get_task(config)``), not from
BenchMARL's hydra YAML (``benchmarl/run.py task=...`` knows only its own tasks). The envs
one ``get_env_fun`` makes are seeded ``seed``, ``seed + 1``, ... in the order they are made
(BenchMARL's ``SerialEnv`` of ``n_envs_per_worker`` envs; with ``parallel_collection`` each
process gets a copy of the function, so they may all start at ``seed``).
"""

from __future__ import annotations

import copy
import itertools
from collections.abc import Callable
from typing import Any

try:
    from benchmarl.environments.common import Task, TaskClass
except ImportError as exc:  # pragma: no cover - the main venv has no BenchMARL
    raise ImportError("baselines.benchmarl_task needs BenchMARL, which pins torchrl<0.12: install it in "
                      "a venv of its own, `make test-benchmarl` (.venv-benchmarl) or pip install torch, "
                      "then 'swarm_env[benchmarl]' (docs/ecosystem.md)") from exc
from torchrl.data import Composite
from torchrl.envs import EnvBase

import swarm_env
from baselines.torchrl_backend import GROUP, make_torchrl_env

__all__ = ["SwarmTask", "SwarmTaskClass"]


class SwarmTaskClass(TaskClass):
    """One scenario (``self.name``, upper case) with the env options ``self.config``."""

    def options(self) -> dict[str, Any]:
        """The env's keyword options: the config, with the scenario of the task's name."""
        options = copy.deepcopy(dict(self.config))
        scenario = self.name.lower()
        if options.setdefault("scenario", scenario) != scenario:
            raise ValueError(f"task {self.name}: config says scenario = {options['scenario']!r}")
        if "black_death" in options:
            raise ValueError(f"task {self.name}: black_death is always on here (every robot stays an agent)")
        return options

    def get_env_fun(self, num_envs: int, continuous_actions: bool, seed: int | None,
                    device: Any) -> Callable[[], EnvBase]:
        if not continuous_actions:
            raise ValueError(f"task {self.name}: the swarm's actions are continuous only")
        options = self.options()
        seed = 0 if seed is None else int(seed)
        made = itertools.count()

        def make() -> EnvBase:
            # BenchMARL's SerialEnv builds its envs from this one function: the k-th is seeded
            # seed + k, or all of them would replay the same swarms
            # the PettingZooWrapper path (one world: BenchMARL batches its envs itself, and reads
            # the wrapper's group_map; it runs an older TorchRL than the batched env is written for)
            env, _ = make_torchrl_env(options, seed + next(made), wrapper=True)
            return env.to(device)

        return make

    def get_env_transforms(self, env: EnvBase) -> list:
        """The global state flattened, ``(N, 14)`` to ``(14 N,)``: BenchMARL's MLP critic
        takes a state of one dimension."""
        from torchrl.envs import FlattenObservation

        return [FlattenObservation(first_dim=-2, last_dim=-1, in_keys=["state"])]

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def has_render(self, env: EnvBase) -> bool:
        return False  # the env renders; BenchMARL's videos would need torchvision (see docs)

    def max_steps(self, env: EnvBase) -> int:
        options = {k: v for k, v in self.options().items() if k not in ("infos", "render_mode")}
        return int(swarm_env.make_task(**options).max_cycles)

    def group_map(self, env: EnvBase) -> dict[str, list[str]]:
        return {GROUP: list(env.group_map[GROUP])}

    def _group_entries(self, env: EnvBase, key: str) -> Composite:
        spec = env.observation_spec.clone()
        for k in list(spec[GROUP].keys()):
            if k != key:
                del spec[GROUP][k]
        del spec["state"]
        return spec

    def observation_spec(self, env: EnvBase) -> Composite:
        return self._group_entries(env, "observation")

    def info_spec(self, env: EnvBase) -> Composite | None:
        return self._group_entries(env, "info")

    def state_spec(self, env: EnvBase) -> Composite | None:
        return Composite({"state": env.observation_spec["state"].clone()})

    def action_spec(self, env: EnvBase) -> Composite:
        return env.full_action_spec

    def action_mask_spec(self, env: EnvBase) -> Composite | None:
        return None

    @staticmethod
    def env_name() -> str:
        return "swarm_env"


class SwarmTask(Task):
    """The scenarios of :data:`swarm_env.SCENARIOS` (``get_task(config)``; no config: the
    scenario's defaults)."""

    FORMATION = None
    AGGREGATION = None
    LEADER = None
    OBSTACLES = None

    @staticmethod
    def associated_class():
        return SwarmTaskClass

    def get_task(self, config: dict[str, Any] | None = None) -> TaskClass:
        return SwarmTaskClass(name=self.name, config=dict(config or {}))

    def get_from_yaml(self, path: str | None = None) -> TaskClass:
        if path is None:
            return self.get_task()
        return super().get_from_yaml(path)


assert sorted(t.name.lower() for t in SwarmTask) == sorted(swarm_env.SCENARIOS), "a scenario is missing"
