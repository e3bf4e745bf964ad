"""The Ray RLlib backend: a tiny PPO run on the new API stack, its checkpoint as a policy,
resuming, SIGTERM, and ``baselines.compare`` on the checkpoint.

Ray pins gymnasium, so these tests live outside ``tests/`` and run in a venv of their own:
``make test-rllib`` (``.venv-rllib``). About two minutes on 2 cores.
"""

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("ray.rllib")
# RLlib re-registers its vector env with gymnasium each time an Algorithm is built in a process
pytestmark = pytest.mark.filterwarnings("ignore:.*Overriding environment rllib-multi-agent-env-v0")

import swarm_env as se  # noqa: E402
from baselines import rllib_backend as rb  # noqa: E402
from baselines import training  # noqa: E402
from baselines.evaluation import evaluate  # noqa: E402
from baselines.policies import layout_of  # noqa: E402
from baselines.reference import ReferencePolicy  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
# 800 robot-steps per PPO update: one 2 s episode of 4 robots (200 control periods)
TINY = """\
rllib:
  n_timesteps: 3200
  env: {}
  num_envs_per_env_runner: 1
  metrics_num_episodes_for_smoothing: 4
  model: {fcnet_hiddens: [32, 32], fcnet_activation: tanh, vf_share_layers: false}
  training: {train_batch_size_per_learner: 800, minibatch_size: 400, num_epochs: 2, lr: 1.0e-3,
             gamma: 0.95, lambda_: 0.9, vf_clip_param: 1.0e+6, use_kl_loss: false}
"""
ENV_FLAGS = ["--n-robots", "4", "--episode-seconds", "2"]
REFERENCE = "reference (paper's PD)"


def _tiny_config(directory: Path) -> Path:
    path = directory / "tiny.yaml"
    path.write_text(TINY)
    return path


def _rows(out: Path) -> list[dict]:
    return json.loads((out / "progress.json").read_text())


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("rllib")
    out = root / "run"
    t0 = time.time()
    rc = training.main(["--backend", "rllib", "--config", str(_tiny_config(root)), *ENV_FLAGS,
                        "--timesteps", "3200", "--checkpoint-every", "1600", "--seed", "3",
                        "--num-env-runners", "0", "--out", str(out)])
    sys.stderr.write(f"tiny RLlib training: {time.time() - t0:.1f} s\n")
    assert rc == 0
    return out


def test_training_writes_checkpoints_with_meta(run):
    ckpt = run / "checkpoint"
    assert rb.is_rllib_checkpoint(ckpt)
    meta = rb.read_meta(ckpt)
    assert meta["algo"] == "rllib_ppo" and meta["seed"] == 3 and meta["action_level"] == "torque"
    assert meta["env_options"] == {"action_level": "torque", "n_robots": 4, "episode_seconds": 2.0}
    assert meta["layout"] == layout_of(se.make_task(**meta["env_options"]))
    assert meta["timesteps_done"] == 3200 and meta["interrupted"] is False
    # a checkpoint every 1600 robot-steps, each with the count it was taken at
    steps = sorted(p.name for p in (run / "checkpoints").iterdir())
    assert steps == ["step_000000001600", "step_000000003200"]
    assert rb.read_meta(run / "checkpoints" / steps[0])["timesteps_done"] == 1600
    assert (ckpt / "learner_group" / "learner" / "rl_module" / "shared").is_dir()
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["timesteps_done"] == 3200 and cfg["hyperparameters"]["training"]["minibatch_size"] == 400
    assert set(cfg["reference_scores"]) >= {"tracking_rmse_speed"}
    rows = _rows(run)
    assert [r["iteration"] for r in rows] == [1, 2, 3, 4]
    assert [r["timesteps"] for r in rows] == [800, 1600, 2400, 3200]
    # our robot-step count agrees with RLlib's own
    assert [r["rllib_agent_steps_lifetime"] for r in rows] == [800, 1600, 2400, 3200]
    assert all(math.isfinite(r["episode_return"]) and r["episode_return"] < 0 for r in rows)
    assert all(math.isfinite(r["tracking_rmse_speed"]) for r in rows)
    assert (run / "learning_curve.png").stat().st_size > 0
    # no temporary directories or files left behind by the atomic saves
    assert not [p for p in run.rglob(".*") if p.name.endswith((".tmp", ".old"))]


def test_checkpoint_loads_as_a_deterministic_policy(run):
    import torch
    from ray.rllib.core.columns import Columns
    from ray.rllib.core.rl_module.rl_module import RLModule

    meta = rb.read_meta(run / "checkpoint")
    task = se.make_task(**meta["env_options"])
    pol = rb.load_rllib_policy(run / "checkpoint", task)
    assert pol.name == "run" and pol.action_level == "torque" and pol.meta["timesteps_done"] == 3200
    env = se.parallel_env(**meta["env_options"])
    obs_dict, _ = env.reset(seed=5)
    obs = np.stack(list(obs_dict.values()) + [env.observation_space("robot_0").sample() for _ in range(3)])
    act, state = pol.predict(obs)
    assert state is None and act.shape == (7, 2) and act.dtype == np.float32
    assert np.all(np.isfinite(act)) and np.all(np.abs(act) <= 1)
    np.testing.assert_array_equal(pol.predict(obs)[0], act)
    # the same network as RLlib's own loader (which unpickles the module's class) gives; the
    # deterministic action is the mean of its Gaussian (first half of its inputs), clipped
    theirs = RLModule.from_checkpoint(run.joinpath("checkpoint", *rb.MODULE_SUBDIR))
    with torch.no_grad():
        out = theirs.forward_inference({Columns.OBS: torch.from_numpy(obs)})
    mean = out[Columns.ACTION_DIST_INPUTS].numpy()[:, :2]
    np.testing.assert_allclose(act, np.clip(mean, -1, 1), rtol=1e-5, atol=1e-6)
    assert pol.predict(obs[0])[0].shape == (2,)
    acts = pol(obs_dict)
    assert set(acts) == set(obs_dict) and acts["robot_0"].shape == (2,)
    # trained weights are loaded: the earlier checkpoint acts differently
    early = rb.load_rllib_policy(run / "checkpoints" / "step_000000001600")
    assert early.name == "step_000000001600"
    assert not np.allclose(early.predict(obs)[0], act)
    # a task the module was not trained for is refused
    with pytest.raises(ValueError, match="action level"):
        rb.load_rllib_policy(run / "checkpoint", se.make_task(**{**meta["env_options"],
                                                                  "action_level": "velocity"}))
    with pytest.raises(ValueError, match="observation layout"):
        rb.load_rllib_policy(run / "checkpoint", se.make_task(**{**meta["env_options"], "k_nearest": 3}))


class _Boom:
    def __reduce__(self):
        return (os.system, ("touch pwned",))


def test_loading_runs_no_code_from_the_checkpoint(run, tmp_path, monkeypatch):
    import pickle

    monkeypatch.chdir(tmp_path)
    bad = tmp_path / "bad"
    shutil.copytree(run / "checkpoint", bad)
    state_file = bad / "learner_group" / "learner" / "rl_module" / "shared" / "module_state.pkl"
    state_file.write_bytes(pickle.dumps({"w": _Boom()}))
    with pytest.raises(ValueError, match="refusing to unpickle"):
        rb.load_rllib_policy(bad)
    assert not (tmp_path / "pwned").exists()
    # weights that do not fit the network the metadata describes are refused
    odd = tmp_path / "odd"
    shutil.copytree(run / "checkpoint", odd)
    meta = json.loads((odd / rb.META_FILE).read_text())
    meta["hyperparameters"]["model"]["fcnet_hiddens"] = [16, 16]
    (odd / rb.META_FILE).write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="do not fit"):
        rb.load_rllib_policy(odd)


def test_is_rllib_checkpoint_rejects_other_directories(run, tmp_path):
    assert not rb.is_rllib_checkpoint(run)
    assert not rb.is_rllib_checkpoint(run / "checkpoints")
    assert not rb.is_rllib_checkpoint(run / "config.json")
    fake = tmp_path / "fake"
    shutil.copytree(run / "checkpoint", fake)
    meta = json.loads((fake / rb.META_FILE).read_text())
    (fake / rb.META_FILE).write_text(json.dumps({**meta, "algo": "sb3_ppo"}))
    assert not rb.is_rllib_checkpoint(fake)
    with pytest.raises(ValueError, match="algo"):
        rb.load_rllib_policy(fake)
    # a run directory resolves to its newest checkpoint
    assert rb.resolve_checkpoint(run) == run / "checkpoint"
    partial = tmp_path / "partial"
    shutil.copytree(run, partial, ignore=shutil.ignore_patterns("checkpoint"))
    assert rb.resolve_checkpoint(partial) == partial / "checkpoints" / "step_000000003200"


def test_resume_continues_the_count_and_the_curve(run, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(run, out)
    before = _rows(out)
    # --resume takes a run directory, trains to the whole run's --timesteps, writes back into it
    rc = training.main(["--backend", "rllib", "--resume", str(out), "--timesteps", "4800"])
    assert rc == 0
    meta = rb.read_meta(out / "checkpoint")
    assert meta["timesteps_done"] == 4800 > 3200
    assert meta["env_options"] == rb.read_meta(run / "checkpoint")["env_options"] and meta["seed"] == 3
    assert meta["hyperparameters"] == rb.read_meta(run / "checkpoint")["hyperparameters"]
    assert len(meta["commands"]) == 2 and "--resume" in meta["commands"][1]
    rows = _rows(out)
    assert rows[:len(before)] == before and len(rows) == len(before) + 2
    assert [r["iteration"] for r in rows[len(before):]] == [5, 6]
    # RLlib's own lifetime counter went on from 3200: the algorithm state was restored
    assert rows[-1]["rllib_agent_steps_lifetime"] == 4800
    assert (out / "checkpoints" / "step_000000004800").is_dir()
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["resumed_from"] == str((out / "checkpoint").resolve()) and cfg["timesteps_done"] == 4800


@pytest.mark.parametrize("flags, message", [
    (["--n-robots", "4"], "--n-robots cannot change in a resumed run"),  # even when it agrees
    (["--action-level", "velocity"], "--action-level cannot change"),
    (["--randomize-mass", "0.2", "--config", "x.yaml"], "--config, --randomize-mass cannot change"),
    (["--timesteps", "3200"], "pass a larger --timesteps"),
    (["--algo", "sac"], "trains PPO only"),
])
def test_resume_refuses_what_the_checkpoint_fixes(run, tmp_path, capsys, flags, message):
    rc = training.main(["--backend", "rllib", "--resume", str(run / "checkpoint"), *flags,
                        "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert rc == 2 and message in err and err.count("\n") == 1 and err.startswith("train.py: error:")
    assert not (tmp_path / "r").exists()
    assert rb.read_meta(run / "checkpoint")["timesteps_done"] == 3200


def test_resume_refuses_what_is_not_a_checkpoint(run, tmp_path, capsys):
    rc = training.main(["--backend", "rllib", "--resume", str(run / "checkpoints"),
                        "--out", str(tmp_path / "r")])
    assert rc == 2 and "not a checkpoint written by train.py --backend rllib" in capsys.readouterr().err


@pytest.mark.parametrize("section, message", [
    ("{n_timesteps: 10, training: {lrr: 0.1}}", "unknown training key(s) ['lrr']"),
    ("{n_timesteps: 10, model: {hidden: [8]}}", "unknown model key(s) ['hidden']"),
    ("{n_timesteps: 10, training: {vf_clip_param: 1.0e6}}", "is a string; write !!float"),
    ("{n_timesteps: 10, n_worlds: 2}", "unknown key(s) ['n_worlds']"),
    ("{env: {}}", "n_timesteps = None"),
])
def test_a_bad_config_is_refused_in_one_line(tmp_path, capsys, section, message):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(f"rllib: {section}\n")
    rc = training.main(["--backend", "rllib", "--config", str(cfg), "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert rc == 2 and message in err and err.count("\n") == 1
    assert not (tmp_path / "r").exists()


def test_missing_ray_gives_the_install_command(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)
    assert training.main(["--backend", "rllib", "--out", str(tmp_path / "r")]) == 2
    assert "pip install -e '.[rllib]'" in capsys.readouterr().err
    with pytest.raises(ImportError, match=r"pip install -e '\.\[rllib\]'"):
        rb._require_ray()


def test_sigterm_saves_a_checkpoint_and_exits_143(tmp_path):
    out = tmp_path / "run"
    cmd = [sys.executable, "train.py", "--backend", "rllib", "--config", str(_tiny_config(tmp_path)),
           *ENV_FLAGS, "--timesteps", "1e6", "--out", str(out)]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.time() + 180
        while not (out / "progress.json").exists():  # after the first iteration
            assert proc.poll() is None, proc.communicate()[0][-3000:]
            assert time.time() < deadline, "no iteration within 180 s"
            time.sleep(0.2)
        proc.send_signal(signal.SIGTERM)
        log, _ = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 128 + signal.SIGTERM, log[-3000:]
    assert "SIGTERM" in log
    meta = rb.read_meta(out / "checkpoint")
    assert meta["interrupted"] is True and 800 <= meta["timesteps_done"] < 1_000_000
    assert (out / "checkpoints" / f"step_{meta['timesteps_done']:012d}").is_dir()
    assert json.loads((out / "config.json").read_text())["interrupted"] is True


def test_compare_runs_the_checkpoint_on_the_same_seeded_swarms(run, tmp_path):
    out = tmp_path / "cmp"
    cmd = [sys.executable, "-m", "baselines.compare", "--policies", "reference", str(run / "checkpoint"),
           "--seeds", "2", "--episode-seconds", "2", "--no-figures", "--out", str(out)]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    res = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300, env=env)
    assert res.returncode == 0, res.stderr[-3000:]
    data = json.loads((out / "comparison.json").read_text())
    assert set(data["policies"]) == {REFERENCE, "run"}
    assert data["policies"]["run"]["spec"] == str(run / "checkpoint")
    # the environment is the one the checkpoint was trained on
    assert data["env_options"] == rb.read_meta(run / "checkpoint")["env_options"]
    assert data["seeds"] == [1000, 1001]
    task = se.make_task(**data["env_options"])
    for name, pol in [(REFERENCE, ReferencePolicy(task)), ("run", rb.load_rllib_policy(run / "checkpoint"))]:
        direct = evaluate(pol, task, data["seeds"])
        for key in ("tracking_rmse_speed", "effort", "edge_error_mean"):
            got = data["policies"][name]["metrics"][key]["values"]
            assert all(math.isfinite(v) for v in got), (name, key)
            np.testing.assert_allclose(got, direct.metrics[key], rtol=1e-6, err_msg=f"{name} {key}")
    # the two policies are not the same controller
    assert (data["policies"]["run"]["metrics"]["tracking_rmse_speed"]["values"]
            != data["policies"][REFERENCE]["metrics"]["tracking_rmse_speed"]["values"])


def test_drawn_sizes_failures_and_a_leader_train_on_rllib(tmp_path):
    """RLlib's PettingZoo wrapper takes its agents from one reset; ours declares every
    possible agent, so a size drawn per reset, failures and a leader (not an agent) train."""
    for flags in (["--n-robots", "3:6", "--failure-rate", "600"],
                  ["--scenario", "leader", "--n-robots", "4"]):
        out = tmp_path / flags[1].replace(":", "_")
        rc = training.main(["--backend", "rllib", "--config", str(_tiny_config(tmp_path)), *flags,
                            "--episode-seconds", "0.5", "--timesteps", "800", "--num-env-runners", "0",
                            "--out", str(out)])
        assert rc == 0, flags
        meta = rb.read_meta(out / "checkpoint")
        task = se.make_task(**meta["env_options"])
        pol = rb.load_rllib_policy(out / "checkpoint")
        res = evaluate(pol, task, [5, 6])
        assert all(math.isfinite(v) for v in res.metrics["effort"])


def test_env_runners_fit_their_threads_to_their_cpu_share():
    """A remote env runner (1 CPU, RLlib's default) caps the kernel's threads and torch's at
    one; the driver's own env is left alone."""
    import ray

    from swarm_env import threads

    ray.init(num_cpus=2, include_dashboard=False, ignore_reinit_error=True, log_to_driver=False)
    try:
        cfg = rb.build_ppo_config(rb.load_rllib_config(None), {"n_robots": 4, "episode_seconds": 2.0}, seed=0,
                                  num_env_runners=1, num_envs_per_env_runner=1)
        algo = cfg.build_algo()
        try:
            def probe(runner):
                import torch

                from swarm_env import threads as t

                return t.max_threads(), torch.get_num_threads(), rb.runner_cpus()

            remote = algo.env_runner_group.foreach_env_runner(probe, local_env_runner=False)
            assert remote == [(1, 1, 1)]
            assert rb.runner_cpus() is None  # the driver is no env runner
            assert threads.max_threads() == __import__("numba").get_num_threads()
        finally:
            algo.stop()
    finally:
        ray.shutdown()


def test_black_death_keeps_every_robot_an_agent_of_rllib_and_trains():
    """``black_death=True`` through RLlib's wrapper (the env option travels in ``env_config``):
    every possible agent observes at every step, masked robots observe zeros and earn 0 (their
    ``active`` info is 0), episodes end for all at once, and PPO trains on it."""
    options = {"n_robots": [3, 6], "failure_rate": 600.0, "episode_seconds": 0.2, "black_death": True}
    env = rb.make_env(options)
    obs, infos = env.reset(seed=1)
    agents = [f"robot_{i}" for i in range(6)]
    masked_seen, ends = 0, []
    for t in range(45):
        before = {a: infos[a]["active"] == 0.0 for a in agents}
        obs, rew, term, trunc, infos = env.step({a: np.zeros(2, np.float32) for a in agents})
        assert set(obs) == set(rew) == set(agents)
        for a in agents:
            if before[a]:
                masked_seen += 1
                assert rew[a] == 0.0
            if infos[a]["active"] == 0.0 and not before[a]:
                continue  # failed in this step: its last observation is its real one
            assert (infos[a]["active"] == 1.0) or not obs[a].any()
        if trunc["__all__"] or term["__all__"]:
            ends.append(t)
            obs, infos = env.reset()
    assert ends == [19, 39] and masked_seen > 0
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=1, include_dashboard=False, ignore_reinit_error=True, log_to_driver=False)
    try:
        cfg = rb.load_rllib_config(None)
        cfg["training"] = {**cfg["training"], "train_batch_size_per_learner": 240, "minibatch_size": 120,
                           "num_epochs": 1}
        algo = rb.build_ppo_config(cfg, options, seed=0, num_env_runners=0,
                                   num_envs_per_env_runner=1).build_algo()
        try:
            er = algo.train()["env_runners"]
            assert er["num_env_steps_sampled"] * 6 >= 240 and er["num_episodes"] >= 1
        finally:
            algo.stop()
    finally:
        ray.shutdown()
