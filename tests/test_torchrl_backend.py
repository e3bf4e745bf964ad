"""MAPPO and IPPO on TorchRL (baselines.torchrl_backend): the critics see what each
algorithm says, a tiny run writes a loadable policy, and bad settings are refused."""

import json

import numpy as np
import pytest
import torch

from baselines import torchrl_backend as tb

OPTIONS = {"n_robots": 4, "init_radius": 1.0, "episode_seconds": 0.5}
TINY = tb.TorchRLConfig(frames_per_batch=100, minibatch=50, epochs=2, hidden=16)


def _strict(text):
    return json.loads(text, parse_constant=lambda c: (_ for _ in ()).throw(ValueError(c)))


@pytest.mark.parametrize("algo", tb.ALGOS)
def test_the_critic_of_each_algorithm_sees_its_own_inputs(algo):
    """MAPPO's value of robot 0 moves when another robot's global state moves; IPPO's
    depends on robot 0's own observation only. The actor is shared: the same observation
    gives the same action whichever robot holds it."""
    env, actor, critic, meta = tb.build(algo, OPTIONS, TINY, seed=1)
    td = env.reset()
    with torch.no_grad():
        v0 = critic(td.clone())["robot", "state_value"][0, 0].item()
        moved = td.clone()
        moved["state"][1, :2] += 1.0  # robot 1 elsewhere
        moved["robot", "observation"][1] += 1.0  # and it sees something else
        v1 = critic(moved)["robot", "state_value"][0, 0].item()
    if algo == "mappo":
        assert meta["critic_inputs"] == ["state"] and v1 != pytest.approx(v0, abs=1e-7)
    else:
        assert meta["critic_inputs"] == ["robot/observation"] and v1 == pytest.approx(v0, abs=1e-7)
    obs = td["robot", "observation"].clone()
    obs[2] = obs[0]
    with torch.no_grad():
        loc = actor.module[0].module(obs)[0]
    torch.testing.assert_close(loc[2], loc[0])


@pytest.mark.parametrize("algo", tb.ALGOS)
def test_a_tiny_run_writes_a_policy_that_loads_and_acts_as_trained(algo, tmp_path):
    row = tb.train(algo, OPTIONS, 200, tmp_path / "run", cfg=TINY, seed=0, log_every_s=0)
    assert row["robot_steps"] == 200 * 4
    meta = _strict((tmp_path / "run" / "meta.json").read_text())
    rows = _strict((tmp_path / "run" / "progress.json").read_text())
    assert meta["algo"] == algo and len(rows) == 2 and rows[-1]["robot_steps"] == 800
    pol = tb.load_torchrl_policy(tmp_path / "run")
    env, actor, _, _ = tb.build(algo, OPTIONS, TINY)
    fresh = np.random.default_rng(0).normal(size=(3, 4, meta["obs_dim"])).astype(np.float32)
    untrained = tb.TorchRLPolicy(actor.module[0].module, meta).act(fresh)
    actor.load_state_dict(torch.load(tmp_path / "run" / "model.pt", weights_only=True)["actor"])
    from tensordict import TensorDict
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        want = actor(TensorDict({("robot", "observation"): torch.from_numpy(fresh)}, batch_size=[3]))
    got = pol.act(fresh)
    np.testing.assert_allclose(got, want["robot", "action"].numpy(), atol=1e-6)
    assert np.abs(got - untrained).max() > 1e-4  # training moved the weights
    assert np.all(np.abs(got) <= 1.0)
    # any number of robots: the shared network acts row by row
    np.testing.assert_allclose(pol.act(fresh[0, :3]), got[0, :3], atol=1e-6)


def test_bad_settings_and_files_are_refused_in_one_line(tmp_path):
    with pytest.raises(ValueError, match="algo = 'ppo'"):
        tb.build("ppo", OPTIONS, TINY)
    with pytest.raises(ValueError, match="minibatch = 200 > frames_per_batch = 100"):
        tb.TorchRLConfig(frames_per_batch=100, minibatch=200)
    with pytest.raises(ValueError, match="gamma = 1.5"):
        tb.TorchRLConfig(gamma=1.5)
    with pytest.raises(ValueError, match="total_frames = 0"):
        tb.train("mappo", OPTIONS, 0, tmp_path / "x", cfg=TINY)
    with pytest.raises(ValueError, match="no readable meta.json"):
        tb.load_torchrl_policy(tmp_path)
    (tmp_path / "meta.json").write_text(json.dumps({"backend": "torchrl", "obs_dim": 29, "act_dim": 2,
                                                   "n_agents": 4, "hidden": 16}))
    (tmp_path / "model.pt").write_bytes(b"not a torch file")
    with pytest.raises(ValueError, match="not a readable TorchRL model"):
        tb.load_torchrl_policy(tmp_path)


def test_a_run_loads_through_load_policy_and_is_evaluated_beside_the_reference(tmp_path):
    """``baselines.policies.load_policy`` takes a TorchRL run directory as it takes SB3 and
    RLlib ones, checks it against the task, and the evaluator rolls it out on seeded swarms."""
    import swarm_env as se
    from baselines.evaluation import evaluate
    from baselines.policies import load_policy

    tb.train("ippo", OPTIONS, 100, tmp_path / "run", cfg=TINY, log_every_s=0)
    task = se.make_task(**OPTIONS)
    pol = load_policy(tmp_path / "run", task)
    assert isinstance(pol, tb.TorchRLPolicy)
    res = evaluate(pol, task, [0, 1])
    again = evaluate(load_policy(tmp_path / "run" / "model.pt", task), task, [0, 1])
    for a, b in zip(res.trajectories, again.trajectories, strict=True):  # deterministic, same swarms
        np.testing.assert_array_equal(a.pos, b.pos)
    assert res.metrics.keys() == again.metrics.keys() and len(res.metrics["collisions"]) == 2
    with pytest.raises(ValueError, match="action level"):
        load_policy(tmp_path / "run", se.make_task(**OPTIONS, action_level="velocity"))


def test_train_py_runs_the_torchrl_backend_and_refuses_what_it_cannot(tmp_path, capsys):
    from baselines import training

    flags = ["--n-robots", "4", "--episode-seconds", "0.5", "--timesteps", "400"]
    run = ["--backend", "torchrl", "--algo", "ippo", *flags, "--out", str(tmp_path / "r")]
    assert training.main(run) == 0
    assert tb.is_torchrl_run(tmp_path / "r")
    assert _strict((tmp_path / "r" / "meta.json").read_text())["algo"] == "ippo"
    assert training.main(["--algo", "mappo", *flags, "--out", str(tmp_path / "s")]) == 2
    assert "--algo mappo trains on --backend torchrl" in capsys.readouterr().err
    assert training.main(["--backend", "torchrl", "--algo", "sac", *flags, "--out", str(tmp_path / "t")]) == 2
    assert "--backend torchrl trains mappo or ippo" in capsys.readouterr().err
    assert training.main(["--backend", "torchrl", "--num-env-runners", "2", *flags]) == 2
    assert "--num-env-runners has no effect with --backend torchrl" in capsys.readouterr().err
