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
    rows = json.loads((trained / "progress.json").read_text())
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
    pol = load_policy(tmp_path / "model.zip", se.make_task(action_level="velocity", n_robots=4))
    assert pol.action_level == "velocity"
