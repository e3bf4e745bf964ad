"""baselines.benchmark: the protocol's leaderboard, checked against independent computations."""

import dataclasses
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

import swarm_env as se
from baselines import benchmark, protocol, stats
from baselines.evaluation import evaluate
from baselines.reference import analytic_policy

MODELS = Path(__file__).resolve().parents[1] / "models"
# formation only, torque and velocity tables, 2 test seeds of 1 s: seconds
TINY = dataclasses.replace(benchmark.PRESETS["quick"], scenarios=("formation",))
FRACTIONS = ("edge_fraction_within_10pct", "slip_fraction", "settled", "goal_reached_fraction", "arrived")


@pytest.fixture(scope="module")
def board():
    return benchmark.run_benchmark(["reference", "pd_ff", "zero", "dpd_100hz"], TINY, quiet=True)


def test_the_paired_difference_equals_an_independent_computation(board):
    seeds = protocol.seeds("test", TINY.test_seeds)
    checked = 0
    for t in board["tables"]:
        task = se.make_task(**t["env_options"])
        base = t["baseline"]
        assert base in t["validation"] and base != "zero"
        ref = evaluate(analytic_policy(t["policies"][base]["spec"], task), task, seeds).metrics
        for name, pol in t["policies"].items():
            if name == base:
                assert "paired" not in pol
                continue
            mine = evaluate(analytic_policy(pol["spec"], task), task, seeds).metrics
            for key in ("edge_fraction_within_10pct", "effort", "collisions"):
                assert pol["outcomes"][key]["values"] == [mine[key]]
                d = np.asarray(mine[key]) - np.asarray(ref[key])
                want = stats.paired(mine[key], ref[key])
                got = pol["paired"][key]
                assert got["value"] == pytest.approx(float(np.mean(d)), abs=1e-12)
                assert (got["lo"], got["hi"], got["n"]) == pytest.approx((want.lo, want.hi, want.n))
                assert got["excludes_zero"] == (got["lo"] > 0 or got["hi"] < 0)
            # settling: the difference of the indicators and of min(t, T)
            T = t["episode_seconds"]
            a, b = np.asarray(mine["convergence_time"]), np.asarray(ref["convergence_time"])
            settled = np.mean(np.isfinite(a) * 1.0 - np.isfinite(b))
            assert pol["paired"]["settled"]["value"] == pytest.approx(settled)
            ra = np.where(np.isfinite(a), np.minimum(a, T), T)
            rb = np.where(np.isfinite(b), np.minimum(b, T), T)
            assert pol["paired"]["settle_rmean"]["value"] == pytest.approx(np.mean(ra - rb))
            assert pol["paired"]["settle_median"] is None
            checked += 1
    assert checked >= 4


def test_test_seeds_come_from_the_test_split_only(monkeypatch):
    calls = []
    real = benchmark.evaluate

    def spy(policy, task, seeds, **kw):
        calls.append((type(policy).__name__, getattr(policy, "name", "?"), list(seeds)))
        return real(policy, task, seeds, **kw)

    monkeypatch.setattr(benchmark, "evaluate", spy)
    preset = dataclasses.replace(TINY, sizes=(), test_seeds=3, validation_seeds=2)
    board = benchmark.run_benchmark(["reference", "zero"], preset, quiet=True)
    assert board["test_seeds"] == protocol.seeds("test", 3)
    splits = {protocol.split_of(s) for _, _, seeds in calls for s in seeds}
    assert splits == {"test", "validation"}
    for _, name, seeds in calls:
        assert len({protocol.split_of(s) for s in seeds}) == 1  # never a mix
        if protocol.split_of(seeds[0]) == "validation":
            assert seeds == protocol.seeds("validation", 2) and name != "zero"  # the floor is no candidate
        else:
            assert seeds == protocol.seeds("test", 3)
    # every table: each policy once on the test seeds, each candidate once on the validation seeds
    n_tables = len(board["tables"])
    assert sum(protocol.split_of(s[0]) == "test" for *_, s in calls) == 2 * n_tables
    assert sum(protocol.split_of(s[0]) == "validation" for *_, s in calls) == n_tables


def test_intervals_stay_in_range_and_contain_their_value(board):
    for t in board["tables"]:
        for pol in t["policies"].values():
            for key, cell in pol["outcomes"].items():
                e = cell["estimate"]
                if e["n"] == 0 or e["value"] is None:
                    continue
                lo, hi, v = e["lo"], e["hi"], e["value"]
                hi = math.inf if hi is None else hi  # an upper bound "never" (a censored median)
                assert lo <= v <= hi, (t["id"], key, e)
                assert lo >= 0.0, (t["id"], key, e)  # every outcome here is non-negative
                if key in FRACTIONS:
                    assert hi <= 1.0, (t["id"], key, e)


def test_the_baseline_is_the_best_on_validation_and_ties_go_to_the_first():
    assert benchmark.pick_baseline({"a": 0.5, "b": 0.7, "c": 0.7}, 1) == "b"
    assert benchmark.pick_baseline({"a": 0.5, "b": 0.7}, -1) == "a"
    assert benchmark.pick_baseline({"a": math.nan, "b": 0.1}, -1) == "b"


@pytest.mark.slow
def test_a_run_directory_of_seeds_is_one_method_aggregated_over_runs(tmp_path):
    """Two torque models as two training seeds of one method; judged on a longer horizon than
    they trained on (10 s), which the table says."""
    pytest.importorskip("stable_baselines3")
    run = tmp_path / "ppo_torque_multi"
    for k in range(2):
        (run / f"seed_{k}").mkdir(parents=True)
        shutil.copy(MODELS / "ppo_torque" / "model.zip", run / f"seed_{k}" / "model.zip")
    # seed 1 kept a best-on-validation model (train.py's best_model.zip): the benchmark takes it
    shutil.copy(MODELS / "ppo_torque_randomized" / "model.zip", run / "seed_1" / "best_model.zip")
    # no analytic-only groups (scenarios=()): the model's group alone, the reference joins it
    preset = dataclasses.replace(TINY, sizes=(), scenarios=(),
                                 episode_seconds={s: 10.5 for s in se.config.SCENARIOS})
    b = benchmark.run_benchmark(["reference", str(run)], preset, quiet=True)
    tables = b["tables"]
    assert [t["id"] for t in tables] == ["formation/torque/nominal", "formation/torque/randomized"]
    for t in tables:
        m = t["policies"]["ppo_torque_multi"]
        assert m["runs"] == 2 and m["longer_horizon_than_trained"] and m["trained_episode_seconds"] == 10.0
        assert m["models"] == ["last", "best"]
        assert not t["policies"]["reference"]["longer_horizon_than_trained"]
        cell = m["outcomes"]["effort"]
        vals = np.asarray(cell["values"])
        assert vals.shape == (2, TINY.test_seeds) and not np.allclose(vals[0], vals[1])
        assert cell["statistic"] == "IQM over 2 runs"
        assert cell["estimate"]["value"] == pytest.approx(stats.iqm_over_runs(vals).value)
        ref = t["policies"]["reference"]["outcomes"]["effort"]["values"][0]
        assert m["paired"]["effort"]["value"] == pytest.approx(np.mean(vals.mean(axis=0) - ref))
        settled = m["outcomes"]["settled"]["estimate"]
        assert settled["n"] == 2 * TINY.test_seeds  # pooled over runs and seeds
    assert "† trained on 10 s" in benchmark.markdown(b) and "models last/best" in benchmark.markdown(b)


def test_the_cli_writes_strict_json_and_markdown(tmp_path, capsys):
    out = tmp_path / "b"
    assert benchmark.main(["--preset", "quick", "--scenarios", "obstacles", "--policies", "dpd_100hz", "zero",
                           "--test-seeds", "2", "--out", str(out), "--quiet"]) == 0

    def no_constants(c):
        raise AssertionError(f"{c} in leaderboard.json")

    data = json.loads((out / "leaderboard.json").read_text(), parse_constant=no_constants)
    ids = [t["id"] for t in data["tables"]]
    assert ids == ["obstacles/velocity/nominal", "obstacles/velocity/randomized"]
    t = data["tables"][0]
    assert t["baseline"] == "dpd_100hz" and list(t["validation"]) == ["dpd_100hz"]
    # "never arrived" is a censored median of null (JSON has no inf), not a mean of the arrivals
    assert t["policies"]["zero"]["outcomes"]["arrival_median"]["estimate"]["value"] is None
    assert t["policies"]["zero"]["outcomes"]["arrival_rmean"]["estimate"]["value"] == pytest.approx(1.0)
    md = (out / "leaderboard.md").read_text()
    assert md.index("robots in the goal") < md.index("collisions") and "Paired differences" in md
    assert str(out / "leaderboard.md") in capsys.readouterr().out


def test_the_cli_refuses_a_missing_model_before_writing(tmp_path, capsys):
    argv = ["--policies", "reference", str(tmp_path / "nope"), "--out", str(tmp_path / "o")]
    assert benchmark.main(argv) == 2
    assert "dpd_tuned" in capsys.readouterr().err and not (tmp_path / "o").exists()


@pytest.mark.slow
def test_a_velocity_model_and_the_dpd_at_its_own_rate_share_one_table():
    """The shipped residual velocity model (10 Hz), the 10 Hz reference and dpd_100hz in one
    table of one set of env options; the model's column is its own evaluation on those seeds."""
    pytest.importorskip("stable_baselines3")
    from baselines.benchmark import _OwnTask, _policies, load_methods

    preset = dataclasses.replace(TINY, sizes=(), scenarios=())
    b = benchmark.run_benchmark(["reference", "dpd_100hz", str(MODELS / "ppo_velocity")], preset, quiet=True)
    t = b["tables"][0]
    assert t["id"] == "formation/velocity/nominal" and t["env_options"]["policy_period"] == 0.1
    rates = {n: p["rate_hz"] for n, p in t["policies"].items()}
    assert rates == pytest.approx({"reference": 10.0, "dpd_100hz": 100.0, "ppo_velocity": 10.0})
    assert t["policies"]["reference"]["label"] == "reference (paper's DPD, 10 Hz)"
    task = se.make_task(**t["env_options"])
    (model,) = _policies(load_methods([str(MODELS / "ppo_velocity")])[0], task, t["env_options"])
    assert isinstance(model, _OwnTask) and model.task.residual and model.task.policy_repeat == 10
    direct = evaluate(model, task, b["test_seeds"]).metrics["effort"]
    assert t["policies"]["ppo_velocity"]["outcomes"]["effort"]["values"] == [direct]


def test_levels_restrict_the_analytic_groups_to_the_levels_asked_for():
    # dpd_tuned acts at both levels: with levels=("velocity",) only the velocity tables run
    preset = dataclasses.replace(TINY, sizes=(), levels=("velocity",))
    board = benchmark.run_benchmark(["dpd_tuned", "zero"], preset, quiet=True)
    assert board["tables"] and {t["env_options"]["action_level"] for t in board["tables"]} == {"velocity"}
    both = benchmark.run_benchmark(["dpd_tuned", "zero"], dataclasses.replace(TINY, sizes=()), quiet=True)
    assert {t["env_options"]["action_level"] for t in both["tables"]} == {"torque", "velocity"}


def test_a_validation_leaderboard_runs_on_validation_seeds_past_the_baseline_rules():
    preset = dataclasses.replace(TINY, sizes=(), levels=("velocity",))
    board = benchmark.run_benchmark(["dpd_100hz", "zero"], preset, quiet=True, split="validation")
    seeds = board["test_seeds"]
    assert board["split"] == "validation" and all(protocol.split_of(s) == "validation" for s in seeds)
    assert not set(seeds) & set(board["validation_seeds"])
    assert benchmark.markdown(board).startswith("# Validation leaderboard")
    with pytest.raises(ValueError, match="split"):
        benchmark.run_benchmark(["zero"], preset, quiet=True, split="train")
