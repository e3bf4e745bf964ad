"""The regime study and the trackers' tuning: their numbers against independent computations."""

import json

import numpy as np
import pytest
from scipy import stats as sps

from baselines import regimes
from baselines.evaluation import evaluate
from baselines.protocol import seeds
from baselines.reference import TrackerPolicy, analytic_policy
from swarm_env.config import make_task

SEEDS = seeds("validation", 3)
T = 2.0


@pytest.fixture(scope="module")
def report():
    return regimes.study(["slippery"], ["reference", "computed_torque"], SEEDS, episode_seconds=T)


def test_study_outcomes_are_the_evaluations_and_never_counts_as_the_horizon(report):
    task = make_task(**regimes.regime_options("slippery", episode_seconds=T))
    m = evaluate(analytic_policy("computed_torque", task), task, SEEDS).metrics
    per = report["regimes"]["slippery"]["per_seed"]["computed_torque"]
    np.testing.assert_array_equal(per["tracking_rmse_speed"], m["tracking_rmse_speed"])
    t = np.asarray(m["convergence_time"], dtype=float)
    np.testing.assert_array_equal(per["settle_time_restricted"], np.where(np.isnan(t), T, np.minimum(t, T)))
    settled = report["regimes"]["slippery"]["trackers"]["computed_torque"]["settled"]
    assert settled["value"] == pytest.approx(np.isfinite(t).mean())
    assert 0.0 <= settled["lo"] <= settled["hi"] <= 1.0


def test_rank_correlation_is_spearman_over_trackers_and_seeds(report):
    r = report["regimes"]["slippery"]
    err = np.concatenate([r["per_seed"][k]["tracking_rmse_speed"] for k in ("reference", "computed_torque")])
    slip = np.concatenate([r["per_seed"][k]["slip_fraction"] for k in ("reference", "computed_torque")])
    want = sps.spearmanr(err, slip)
    assert r["rank_correlation"]["slip_fraction"]["rho"] == pytest.approx(want.statistic)
    assert r["rank_correlation"]["slip_fraction"]["p"] == pytest.approx(want.pvalue)
    assert "| computed_torque |" in regimes.markdown(report)


def test_within_seed_correlation_averages_per_seed_spearman_and_ignores_seed_difficulty():
    rng = np.random.default_rng(0)
    hard = rng.uniform(0, 10, 12)  # seeds differ a lot; within a seed the tracker order is random
    per = {f"t{k}": {"tracking_rmse_speed": hard + rng.normal(0, 0.1, 12),
                     "settle_time_restricted": hard + rng.normal(0, 0.1, 12)} for k in range(4)}
    for o in per.values():
        for name in regimes.OUTCOMES[2:]:
            o[name] = rng.normal(size=12)
    rc = regimes.rank_correlations(per)["settle_time_restricted"]
    assert rc["rho"] > 0.9 and rc["p"] < 1e-6  # pooled: fooled by the seeds
    E = np.array([per[k]["tracking_rmse_speed"] for k in per])
    V = np.array([per[k]["settle_time_restricted"] for k in per])
    want = np.mean([sps.spearmanr(E[:, s], V[:, s]).statistic for s in range(12)])
    assert rc["rho_within"] == pytest.approx(want) and rc["n_within"] == 12
    assert abs(rc["rho_within"]) < 0.5 and rc["p_within"] > 0.01


def test_tune_starts_at_the_defaults_and_writes_gains_the_policies_load(tmp_path):
    out = regimes.tune("slippery", ["sliding_mode"], SEEDS[:2], trials=1, episode_seconds=T)
    r = out["trackers"]["sliding_mode"]
    task = make_task(**regimes.regime_options("slippery", episode_seconds=T))
    assert r["gains"] == pytest.approx(TrackerPolicy.default_gains(task, "sliding_mode"))
    m = evaluate(TrackerPolicy(task, "sliding_mode"), task, SEEDS[:2]).metrics
    assert r["objective"] == pytest.approx(regimes.objective(regimes._outcomes(m, T)))
    f = tmp_path / "tracker_gains.json"
    f.write_text(json.dumps(out))
    pol = analytic_policy(f"sliding_mode@{f}", task)
    assert pol.gains == pytest.approx(r["gains"]) and pol.name == "sliding_mode (tuned)"
    with pytest.raises(ValueError, match="no such gains file"):
        analytic_policy(f"sliding_mode@{tmp_path / 'none.json'}", task)
    with pytest.raises(ValueError, match="gains for 'pd_ff'"):
        analytic_policy(f"pd_ff@{f}", task)


def test_bad_inputs_are_refused(tmp_path):
    with pytest.raises(ValueError, match="regime must be one of"):
        regimes.regime_options("icy")
    with pytest.raises(SystemExit):
        regimes.main(["tune", "--split", "test", "--out", str(tmp_path)])
    task = make_task()
    with pytest.raises(ValueError, match="takes the gains"):
        TrackerPolicy(task, "sliding_mode", k_p=3.0)
    with pytest.raises(ValueError, match="finite number > 0"):
        TrackerPolicy(task, "computed_torque", k_p=-1.0)
