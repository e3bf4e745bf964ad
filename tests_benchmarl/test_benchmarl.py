"""The scenarios as a BenchMARL task (``baselines.benchmarl_task``) and one tiny MAPPO run.

BenchMARL pins ``torchrl<0.12`` (the main venv has a newer one), so these tests live
outside ``tests/`` and run in a venv of their own: ``make test-benchmarl``
(``.venv-benchmarl``). About a minute on 2 cores, most of it the kernel's compilation.
"""

import json
import math

import numpy as np
import pytest

pytest.importorskip("benchmarl")

import torch  # noqa: E402
from benchmarl.algorithms import MappoConfig  # noqa: E402
from benchmarl.experiment import Experiment, ExperimentConfig  # noqa: E402
from benchmarl.models import MlpConfig  # noqa: E402
from torchrl.envs import Compose, SerialEnv, TransformedEnv  # noqa: E402
from torchrl.envs.utils import check_env_specs  # noqa: E402

import swarm_env as se  # noqa: E402
from baselines.benchmarl_task import SwarmTask, SwarmTaskClass  # noqa: E402

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning", "ignore::UserWarning")
OPTIONS = {"n_robots": 4, "episode_seconds": 1.0}  # 100 control periods of 0.01 s


def test_every_scenario_is_a_task():
    assert sorted(t.name.lower() for t in SwarmTask) == sorted(se.SCENARIOS)
    task = SwarmTask.LEADER.get_task({"n_robots": 5})
    assert isinstance(task, SwarmTaskClass) and task.options() == {"n_robots": 5, "scenario": "leader"}
    # no config: the scenario's own defaults (BenchMARL's YAML is not looked for)
    assert SwarmTask.OBSTACLES.get_from_yaml().options() == {"scenario": "obstacles"}


@pytest.mark.parametrize("member", list(SwarmTask), ids=lambda t: t.name.lower())
def test_every_scenario_passes_torchrls_spec_check_as_benchmarl_transforms_it(member):
    task = member.get_task({"n_robots": 4, "episode_seconds": 0.2})
    env = task.get_env_fun(1, True, 0, "cpu")()
    flat = TransformedEnv(env, Compose(*task.get_env_transforms(env)))
    check_env_specs(flat)
    # the agents are the robots that act (in "leader" robot 0 is scripted: not an agent);
    # the state holds every robot's row, the leader's too
    acting = [f"robot_{i}" for i in range(1 if member is SwarmTask.LEADER else 0, 4)]
    assert task.group_map(flat) == {"robot": acting}
    assert task.state_spec(flat)["state"].shape == (4 * 14,)
    assert task.max_steps(flat) == 20


def test_the_task_refuses_what_it_cannot_be():
    task = SwarmTask.FORMATION.get_task(OPTIONS)
    assert task.supports_continuous_actions() and not task.supports_discrete_actions()
    with pytest.raises(ValueError, match="continuous only"):
        task.get_env_fun(1, False, 0, "cpu")
    with pytest.raises(ValueError, match="scenario"):
        SwarmTask.FORMATION.get_task({"scenario": "leader"}).options()
    with pytest.raises(ValueError, match="black_death"):
        SwarmTask.FORMATION.get_task({"black_death": False}).options()


def test_specs_hold_every_possible_robot_and_the_flat_state():
    task = SwarmTask.FORMATION.get_task({"n_robots": (3, 6), "episode_seconds": 0.5})
    env = task.get_env_fun(1, True, 7, "cpu")()
    robots = [f"robot_{i}" for i in range(6)]
    assert task.group_map(env) == {"robot": robots}
    flat = TransformedEnv(env, task.get_env_transforms(env)[0])
    assert task.state_spec(flat)["state"].shape == (6 * 14,)
    assert task.observation_spec(flat)["robot", "observation"].shape[0] == 6
    assert set(task.info_spec(flat)["robot", "info"].keys()) == {"active"}
    assert task.action_spec(flat)["robot", "action"].shape == (6, 2)
    # the flat state is the env's state(), row after row (TorchRL's wrapper seeds the env
    # with a reset of its own, then resets it again)
    td = flat.reset()
    raw = se.parallel_env(n_robots=(3, 6), episode_seconds=0.5, black_death=True)
    raw.reset(seed=7)
    raw.reset()
    np.testing.assert_array_equal(td["state"].numpy(), raw.state().reshape(-1))
    # max_steps is where the episode ends
    assert task.max_steps(flat) == 50
    rollout = flat.rollout(1000, break_when_any_done=True)
    done = rollout["next", "done"]
    assert rollout.shape == (50,) and done[-1].all() and not done[:-1].any()


def test_the_envs_of_one_env_fun_draw_different_swarms():
    """BenchMARL batches envs made by one function (SerialEnv): each gets its own seed."""
    task = SwarmTask.FORMATION.get_task(OPTIONS)
    batched = SerialEnv(2, task.get_env_fun(2, True, 5, "cpu"))
    state = batched.reset()["state"]
    assert state.shape == (2, 4, 14) and not torch.equal(state[0], state[1])
    batched.close()
    # and the same function's envs, made again, draw the same swarms again
    again = SerialEnv(2, task.get_env_fun(2, True, 5, "cpu"))
    assert torch.equal(again.reset()["state"], state)
    again.close()


def test_one_tiny_mappo_run(tmp_path):
    task = SwarmTask.FORMATION.get_task(OPTIONS)
    cfg = ExperimentConfig.get_from_yaml()
    cfg.max_n_frames = 200
    cfg.on_policy_collected_frames_per_batch = 100  # one 1 s episode per iteration
    cfg.on_policy_n_envs_per_worker = 1
    cfg.on_policy_n_minibatch_iters = 2
    cfg.on_policy_minibatch_size = 50
    cfg.evaluation = True
    cfg.evaluation_interval = 200  # once, at the end
    cfg.evaluation_episodes = 1
    cfg.render = False
    cfg.loggers = ["csv"]
    cfg.create_json = True
    cfg.checkpoint_at_end = False
    cfg.save_folder = str(tmp_path)
    torch.manual_seed(0)
    exp = Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(),
                     model_config=MlpConfig.get_from_yaml(), critic_model_config=MlpConfig.get_from_yaml(),
                     seed=0, config=cfg)
    # MAPPO's critic is centralised on the swarm's global state, every robot's row
    assert exp.state_spec["state"].shape == (4 * 14,)
    assert exp.group_map == {"robot": [f"robot_{i}" for i in range(4)]}
    before = {k: v.detach().clone() for k, v in exp.policy.named_parameters()}
    exp.run()
    assert exp.n_iters_performed == 2 and exp.total_frames == 200
    after = dict(exp.policy.named_parameters())
    assert any(not torch.equal(before[k], after[k]) for k in before), "PPO updated nothing"
    # the marl-eval JSON: one evaluation, a finite return per episode
    (found,) = tmp_path.glob("*/*.json")
    run = json.loads(found.read_text())["swarm_env"]["formation"]["mappo"]["seed_0"]
    (ret,) = run["absolute_metrics"]["return"]
    assert math.isfinite(ret) and ret < 0  # the formation reward is a cost
    # the env's rewards reached the collected batches: the mean reward per step is finite
    # and negative, not the zeros of an env that never stepped
    (rewards,) = tmp_path.glob("*/*/scalars/collection_reward_reward_mean.csv")
    values = [float(line.split(",")[1]) for line in rewards.read_text().splitlines()]
    assert len(values) == 2 and all(math.isfinite(v) and v < 0 for v in values)
