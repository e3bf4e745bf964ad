"""Training smoke test (CI-sized) and the loading/refusal rules of trained models."""

import json
import math

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import swarm_env as se  # noqa: E402
from baselines import compare, training  # noqa: E402
from baselines.evaluation import evaluate  # noqa: E402
from baselines.policies import load_policy  # noqa: E402
from baselines.reference import ReferencePolicy  # noqa: E402


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    out = tmp_path_factory.mktemp("train")
    rc = training.main(["--timesteps", "3000", "--n-worlds", "2", "--n-robots", "5",
                        "--episode-seconds", "0.5", "--seed", "1", "--checkpoint-every", "1000",
                        "--randomize-mass", "0.1", "--out", str(out)])
    assert rc == 0
    return out


@pytest.mark.slow
def test_train_writes_model_config_curve_and_checkpoints(trained):
    for name in ["model.zip", "config.json", "vecnormalize.pkl", "progress.json", "learning_curve.png"]:
        assert (trained / name).exists(), name
    assert list((trained / "checkpoints").glob("model_*_steps.zip"))
    cfg = json.loads((trained / "config.json").read_text())
    assert cfg["timesteps_done"] >= 3000 and cfg["env_options"]["randomize"] == {"mass": 0.1}
    rows = json.loads((trained / "progress.json").read_text())["training"]
    assert rows and all(math.isfinite(r["episode_return"]) for r in rows)


@pytest.mark.slow
def test_saved_model_loads_predicts_and_compares(trained, tmp_path):
    pol = load_policy(trained / "model.zip")
    obs = np.zeros((7, pol.meta["layout"]["size"]), dtype=np.float32)
    act, _ = pol.predict(obs)
    assert act.shape == (7, 2) and np.all(np.abs(act) <= 1)
    out = tmp_path / "cmp"
    assert compare.main(["--policies", "reference", str(trained / "model.zip"), "--seeds", "2",
                         "--episode-seconds", "1.0", "--out", str(out)]) == 0
    data = json.loads((out / "comparison.json").read_text())
    assert set(data["policies"]) == {"reference (paper's PD)", trained.name}
    for name, p in data["policies"].items():
        for key in ["tracking_rmse_speed", "tracking_rmse_angle", "effort", "edge_error_mean"]:
            assert all(math.isfinite(v) for v in p["metrics"][key]["values"]), (name, key)
    # consistent: the reference's numbers equal a direct evaluation on the same seeds and task
    task = se.make_task(**data["env_options"])
    direct = evaluate(ReferencePolicy(task), task, data["seeds"])
    np.testing.assert_allclose(data["policies"]["reference (paper's PD)"]["metrics"]["tracking_rmse_speed"]
                               ["values"], direct.metrics["tracking_rmse_speed"])
    for f in ["comparison.md", "metrics.png", "tracking_error.png", "formations.png"]:
        assert (out / f).exists()
    # a shared per-robot policy evaluates on a swarm of another size
    assert compare.main(["--policies", str(trained / "model.zip"), "--seeds", "1", "--n-robots", "9",
                         "--episode-seconds", "0.2", "--out", str(tmp_path / "big"), "--no-figures"]) == 0
    big = json.loads((tmp_path / "big" / "comparison.json").read_text())
    assert big["policies"][trained.name]["metrics"]["n_robots"]["values"] == [9.0]


@pytest.mark.slow
def test_wrong_layout_or_action_level_is_refused(trained):
    with pytest.raises(ValueError, match="action level"):
        load_policy(trained / "model.zip", se.make_task(action_level="velocity"))
    with pytest.raises(ValueError, match="layout"):
        load_policy(trained / "model.zip", se.make_task(k_nearest=3))
    with pytest.raises(FileNotFoundError):
        load_policy(trained / "missing.zip")


@pytest.mark.slow
def test_resume_continues_training(trained, tmp_path):
    before = json.loads((trained / "config.json").read_text())["timesteps_done"]
    rc = training.main(["--resume", str(trained / "model.zip"), "--timesteps", str(before + 1000),
                        "--n-worlds", "2", "--out", str(tmp_path)])
    assert rc == 0
    cfg = json.loads((tmp_path / "config.json").read_text())
    assert before + 1000 <= cfg["timesteps_done"] < before + 1000 + 2 * 5 * 2048


def test_train_help_explains_every_flag(capsys):
    with pytest.raises(SystemExit):
        training.build_parser().parse_args(["--help"])
    text = capsys.readouterr().out
    for flag in ["--algo", "--action-level", "--timesteps", "--n-worlds", "--n-robots", "--seed", "--config",
                 "--out", "--resume", "--progress-bar", "--tensorboard", "--randomize-mass", "--range-noise"]:
        assert flag in text


def test_shipped_configs_load_for_both_algorithms_and_levels():
    for algo in ["ppo", "sac"]:
        for level in ["torque", "velocity"]:
            cfg = training.load_config(algo, level)
            kw = training.algo_kwargs(cfg, algo)
            assert isinstance(kw.get("policy_kwargs", {}), dict)
            assert cfg["n_timesteps"] > 0
    with pytest.raises(ValueError, match="section"):
        training.load_config("ppo", "flying")


@pytest.mark.slow
def test_sac_progress_bar_and_tensorboard_paths_run(tmp_path):
    pytest.importorskip("tensorboard")
    pytest.importorskip("rich")
    rc = training.main(["--algo", "sac", "--timesteps", "300", "--n-worlds", "1", "--n-robots", "3",
                        "--episode-seconds", "0.1", "--progress-bar", "--tensorboard",
                        "--out", str(tmp_path)])
    assert rc == 0
    pol = load_policy(tmp_path / "model.zip")
    assert pol.meta["algo"] == "sac"
    assert any((tmp_path / "tb").rglob("events.out.tfevents.*"))


@pytest.mark.slow
def test_interrupt_saves_a_checkpoint(tmp_path, monkeypatch):
    """Ctrl-C during learn() saves interrupted.zip and returns 130."""
    from stable_baselines3 import PPO

    def interrupted_learn(self, *args, **kwargs):
        self.num_timesteps = 123
        raise KeyboardInterrupt

    monkeypatch.setattr(PPO, "learn", interrupted_learn)
    rc = training.main(["--timesteps", "1000", "--n-worlds", "1", "--n-robots", "3", "--out", str(tmp_path)])
    assert rc == 130
    assert (tmp_path / "interrupted.zip").exists()
    assert json.loads((tmp_path / "config.json").read_text())["interrupted"] is True


@pytest.mark.slow
def test_velocity_level_trains_and_loads(tmp_path):
    rc = training.main(["--action-level", "velocity", "--timesteps", "1500", "--n-worlds", "1",
                        "--n-robots", "4", "--episode-seconds", "0.3", "--out", str(tmp_path)])
    assert rc == 0
    residual = training.load_config("ppo", "velocity")["env"].get("residual", False)  # the shipped recipe's
    task = se.make_task(action_level="velocity", n_robots=4, residual=residual)
    pol = load_policy(tmp_path / "model.zip", task)
    assert pol.action_level == "velocity"


# ------------------------------------------------------------------ the new scenarios
def test_robot_count_and_failure_rate_parse_and_refuse_bad_values():
    import argparse

    from baselines._cli import failure_rate, robot_count

    assert robot_count("12") == 12 and robot_count("3:8") == (3, 8) and robot_count("5:5") == (5, 5)
    for bad in ["0", "-1", "5:3", "a", "3:", ":4", "1:2:3", "2.5", "0:4", "1:200000", ""]:
        with pytest.raises(argparse.ArgumentTypeError, match="LO:HI"):
            robot_count(bad)
    assert failure_rate("0") == 0.0 and failure_rate("2.5") == 2.5
    for bad in ["-1", "nan", "inf", "1e5", "x"]:
        with pytest.raises(argparse.ArgumentTypeError, match="robots per minute"):
            failure_rate(bad)


@pytest.mark.parametrize("flags, name", [
    (["--n-robots", "5:3"], "--n-robots"),
    (["--n-robots", "0:4"], "--n-robots"),
    (["--n-robots", "x"], "--n-robots"),
    (["--failure-rate", "-1"], "--failure-rate"),
    (["--failure-rate", "nan"], "--failure-rate"),
    (["--failure-rate", "20000"], "--failure-rate"),
])
def test_train_and_compare_refuse_bad_sizes_and_rates_naming_the_flag(tmp_path, capsys, flags, name):
    out = tmp_path / "never"
    for main in (training.main, compare.main):
        with pytest.raises(SystemExit) as exc:
            main([*flags, "--out", str(out)])
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert f"argument {name}" in err and "Traceback" not in err
        assert not out.exists()


def test_a_size_the_scenario_refuses_is_one_line(tmp_path, capsys):
    out = tmp_path / "never"
    assert training.main(["--scenario", "leader", "--n-robots", "1:4", "--timesteps", "10",
                          "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "n_robots" in err and "Traceback" not in err and err.count("\n") == 1, err
    assert compare.main(["--scenario", "leader", "--n-robots", "1", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "n_robots" in err and err.count("\n") == 1, err
    assert not out.exists()


def test_scenario_flags_become_env_options_and_pick_the_scenario_config():
    parser = training.build_parser()
    args = parser.parse_args(["--scenario", "obstacles", "--n-robots", "4:9", "--failure-rate", "2",
                              "--action-level", "velocity"])
    opts = training.env_options_from_args(args, {"episode_seconds": 5.0})
    assert opts == {"episode_seconds": 5.0, "action_level": "velocity", "scenario": "obstacles",
                    "n_robots": [4, 9], "failure_rate": 2.0}
    task = se.make_task(**opts)
    assert (task.n_min, task.config.n, task.scenario.failure_rate) == (4, 9, 2.0)
    # the scenarios' own recipes at the velocity level; the tracker's at the torque level
    for scenario in ("obstacles", "leader"):
        path = training.default_config("ppo", "velocity", scenario)
        assert path.name == f"ppo_{scenario}.yaml"
        cfg = training.load_config("ppo", "velocity", scenario=scenario)
        assert cfg["env"]["scenario"] == scenario and cfg["n_timesteps"] > 0
        assert isinstance(training.algo_kwargs(cfg, "ppo").get("policy_kwargs", {}), dict)
        se.make_task(**cfg["env"], action_level="velocity")  # the shipped env options are valid
        assert training.default_config("ppo", "torque", scenario).name == "ppo.yaml"
    assert training.default_config("sac", "velocity", "leader").name == "sac.yaml"
    assert training.default_config("ppo", "velocity").name == "ppo.yaml"
    assert {"n_robots", "failure_rate", "scenario"} <= set(training.RESUME_FIXED)


def _train_and_compare(tmp_path, train_flags, compare_flags=()):
    """A few hundred robot-steps of training, then the model against the reference through
    baselines.compare on the model's own environment; returns the run's config and the
    comparison's JSON."""
    out = tmp_path / "run"
    assert training.main([*train_flags, "--n-worlds", "2", "--seed", "2", "--torch-threads", "1",
                          "--out", str(out)]) == 0
    cfg = json.loads((out / "config.json").read_text())
    rows = json.loads((out / "progress.json").read_text())["training"]
    assert rows and all(math.isfinite(r["episode_return"]) for r in rows)
    assert (out / "learning_curve.png").exists()
    cmp = tmp_path / "cmp"
    assert compare.main(["--policies", "reference", str(out), "--seeds", "2", "--out", str(cmp),
                         *compare_flags]) == 0
    data = json.loads((cmp / "comparison.json").read_text())
    assert data["env_options"]["scenario"] == cfg["env_options"]["scenario"]
    stage = "DPD" if cfg["action_level"] == "velocity" else "PD"
    assert set(data["policies"]) == {f"reference (paper's {stage})", "run"}
    return cfg, data, (cmp / "comparison.md").read_text()


@pytest.mark.slow
def test_obstacles_trains_at_the_velocity_level_and_compares_on_its_outcomes(tmp_path):
    cfg, data, md = _train_and_compare(
        tmp_path, ["--scenario", "obstacles", "--action-level", "velocity", "--timesteps", "600",
                   "--n-robots", "4", "--episode-seconds", "1.0"], ["--no-figures"])
    assert cfg["config_file"].endswith("ppo_obstacles.yaml") and cfg["env_options"]["policy_period"] == 0.1
    for p in data["policies"].values():
        m = p["metrics"]
        assert all(0.0 <= v <= 1.0 for v in m["goal_reached_fraction"]["values"])
        assert all(v >= 0 for v in m["obstacle_contacts"]["values"] + m["obstacle_clearance_min"]["values"])
        assert len(m["arrival_time"]["values"]) == 2  # null: nobody arrived in 1 s
    # outcome-led: the scenario's own outcomes before the lattice and the diagnostics
    assert md.index("**Outcomes**") < md.index("robots in the goal") < md.index("obstacle contacts") \
        < md.index("edges within 10 %") < md.index("**Diagnostics**") < md.index("tracking RMSE")


@pytest.mark.slow
def test_leader_trains_at_the_torque_level_and_compares_with_figures(tmp_path):
    pytest.importorskip("matplotlib")
    cfg, data, md = _train_and_compare(
        tmp_path, ["--scenario", "leader", "--timesteps", "600", "--n-robots", "5",
                   "--episode-seconds", "0.5"], ["--episode-seconds", "1.0"])
    assert cfg["action_level"] == "torque" and cfg["config_file"].endswith("ppo.yaml")
    for p in data["policies"].values():
        m = p["metrics"]
        assert all(math.isfinite(v) for k in ("leader_distance", "leader_distance_mean", "robots_lost",
                                              "edge_fraction_within_10pct") for v in m[k]["values"])
        assert all(0 <= v <= 4 for v in m["robots_lost"]["values"])  # of the 4 followers
    assert md.index("followers' centroid to the leader") < md.index("followers lost") \
        < md.index("**Diagnostics**")
    for f in ("metrics.png", "formations.png", "tracking_error.png"):
        assert (tmp_path / "cmp" / f).exists()


@pytest.mark.slow
def test_drawn_sizes_and_failures_train_resume_and_compare(tmp_path, capsys):
    cfg, data, md = _train_and_compare(
        tmp_path, ["--scenario", "leader", "--action-level", "velocity", "--timesteps", "800",
                   "--n-robots", "3:6", "--failure-rate", "120", "--episode-seconds", "1.0"],
        ["--no-figures", "--seeds", "4"])
    assert cfg["env_options"]["n_robots"] == [3, 6] and cfg["env_options"]["failure_rate"] == 120.0
    assert data["env_options"]["n_robots"] == [3, 6] and data["env_options"]["failure_rate"] == 120.0
    for p in data["policies"].values():
        m = p["metrics"]
        drawn, active, stopped = (m[k]["values"] for k in ("n_robots", "robots_active", "robots_stopped"))
        assert all(3 <= n <= 6 for n in drawn)
        # the leader is one of the robots drawn; every follower is active or stopped
        assert [a + s for a, s in zip(active, stopped, strict=True)] == [n - 1 for n in drawn]
        assert all(math.isfinite(v) for v in m["edge_fraction_within_10pct"]["values"])
    # failures and sizes are drawn from each seed's generator: the same for every policy
    ref, run = data["policies"].values()
    assert ref["metrics"]["n_robots"]["values"] == run["metrics"]["n_robots"]["values"]
    assert "robots stopped (failures)" in md and "members active at the end" in md
    # resuming cannot change them
    capsys.readouterr()
    for extra in (["--failure-rate", "1"], ["--n-robots", "3:7"]):
        assert training.main(["--resume", str(tmp_path / "run"), "--timesteps", "5000", *extra]) == 2
        err = capsys.readouterr().err
        assert extra[0] in err and "cannot change in a resumed run" in err and err.count("\n") == 1, err
    assert training.main(["--resume", str(tmp_path / "run"), "--timesteps", "1600", "--n-worlds", "2",
                          "--out", str(tmp_path / "more")]) == 0
    more = json.loads((tmp_path / "more" / "config.json").read_text())
    assert more["env_options"] == cfg["env_options"] and more["timesteps_done"] >= 1600
