"""baselines.tune: the objective, and a tiny Optuna study from start to report."""

import json
import math

import numpy as np
import pytest

from baselines import protocol, tune
from baselines.reference import read_gains

optuna = pytest.importorskip("optuna")


def test_objective_value_is_the_documented_sum():
    m = {"edge_error_mean": [0.1, 0.3], "convergence_time": [5.0, math.nan], "collisions": [0.0, 2.0]}
    # seed 0: 0.1 + 0.1 * 5/10; seed 1: 0.3 + 0.1 * 1 (never settled) + 0.02 * 2
    assert tune.objective_value(m, 10.0) == pytest.approx(((0.1 + 0.05) + (0.3 + 0.1 + 0.04)) / 2)
    # with a leader: the followers' distance to it (the benchmark's primary outcome) and contacts
    m["leader_distance_mean"] = [1.5, 4.0]
    assert tune.objective_value(m, 10.0, "leader") == pytest.approx(((1.5 + 0.0) + (4.0 + 0.04)) / 2)


def test_a_leader_study_tunes_at_the_leader_speed_asked_for(tmp_path):
    argv = ["--scenario", "leader", "--leader-speed", "0.2", "--trials", "2", "--out", str(tmp_path),
            "--episode-seconds", "1.0", "--n-robots", "5", "--validation-seeds", "1", "--test-seeds", "1"]
    assert tune.main(argv) == 0
    res = json.loads((tmp_path / "best_gains.json").read_text())
    assert res["options"]["leader_speed"] == 0.2 and res["scenario"] == "leader"
    assert res["objective"].startswith("leader_distance_mean")
    value, metrics = tune.score(res["options"], res["gains"], res["validation_seeds"])
    want = np.mean(metrics["leader_distance_mean"]) + 0.02 * np.mean(metrics["collisions"])
    assert value == pytest.approx(want)
    assert value == pytest.approx(res["best_validation_objective"])
    # --leader-speed without a leader is refused
    assert tune.main(["--leader-speed", "0.2", "--out", str(tmp_path / "x"), "--trials", "1"]) == 2


def test_task_with_puts_gains_in_their_sections():
    t = tune.task_with({"scenario": "formation"}, {"k_dp": 1.5, "lam": 3.0, "k_d": 0.4})
    assert (t.config.dpd.k_dp, t.config.dpd.lam, t.config.pd.k_d) == (1.5, 3.0, 0.4)
    assert t.config.dpd.k_dd == 1.3  # untouched


@pytest.mark.slow
def test_a_tiny_study_reports_held_out_and_resumes_from_its_storage(tmp_path):
    argv = ["--trials", "3", "--out", str(tmp_path), "--episode-seconds", "1.5", "--n-robots", "6",
            "--validation-seeds", "2", "--test-seeds", "2", "--tune-pd"]
    assert tune.main(argv) == 0
    res = json.loads((tmp_path / "best_gains.json").read_text())
    assert (tmp_path / "study.db").exists() and (tmp_path / "history.png").exists()
    # picked on the validation split, reported on the test split
    assert res["validation_seeds"] == protocol.seeds("validation", 2)
    assert res["test_seeds"] == protocol.seeds("test", 2)
    # the paper's gains are the study's first trial, so the best can only be as good or better
    assert res["best_validation_objective"] <= res["paper_validation_objective"] + 1e-12
    assert set(res["gains"]) == {"k_dp", "k_dd", "lam", "k_p", "k_d"}
    assert res["gains"] == res["test"]["tuned"]["gains"]
    assert len(res["test"]["paper"]["metrics"]["edge_error_mean"]["values"]) == 2
    # the paired difference is tuned - paper on the test seeds
    t, p = (np.asarray(res["test"][w]["metrics"]["effort"]["values"]) for w in ("tuned", "paper"))
    assert res["paired_tuned_minus_paper"]["effort"]["value"] == pytest.approx(np.mean(t - p))
    # the file is what dpd_tuned reads
    assert read_gains(tmp_path / "best_gains.json")[0] == res["gains"]
    # a second run adds its trials to the same study (the storage several machines share)
    assert tune.main(argv) == 0
    assert json.loads((tmp_path / "best_gains.json").read_text())["trials"] == 6
    assert "paired Δ tuned − paper" in (tmp_path / "tuning.md").read_text()
