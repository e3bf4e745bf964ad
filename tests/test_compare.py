"""baselines.compare with the analytic policies: outcome-led tables and valid JSON."""

import json
from pathlib import Path

import pytest

import swarm_env as se
from baselines import compare


@pytest.mark.slow
def test_compare_analytic_policies_writes_valid_json_and_leads_with_outcomes(tmp_path, capsys):
    out = tmp_path / "cmp"
    pytest.importorskip("matplotlib")
    rc = compare.main(["--policies", "reference", "pd_ff", "computed_torque", "zero", "--seeds", "2",
                       "--episode-seconds", "1.0", "--n-robots", "6", "--out", str(out)])
    assert rc == 0
    printed = capsys.readouterr().out
    for name in ("comparison.json", "comparison.md", "metrics.png", "tracking_error.png", "formations.png"):
        assert (out / name).exists() and str(out / name) in printed

    def no_constants(c):
        raise AssertionError(f"{c} in comparison.json")

    data = json.loads((out / "comparison.json").read_text(), parse_constant=no_constants)
    assert list(data["policies"]) == ["reference (paper's PD)", "pd_ff", "computed_torque", "zero"]
    zero = data["policies"]["zero"]["metrics"]
    # the do-nothing floor never settles: a censored median of "never" (null), settled on 0 of 2
    # seeds, and a restricted mean of the horizon, never a mean of the seeds that settled
    settle = zero["convergence_time"]
    assert settle["values"] == [None, None] and settle["value"] is None and settle["n"] == 2
    assert settle["reached"]["value"] == 0.0 and 0.0 < settle["reached"]["hi"] < 1.0
    assert settle["mean"] == pytest.approx(1.0) and settle["statistic"] == "censored median"
    # counts and fractions: intervals inside their range; paired differences against the first policy
    assert data["baseline"] == "reference (paper's PD)"
    for m in data["policies"].values():
        for key in ("collisions", "contact_time", "slip_fraction", "edge_fraction_within_10pct"):
            c = m["metrics"][key]
            assert c["lo"] <= c["value"] <= c["hi"] and c["lo"] >= 0.0
    ref = data["policies"]["reference (paper's PD)"]["metrics"]["effort"]["values"]
    assert "paired" not in data["policies"]["reference (paper's PD)"]["metrics"]["effort"]
    assert zero["effort"]["paired"]["value"] == pytest.approx(-sum(ref) / 2)
    assert zero["effort"]["values"] == [0.0, 0.0]
    for m in data["policies"].values():
        for key in ("edge_fraction_within_10pct", "collisions", "slip_fraction", "tracking_rmse_speed"):
            assert len(m["metrics"][key]["values"]) == 2
    md = (out / "comparison.md").read_text()
    assert md.index("**Outcomes**") < md.index("edges within 10 %") < md.index("**Diagnostics**") \
        < md.index("tracking RMSE") < md.index("**Paired differences against reference (paper's PD)**")
    assert "±" not in md


def test_compare_refuses_bad_numbers_and_names(tmp_path, capsys):
    for argv, name in [(["--seeds", "0"], "--seeds"), (["--episode-seconds", "nan"], "--episode-seconds"),
                       (["--n-robots", "-1"], "--n-robots")]:
        with pytest.raises(SystemExit):
            compare.main(["--policies", "reference", *argv, "--out", str(tmp_path / "x")])
        assert name in capsys.readouterr().err
    assert compare.main(["--policies", "pdq", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "no such model file" in err and "computed_torque" in err
    assert not (tmp_path / "x").exists()


def test_claim_correlates_outcomes_with_tracking_error(tmp_path, capsys):
    from baselines import claim

    def write(cond, rows):
        d = tmp_path / cond
        d.mkdir()
        pols = {}
        for name, xs, settle, frac in rows:
            pols[name] = {"metrics": {"tracking_rmse_speed": {"values": xs},
                                      "convergence_time": {"values": settle},
                                      "edge_fraction_within_10pct": {"values": frac}}}
        (d / "comparison.json").write_text(json.dumps({"seeds": [0, 1], "policies": pols}))
        return d

    # settle time rises with the error (rho = +1), the lattice share falls with it (rho = -1);
    # a run that never settled (null) is left out of the settle-time test and counted
    a = write("nominal", [("pd", [1.0, 2.0], [3.0, 4.0], [0.9, 0.8]),
                          ("ff", [0.5, 0.7], [1.0, 2.0], [0.95, 0.92])])
    b = write("randomized", [("pd", [3.0, 4.0], [5.0, None], [0.7, 0.6])])
    pytest.importorskip("matplotlib")
    assert claim.main(["--inputs", str(a), str(b), "--out", str(tmp_path / "claim.png")]) == 0
    side = json.loads((tmp_path / "claim.json").read_text())
    assert side["correlations"]["convergence_time"] == pytest.approx(
        {"rho": 1.0, "p": 0.0, "points": 5, "undefined": 1}, abs=1e-9)
    assert side["correlations"]["edge_fraction_within_10pct"]["rho"] == pytest.approx(-1.0)
    assert (tmp_path / "claim.png").exists()
    assert claim.main(["--inputs", str(tmp_path / "none"), "--out", str(tmp_path / "c.png")]) == 2
    assert "no comparison.json" in capsys.readouterr().err


def test_evaluate_queries_the_policy_once_per_policy_period_as_the_env_does():
    import numpy as np

    import swarm_env as se
    from baselines.evaluation import evaluate
    from baselines.reference import ReferencePolicy

    opts = dict(action_level="velocity", policy_period=0.05, episode_seconds=0.5, n_robots=5, init_radius=1.0)
    task = se.make_task(**opts)

    class Counting(ReferencePolicy):
        calls = 0

        def predict(self, obs, *a, **k):
            Counting.calls += 1
            return super().predict(obs)

    res = evaluate(Counting(task), task, [4])
    assert Counting.calls == 11  # 10 policy periods, and the last sample's would-be action
    env = se.parallel_env(**opts)
    obs, _ = env.reset(seed=4)
    pol = ReferencePolicy(task)
    while env.agents:
        obs, *_ = env.step(pol(obs))
    tr = res.trajectories[0]
    np.testing.assert_allclose(np.stack([tr.x[-1], tr.y[-1]], axis=1), env.state()[:, :2], atol=1e-6)


def test_policies_of_the_same_name_stay_apart():
    import swarm_env as se

    names = [n for n, _ in compare.load_policies(["zero", "pd_ff", "zero"], se.make_task())]
    assert names == ["zero (1)", "pd_ff", "zero (3)"]


def test_evaluate_scores_drawn_sizes_and_failures_as_the_env_runs_them():
    """With n_robots = (lo, hi) and failures, each seed's trajectory holds the robots drawn,
    the failures are those of parallel_env(...).reset(seed) (drawn once per policy period),
    and the scenario's world metrics come from the kernel."""
    import math

    import numpy as np

    import swarm_env as se
    from baselines.evaluation import evaluate
    from baselines.reference import ReferencePolicy
    from swarm_env.dynamics import ROLE, ROLE_STOPPED

    opts = dict(scenario="leader", action_level="velocity", policy_period=0.1, n_robots=(3, 7),
                failure_rate=240.0, episode_seconds=1.0)
    task = se.make_task(**opts)
    seeds = [3, 4, 5]
    res = evaluate(ReferencePolicy(task), task, seeds)
    env = se.parallel_env(**opts)
    pol = ReferencePolicy(task)
    stopped_any, compared = False, 0
    for k, seed in enumerate(seeds):
        obs, _ = env.reset(seed=seed)
        n = len(env.agents) + 1  # the followers drawn and the leader
        ended = 0
        while env.agents:
            obs, _, term, _, _ = env.step(pol(obs))
            ended += sum(term.values())
        tr = res.trajectories[k]
        assert tr.n_robots == n == res.metrics["n_robots"][k]
        roles = env.world.state.x[0, :, ROLE]
        assert res.metrics["robots_stopped"][k] == ended == np.sum(roles == ROLE_STOPPED)
        assert res.metrics["robots_active"][k] == n - 1 - ended
        if ended < n - 1:  # (with every member stopped the env has no agents left and ends early)
            np.testing.assert_allclose(np.stack([tr.x[-1], tr.y[-1]], axis=1), env.state()[:n, :2], atol=1e-6)
            compared += 1
        assert res.scene[k]["roles"].shape == (tr.t.size, n)
        stopped_any |= ended > 0
        assert math.isfinite(res.metrics["robots_lost"][k])
        # the followers' distance to the leader is undefined once every follower has failed
        defined = res.metrics["robots_active"][k] > 0
        assert math.isfinite(res.metrics["leader_distance"][k]) == defined
        assert math.isfinite(res.metrics["leader_distance_mean"][k])  # defined while one was active
    assert stopped_any and compared >= 2  # 4 failures a second: the test sees some


def test_scenario_tables_lead_with_the_scenarios_outcomes():
    import swarm_env as se

    assert compare.table_rows(se.make_task()) == (compare.OUTCOMES, compare.DIAGNOSTICS)
    assert compare.table_rows(se.make_task(scenario="aggregation")) == (compare.OUTCOMES, compare.DIAGNOSTICS)
    lead, _ = compare.table_rows(se.make_task(scenario="leader"))
    assert [k for k, *_ in lead[:3]] == ["leader_distance_mean", "leader_distance", "robots_lost"]
    obs, diag = compare.table_rows(se.make_task(scenario="obstacles", n_robots=(4, 12), failure_rate=1.0))
    assert [k for k, *_ in obs[:4]] == ["goal_reached_fraction", "arrival_time", "obstacle_contacts",
                                        "obstacle_clearance_min"]
    assert [k for k, *_ in obs[-3:]] == ["n_robots", "robots_active", "robots_stopped"]
    assert "tracking_rmse_speed" in [k for k, *_ in diag]


def test_compare_refuses_a_baseline_that_is_not_a_policy(tmp_path, capsys):
    argv = ["--policies", "reference", "zero", "--baseline", "pd_ff", "--out", str(tmp_path / "x")]
    assert compare.main(argv) == 2
    assert "--baseline pd_ff" in capsys.readouterr().err and not (tmp_path / "x").exists()


def test_compare_estimates_stay_in_range_and_times_are_censored():
    import math

    # a count that is mostly zero: no negative lower bound (Student t gave 0.25 ± 0.31)
    e = compare.estimate("collisions", [0.0] * 6 + [1.0, 1.0], 30.0)
    assert e.lo >= 0.0 and e.value == 0.25
    # a time reached on 1 of 3 seeds: the median is "never", not the one time seen
    assert math.isinf(compare.estimate("convergence_time", [5.0, math.nan, math.nan], 30.0).value)
    d = compare.paired_difference("convergence_time", [5.0, math.nan], [10.0, 20.0], 30.0)
    assert d.value == ((5.0 - 10.0) + (30.0 - 20.0)) / 2


@pytest.mark.slow
def test_a_model_judged_on_a_longer_horizon_than_it_trained_on_says_so(tmp_path):
    from pathlib import Path

    pytest.importorskip("stable_baselines3")
    model = Path(__file__).resolve().parents[1] / "models" / "ppo_torque"  # trained on 10 s episodes
    out = tmp_path / "c"
    assert compare.main(["--policies", "reference", str(model), "--seeds", "2", "--episode-seconds", "10.5",
                         "--n-robots", "5", "--no-figures", "--out", str(out)]) == 0
    data = json.loads((out / "comparison.json").read_text())
    assert data["policies"]["ppo_torque"]["trained_episode_seconds"] == 10.0
    assert data["policies"]["ppo_torque"]["longer_horizon_than_trained"]
    assert not data["policies"]["reference (paper's PD)"]["longer_horizon_than_trained"]
    assert "longer than trained on: ppo_torque (10 s)" in (out / "comparison.md").read_text()


def _fake_rllib_checkpoint(path, steps: int):
    """A directory that reads as an RLlib checkpoint of train.py (its two marker files, no
    weights): enough for a path to resolve, not to load."""
    from baselines.rllib_backend import META_FILE

    path.mkdir(parents=True)
    (path / "rllib_checkpoint.json").write_text("{}")
    (path / META_FILE).write_text(json.dumps({"algo": "rllib_ppo", "timesteps_done": steps}))
    return path


@pytest.mark.parametrize("layout", ["final", "steps only"])
def test_an_rllib_run_directory_is_taken_where_a_checkpoint_is(tmp_path, monkeypatch, layout):
    """compare and load_policy take the run directory of train.py --backend rllib (its newest
    checkpoint), not only the checkpoint inside it; before, it was "no model.zip"."""
    from baselines import policies, rllib_backend

    run = tmp_path / "run"
    _fake_rllib_checkpoint(run / "checkpoints" / "step_400", 400)
    _fake_rllib_checkpoint(run / "checkpoints" / "step_800", 800)
    if layout == "final":
        _fake_rllib_checkpoint(run / "checkpoint", 1200)
    loaded = []
    monkeypatch.setattr(rllib_backend, "load_rllib_policy",
                        lambda path, task=None: loaded.append(path) or path)
    assert policies.load_policy(run) == (run / "checkpoint" if layout == "final" else
                                         run / "checkpoints" / "step_800")
    assert policies.load_policy(run / "checkpoints" / "step_400") == run / "checkpoints" / "step_400"
    assert len(loaded) == 2
    # a directory that is neither stays refused as before
    other = tmp_path / "other"
    other.mkdir()
    with pytest.raises(FileNotFoundError, match="model.zip"):
        policies.load_policy(other)


def test_a_run_of_several_seeds_is_named_with_its_method():
    from baselines.compare import load_policies

    root = Path(__file__).resolve().parents[1] / "models" / "ppo_velocity_residual_tuned"
    task = se.make_task(**json.loads((root / "seed_0" / "config.json").read_text())["env_options"])
    (name, _), (other, _) = load_policies([str(root / "seed_0"), str(root / "seed_1" / "model.zip")], task)
    assert (name, other) == ("ppo_velocity_residual_tuned/seed_0", "ppo_velocity_residual_tuned/seed_1")
