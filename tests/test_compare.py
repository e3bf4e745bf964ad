"""baselines.compare with the analytic policies: outcome-led tables and valid JSON."""

import json

import pytest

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
    # the do-nothing floor never settles: undefined on every seed is null, with n = 0
    assert zero["convergence_time"] == {"mean": None, "ci95": None, "n": 0, "values": [None, None]}
    assert zero["effort"]["values"] == [0.0, 0.0]
    for m in data["policies"].values():
        for key in ("edge_fraction_within_10pct", "collisions", "slip_fraction", "tracking_rmse_speed"):
            assert len(m["metrics"][key]["values"]) == 2
    md = (out / "comparison.md").read_text()
    assert md.index("**Outcomes**") < md.index("edges within 10 %") < md.index("**Diagnostics**") \
        < md.index("tracking RMSE")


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
