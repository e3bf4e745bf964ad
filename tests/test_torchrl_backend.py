"""MAPPO and IPPO on TorchRL (baselines.torchrl_backend): the critics see what each
algorithm says, robots that do not act are out of the loss and of GAE, a tiny run writes
the run directory of the other backends and a loadable policy, SIGTERM saves and --resume
continues, and bad settings and files are refused in one line."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from baselines import torchrl_backend as tb

ROOT = Path(__file__).resolve().parents[1]
OPTIONS = {"n_robots": 4, "init_radius": 1.0, "episode_seconds": 0.5}
CHANGING = {"n_robots": (3, 6), "failure_rate": 600.0, "init_radius": 1.0, "episode_seconds": 0.3}
TINY = tb.TorchRLConfig(frames_per_batch=100, minibatch=50, epochs=2, hidden=16)


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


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
        own = td.clone()
        own["robot", "observation"][0] += 1.0  # robot 0 sees something else, the state unchanged
        v2 = critic(own)["robot", "state_value"][0, 0].item()
    if algo == "mappo":
        assert meta["critic_inputs"] == ["state"] and v1 != pytest.approx(v0, abs=1e-7)
        assert v2 == pytest.approx(v0, abs=1e-7)
    else:
        assert meta["critic_inputs"] == ["robot/observation"] and v1 == pytest.approx(v0, abs=1e-7)
        assert v2 != pytest.approx(v0, abs=1e-7)
    obs = td["robot", "observation"].clone()
    obs[2] = obs[0]
    with torch.no_grad():
        loc = actor.module[0].module(obs)[0]
    torch.testing.assert_close(loc[2], loc[0])


def test_reward_scale_scales_the_advantages_and_leaves_the_batch_rewards_alone():
    """GAE is linear in the rewards: with a critic that outputs 0, ``reward_scale`` k gives k
    times the advantages and value targets of k = 1, and the batch keeps the env's rewards."""
    import dataclasses

    env, actor, critic, _ = tb.build("ippo", OPTIONS, TINY, seed=3)
    with torch.no_grad():
        for p in critic.parameters():
            p.zero_()
        data = env.rollout(30, actor, break_when_any_done=False)
    one, five = data.clone(), data.clone()
    tb.advantages(tb.make_loss(actor, critic, TINY), one)
    tb.advantages(tb.make_loss(actor, critic, dataclasses.replace(TINY, reward_scale=5.0)), five)
    assert one["advantage"].abs().max() > 0
    for key in ("advantage", "value_target"):
        torch.testing.assert_close(five[key], 5.0 * one[key])
    torch.testing.assert_close(five["next", "robot", "reward"], data["next", "robot", "reward"])
    loss = tb.make_loss(actor, critic, dataclasses.replace(TINY, normalize_advantage=True))
    assert loss.normalize_advantage
    # init_scale: the actor's exploration scale at a zero output
    _, small, _, _ = tb.build("ippo", OPTIONS, dataclasses.replace(TINY, init_scale=0.135), seed=3)
    with torch.no_grad():
        for p in small.parameters():
            p.zero_()
        scale = small(env.reset())["robot", "scale"]
    torch.testing.assert_close(scale, torch.full_like(scale, 0.135))
    for bad in ({"reward_scale": 0.0}, {"reward_scale": float("inf")}, {"normalize_advantage": 1},
                {"init_scale": 0.0}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            dataclasses.replace(TINY, **bad)


@pytest.mark.parametrize("algo", tb.ALGOS)
def test_robots_that_do_not_act_are_in_no_term_of_the_loss_and_gae_stops_at_a_failure(algo):
    """On a drawn size with failures: what the absent and failed robots record at the steps
    they do not act (reward, observation, action, next value) changes no advantage of an
    acting step and no term of the loss; a robot that fails in a step is terminated there."""
    from tensordict.nn import set_composite_lp_aggregate

    set_composite_lp_aggregate(False).set()
    env, actor, critic, _ = tb.build(algo, CHANGING, TINY, seed=2)
    torch.manual_seed(0)
    with torch.no_grad():
        data = env.rollout(60, actor, break_when_any_done=False)
    loss = tb.make_loss(actor, critic, TINY)
    clean = data.clone()
    tb.advantages(loss, clean)
    acting = clean["robot", "acting"][..., 0]
    failed = acting & ~(clean["next", "robot", "info", "active"] > 0.5)
    assert (~acting).any() and failed.any()
    assert clean["next", "robot", "terminated"][..., 0][failed].all()
    messy = data.clone()
    idle = ~(data["robot", "info", "active"] > 0.5)
    g = torch.Generator().manual_seed(1)
    messy["next", "robot", "reward"][idle] = 1e3
    messy["robot", "action"][idle] = torch.rand(int(idle.sum()), 2, generator=g) * 2 - 1
    messy["robot", "action_log_prob"][idle] = -50.0
    messy["robot", "observation"][idle] += 0.5  # (MAPPO's critic sees the state: every robot's row)
    tb.advantages(loss, messy)
    for key in ("advantage", "value_target"):
        torch.testing.assert_close(messy[key][acting], clean[key][acting])
    torch.manual_seed(3)  # TanhNormal's entropy is sampled
    a = loss(clean)
    torch.manual_seed(3)
    b = loss(messy)
    for key in ("loss_objective", "loss_critic", "loss_entropy"):
        torch.testing.assert_close(a[key], b[key], msg=key)


def test_every_scenario_and_level_trains_and_loads_with_its_layout(tmp_path):
    """Formation, leader (robot 0 scripted: 3 agents, 4 state rows) and obstacles, torque and
    velocity (residual), each one batch, then loaded as a policy checked against its task."""
    import swarm_env as se
    from baselines.policies import load_policy

    cfg = tb.TorchRLConfig(frames_per_batch=20, minibatch=10, epochs=1, hidden=8)
    for scenario, extra in (("formation", {"action_level": "velocity", "residual": True}),
                            ("leader", {}), ("obstacles", {"action_level": "velocity"})):
        options = {"scenario": scenario, "n_robots": 4, "init_radius": 1.0, "episode_seconds": 0.2, **extra}
        algo = "mappo" if scenario != "obstacles" else "ippo"
        n = 3 if scenario == "leader" else 4
        res = tb.train(algo, options, 20 * n - 1, tmp_path / scenario, cfg=cfg, log_every_s=1e9)  # rounded up
        assert res["n_agents"] == n and res["state_rows"] == 4 and res["timesteps_done"] == 20 * n
        pol = load_policy(tmp_path / scenario, se.make_task(**options))
        assert pol.act(np.zeros((5, res["obs_dim"]), np.float32)).shape == (5, 2)


@pytest.mark.parametrize("algo", tb.ALGOS)
def test_a_tiny_run_writes_the_run_directory_and_a_policy_that_acts_as_trained(algo, tmp_path):
    res = tb.train(algo, CHANGING, 1200, tmp_path / "run", cfg=TINY, seed=0, log_every_s=0,
                   checkpoint_every=600)
    run = tmp_path / "run"
    assert res["timesteps_done"] == 1200 and res["n_agents"] == 6  # 2 batches of 100 steps x 6 slots
    assert sorted(p.name for p in run.iterdir()) == ["checkpoints", "config.json", "learning_curve.png",
                                                     "model.pt", "progress.json"]
    assert [p.name for p in (run / "checkpoints").iterdir()] == ["model_600_steps.pt"]
    config = _strict((run / "config.json").read_text())
    rows = _strict((run / "progress.json").read_text())
    assert config["algo"] == algo and config["backend"] == "torchrl" and config["timesteps_done"] == 1200
    assert config["env_options"]["n_robots"] == [3, 6] and "reference_scores" in config
    assert [r["timesteps"] for r in rows] == [600, 1200]
    assert all(np.isfinite(r["episode_return"]) for r in rows)
    state, meta = tb.read_checkpoint(run / "model.pt")
    assert state["robot_steps"] == 1200 and meta["algo"] == algo and state["optim"]["state"]
    pol = tb.load_torchrl_policy(run)
    env, actor, _, _ = tb.build(algo, CHANGING, TINY)
    fresh = np.random.default_rng(0).normal(size=(3, 6, meta["obs_dim"])).astype(np.float32)
    untrained = tb.TorchRLPolicy(actor.module[0].module, meta).act(fresh)
    actor.load_state_dict(state["actor"])
    from tensordict import TensorDict
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
        want = actor(TensorDict({("robot", "observation"): torch.from_numpy(fresh)}, batch_size=[3]))
    got = pol.act(fresh)
    np.testing.assert_allclose(got, want["robot", "action"].numpy(), atol=1e-6)
    assert np.abs(got - untrained).max() > 1e-4  # training moved the weights
    assert np.all(np.abs(got) <= 1.0)
    np.testing.assert_allclose(pol.act(fresh[0, :3]), got[0, :3], atol=1e-6)  # any number of robots


def test_bad_settings_and_files_are_refused_in_one_line(tmp_path):
    with pytest.raises(ValueError, match="algo = 'ppo'"):
        tb.build("ppo", OPTIONS, TINY)
    with pytest.raises(ValueError, match="minibatch = 200 > frames_per_batch = 100"):
        tb.TorchRLConfig(frames_per_batch=100, minibatch=200)
    with pytest.raises(ValueError, match="gamma = 1.5"):
        tb.TorchRLConfig(gamma=1.5)
    with pytest.raises(ValueError, match="lr = '3e-4': must be a number"):
        tb.TorchRLConfig(lr="3e-4")
    with pytest.raises(ValueError, match=r"x.yaml: unknown key\(s\) \['batch'\]"):
        tb.TorchRLConfig.from_section({"batch": 3}, "x.yaml")
    with pytest.raises(ValueError, match="timesteps = 0"):
        tb.train("mappo", OPTIONS, 0, tmp_path / "x", cfg=TINY)
    with pytest.raises(FileNotFoundError, match="no model.pt, interrupted.pt or"):
        tb.load_torchrl_policy(tmp_path)
    bad = tmp_path / "model.pt"
    for payload, reason in ((b"not a torch file", "not a readable TorchRL checkpoint"),
                            (None, "no format 'swarm_env.torchrl/1'")):
        if payload is None:
            torch.save({"actor": {}}, bad)
        else:
            bad.write_bytes(payload)
        with pytest.raises(ValueError, match=reason) as exc:
            tb.load_torchrl_policy(bad)
        assert str(bad) in str(exc.value) and "\n" not in str(exc.value)


def test_no_pickled_code_in_a_checkpoint_runs(tmp_path):
    """A ``.pt`` whose pickle would call a function is refused by ``weights_only=True``, in
    one line without torch's advice to retry with ``weights_only=False``."""
    marker = tmp_path / "ran"

    class Evil:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))

    path = tmp_path / "model.pt"
    torch.save({"format": tb.FORMAT, "actor": Evil()}, path)
    with pytest.raises(ValueError) as exc:
        tb.read_checkpoint(path)
    assert not marker.exists() and "weights_only=False" not in str(exc.value) and "\n" not in str(exc.value)


def test_a_run_loads_through_load_policy_and_is_evaluated_beside_the_reference(tmp_path):
    """``baselines.policies.load_policy`` takes a TorchRL run directory and its checkpoint
    files as it takes SB3 and RLlib ones, checks them against the task, and the evaluator
    rolls the policy out on seeded swarms."""
    import swarm_env as se
    from baselines.evaluation import evaluate
    from baselines.policies import load_policy

    tb.train("ippo", OPTIONS, 400, tmp_path / "run", cfg=TINY, log_every_s=1e9)
    task = se.make_task(**OPTIONS)
    pol = load_policy(tmp_path / "run", task)
    assert isinstance(pol, tb.TorchRLPolicy) and pol.name == "run"
    res = evaluate(pol, task, [0, 1])
    again = evaluate(load_policy(tmp_path / "run" / "model.pt", task), task, [0, 1])
    for a, b in zip(res.trajectories, again.trajectories, strict=True):  # deterministic, same swarms
        np.testing.assert_array_equal(a.pos, b.pos)
    assert res.metrics.keys() == again.metrics.keys() and len(res.metrics["collisions"]) == 2
    with pytest.raises(ValueError, match="action level"):
        load_policy(tmp_path / "run", se.make_task(**OPTIONS, action_level="velocity"))


def _train_py(args, **kw):
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, str(ROOT / "train.py"), "--backend", "torchrl", *args], cwd=ROOT,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def _tiny_config(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.yaml"
    path.write_text("torque:\n  n_timesteps: 400\n  env: {}\n  frames_per_batch: 50\n  minibatch: 25\n"
                    "  epochs: 1\n  hidden: 16\n")
    return path


@pytest.mark.slow
def test_sigterm_saves_and_resume_continues_the_step_count_weights_and_optimiser(tmp_path):
    out = tmp_path / "run"
    flags = ["--n-robots", "4", "--episode-seconds", "0.2", "--config", str(_tiny_config(tmp_path))]
    proc = _train_py(["--algo", "mappo", *flags, "--timesteps", "400000", "--checkpoint-every", "200",
                      "--out", str(out)])
    t0 = time.time()
    while not list(out.glob("checkpoints/model_*_steps.pt")):
        assert proc.poll() is None, proc.stderr.read()
        assert time.time() - t0 < 180, "no checkpoint after 180 s"
        time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert "SIGTERM: saving a checkpoint after this batch" in err
    state, meta = tb.read_checkpoint(out / "interrupted.pt")
    stopped = state["robot_steps"]
    assert stopped >= 200 and stopped % 200 == 0 and meta["interrupted"] and meta["timesteps"] == 400000
    rows = _strict((out / "progress.json").read_text())
    assert rows and rows[-1]["timesteps"] == stopped
    # --resume DIR: the newest readable checkpoint (interrupted.pt), on to the new total
    adam_steps = max(int(s["step"]) for s in state["optim"]["state"].values())
    total = stopped + 400
    proc = _train_py(["--resume", str(out), "--timesteps", str(total)])
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    assert f"resuming {out / 'interrupted.pt'} at {stopped:,} of {total:,} robot-steps" in err
    final, meta = tb.read_checkpoint(out / "model.pt")
    assert final["robot_steps"] == total and not meta["interrupted"]
    assert max(int(s["step"]) for s in final["optim"]["state"].values()) == adam_steps + 2 * 2  # 2 batches
    assert len(meta["commands"]) == 2 and "--resume" in meta["commands"][1]
    after = _strict((out / "progress.json").read_text())
    assert after[: len(rows)] == rows and after[-1]["timesteps"] == total
    assert all(a["timesteps"] < b["timesteps"] for a, b in zip(after, after[1:], strict=False))


def test_a_truncated_checkpoint_is_named_in_one_line_or_passed_over_with_a_warning(tmp_path, capsys):
    from baselines import training

    run = tmp_path / "run"
    tb.train("ippo", OPTIONS, 800, run, cfg=TINY, log_every_s=1e9, checkpoint_every=400)
    newest = run / "checkpoints" / "model_1200_steps.pt"
    payload = (run / "model.pt").read_bytes()
    newest.write_bytes(payload[: len(payload) // 2])  # killed mid-copy
    capsys.readouterr()
    code = training.main(["--backend", "torchrl", "--resume", str(newest), "--timesteps", "2000"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1, err
    assert err.startswith(f"train.py: error: {newest}: not a readable TorchRL checkpoint (truncated"), err
    with pytest.warns(UserWarning, match=f"passing over {newest}: not a readable"):
        assert tb.resolve_checkpoint(run) == run / "model.pt"
    (run / "model.pt").write_bytes(b"")
    for f in (run / "checkpoints").iterdir():
        f.write_bytes(f.read_bytes()[:100])
    code = training.main(["--backend", "torchrl", "--resume", str(run), "--timesteps", "2000"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "none of its checkpoints can be read" in err, err
    assert str(run / "model.pt") in err and str(newest) in err


def test_train_py_runs_the_torchrl_backend_and_refuses_what_it_cannot(tmp_path, capsys):
    from baselines import training

    flags = ["--n-robots", "4", "--episode-seconds", "0.5", "--timesteps", "400",
             "--config", str(_tiny_config(tmp_path))]
    run = ["--backend", "torchrl", "--algo", "ippo", *flags, "--out", str(tmp_path / "r")]
    assert training.main(run) == 0
    assert tb.is_torchrl_run(tmp_path / "r")
    config = _strict((tmp_path / "r" / "config.json").read_text())
    assert config["algo"] == "ippo" and config["hyperparameters"]["frames_per_batch"] == 50
    assert config["config_file"] == str(tmp_path / "tiny.yaml")
    # --n-worlds sets the worlds stepped together (a divisor of frames_per_batch)
    assert training.main([*run[:-1], str(tmp_path / "w2"), "--n-worlds", "2"]) == 0
    assert _strict((tmp_path / "w2" / "config.json").read_text())["hyperparameters"]["n_worlds"] == 2
    capsys.readouterr()
    refused = [
        (["--algo", "mappo", *flags], "--algo mappo trains on --backend torchrl"),
        (["--backend", "torchrl", "--algo", "sac", *flags], "--backend torchrl trains mappo or ippo"),
        (["--backend", "torchrl", "--num-env-runners", "2", *flags],
         "--num-env-runners has no effect with --backend torchrl"),
        (["--backend", "torchrl", "--n-worlds", "3", *flags, "--out", str(tmp_path / "w3")],
         "--n-worlds 3: must be a whole number >= 1 that divides frames_per_batch = 50"),
        (["--backend", "torchrl", "--resume", str(tmp_path / "r"), "--n-worlds", "2"],
         "--n-worlds cannot change in a resumed run"),
        (["--backend", "torchrl", "--resume", str(tmp_path / "r"), "--n-robots", "5"],
         "--n-robots cannot change in a resumed run"),
        (["--backend", "torchrl", "--resume", str(tmp_path / "r"), "--algo", "mappo"],
         "trained with --algo ippo, not mappo"),
        (["--backend", "torchrl", "--resume", str(tmp_path / "r"), "--timesteps", "100"],
         "pass a larger --timesteps"),
    ]
    for argv, message in refused:
        assert training.main(argv) == 2, argv
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, (argv, err)
    bad = tmp_path / "bad.yaml"
    bad.write_text("torque:\n  n_timesteps: 400\n  frames_per_batch: 0\n")
    assert training.main(["--backend", "torchrl", "--config", str(bad), "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err
    assert f"--config {bad}: frames_per_batch = 0" in err and not (tmp_path / "b").exists()
    bad.write_text("torque:\n  n_timesteps: 400\n  env: {black_death: false}\n")
    assert training.main(["--backend", "torchrl", "--config", str(bad), "--out", str(tmp_path / "b")]) == 2
    assert "env.black_death must be true" in capsys.readouterr().err and not (tmp_path / "b").exists()
