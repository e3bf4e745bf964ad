"""Several training seeds, evaluation while training, progress lines and the curves figure
(``train.py --seeds``, ``--eval-every``; ``baselines.validation``, ``baselines.run_log``,
``baselines.multiseed``, ``baselines.curves``)."""

import hashlib
import math
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from baselines import protocol, stats
from baselines.run_log import read_progress, read_validation
from baselines.validation import ProgressLines, Validator, primary_metric, validation_options
from swarm_env import strict_json

ROOT = Path(__file__).resolve().parents[1]
# tiny: 1 world of 4 robots, 0.5 s episodes; rollouts of 64 x 4 = 256 robot-steps
TINY = ["--n-worlds", "1", "--n-robots", "4", "--episode-seconds", "0.5", "--torch-threads", "1"]
EVAL = ["--eval-every", "512", "--eval-seeds", "2"]


def _train(argv):
    from baselines import training

    return training.main(argv)


def _weights(path):
    from baselines.checkpoints import load_model

    model, meta = load_model(path)
    return {k: v.detach().numpy().copy() for k, v in model.policy.state_dict().items()}, meta


def _same_weights(a, b) -> bool:
    return a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


def _sha(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


# ------------------------------------------------------------------ pure parts, no training
def test_primary_metric_is_an_outcome_fixed_per_scenario():
    assert primary_metric({}) == ("edge_fraction_within_10pct", "edges within 10 % of δ", 1)
    assert primary_metric({"scenario": "aggregation", "action_level": "velocity"})[0] == \
        "edge_fraction_within_10pct"
    assert primary_metric({"scenario": "obstacles"})[::2] == ("goal_reached_fraction", 1)
    assert primary_metric({"scenario": "leader"})[::2] == ("leader_distance_mean", -1)
    opts = validation_options({"episode_seconds": 1.0, "max_cycles": 100, "n_robots": 4}, 3.0)
    assert opts == {"episode_seconds": 3.0, "n_robots": 4}


def test_progress_lines_come_at_the_interval_with_rate_eta_and_the_last_evaluation():
    now = [0.0]
    out: list[str] = []
    lines = ProgressLines(1000, 0, every_s=30.0, prefix="seed 3", write=out.append, clock=lambda: now[0])
    now[0] = 10.0
    lines.tick(100)
    assert out == []  # not yet 30 s
    now[0] = 31.0
    lines.tick(310)
    assert len(out) == 1
    assert "seed 3:" in out[0] and "310/1,000 robot-steps" in out[0] and "10 steps/s" in out[0]
    assert "ETA 1m09s" in out[0]  # 690 steps left at 10 a second
    lines.last_eval = "edges 0.5 (reference 0.6) at 300"
    now[0] = 40.0
    lines.tick(400)
    assert len(out) == 1  # 9 s after the last line
    lines.line(400)
    assert out[-1].endswith("validation edges 0.5 (reference 0.6) at 300\n")
    quiet = ProgressLines(10, every_s=0.0, write=out.append, clock=lambda: now[0])
    now[0] = 1e6
    quiet.tick(5)
    assert len(out) == 2  # 0: only the forced lines


def test_progress_file_v2_keeps_v1_readers_working(tmp_path):
    from baselines.run_log import RunLog

    train = [{"timesteps": float(t), "wall_s": 0.1 * t, "episode_return": -t} for t in (100, 200, 300)]
    val = {"seeds": [20000], "episode_seconds": 1.0, "metric": "m", "better": 1, "label": "m",
           "reference": {"mean": {"m": 0.5}, "values": {"m": [0.5]}},
           "rows": [{"timesteps": t, "wall_s": 0.1 * t, "eval_s": 0.01, "mean": {"m": math.nan},
                     "values": {"m": [None]}} for t in (0, 256, 512)], "best": None}
    log = RunLog(tmp_path, train, val)
    log.save()
    data = strict_json.loads((tmp_path / "progress.json").read_text())
    assert data["format"] == "swarm_env/progress" and data["version"] == 2
    assert [r["timesteps"] for r in read_progress(tmp_path / "progress.json", 250)] == [100.0, 200.0]
    got = read_validation(tmp_path / "progress.json", 300)
    assert [r["timesteps"] for r in got["rows"]] == [0, 256] and math.isnan(got["rows"][0]["values"]["m"][0])
    # version 1 (a list) has no validation; a dict that is not ours is still refused by name
    (tmp_path / "v1.json").write_text(strict_json.dumps(train))
    assert read_validation(tmp_path / "v1.json") is None
    assert len(read_progress(tmp_path / "v1.json", 1e9)) == 3
    (tmp_path / "bad.json").write_text('{"version": 2, "training": []}')
    with pytest.warns(UserWarning, match="a JSON dict, not a list of rows"):
        assert read_progress(tmp_path / "bad.json", 10) == []


def test_the_curves_band_is_the_iqm_over_seeds_with_the_stratified_bootstrap(tmp_path):
    from baselines.curves import curve_data, load_runs, write_curves
    from baselines.multiseed import write_plan
    from baselines.run_log import RunLog

    rng = np.random.default_rng(0)
    ref = {"mean": {"m": 0.4}, "values": {"m": [0.3, 0.5, 0.4]}}
    scores = {}
    for s in (0, 1, 2):
        rows = []
        for t in (0, 1000, 2000):
            v = rng.uniform(0, 1, 3)
            scores[(s, t)] = v
            rows.append({"timesteps": t, "wall_s": t / 100, "eval_s": 0.1, "mean": {"m": float(v.mean())},
                         "values": {"m": v.tolist()}})
        if s == 2:
            rows = rows[:2]  # an unfinished seed: left out of the last point
        RunLog(tmp_path / f"seed_{s}", [], {"seeds": [20000, 20001, 20002], "episode_seconds": 2.0,
                                            "metric": "m", "label": "m [1]", "better": 1, "reference": ref,
                                            "rows": rows, "best": None}).save()
    write_plan(tmp_path, [0, 1, 2], ["--seeds", "0", "1", "2"], "sb3")
    data = curve_data(load_runs(tmp_path))
    assert [b["timesteps"] for b in data["band"]] == [0, 1000, 2000]
    assert [b["runs"] for b in data["band"]] == [3, 3, 2]
    want = stats.iqm_over_runs(np.stack([scores[(s, 1000)] for s in (0, 1, 2)]))
    assert data["band"][1]["iqm"] == want.as_dict()
    assert data["reference"]["mean"] == 0.4 and data["reference"]["iqm"] == pytest.approx(0.4)
    assert data["runs"]["seed_1"]["mean"][2] == scores[(1, 2000)].mean()
    assert data["runs"]["seed_1"]["iqm"][2] == stats.iqm(scores[(1, 2000)])
    pytest.importorskip("matplotlib")
    png = write_curves(tmp_path)
    assert png == tmp_path / "validation_curves.png" and png.stat().st_size > 0
    assert strict_json.loads((tmp_path / "validation_curves.json").read_text())["metric"] == "m"


def test_flags_that_do_not_fit_are_refused_in_one_line(tmp_path, capsys):
    from baselines import training

    out = tmp_path / "never"
    for argv, message in [(["--seeds", "0", "0"], "a seed is repeated"),
                          (["--seeds", "0", "1", "--seed", "3"], "--seed and --seeds"),
                          (["--backend", "rllib", "--seeds", "0", "1"],
                           "--seeds has no effect with --backend rllib"),
                          (["--backend", "torchrl", "--eval-every", "5"], "--eval-every has no effect")]:
        assert training.main([*argv, "--out", str(out)]) == 2, argv
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, err
        assert not out.exists()


# ------------------------------------------------------------------ two seeds, evaluated
@pytest.fixture(scope="module")
def two_seeds(tmp_path_factory):
    """Two seeds of 1,536 robot-steps (6 rollouts), evaluated at 0, 512, 1024, 1536 on 2
    validation seeds; the progress lines every 10 ms; stderr captured."""
    import contextlib
    import io

    pytest.importorskip("stable_baselines3")
    out = tmp_path_factory.mktemp("seeds") / "run"
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = _train(["--seeds", "0", "1", "--timesteps", "1536", *TINY, *EVAL, "--checkpoint-every", "512",
                       "--progress-every", "0.01", "--out", str(out)])
    assert code == 0, err.getvalue()
    return out, err.getvalue()


@pytest.mark.slow
def test_k_seeds_give_k_complete_run_directories_with_different_weights(two_seeds):
    from baselines.policies import load_policy

    out, _ = two_seeds
    plan = strict_json.loads((out / "seeds.json").read_text())
    assert plan["seeds"] == [0, 1] and plan["backend"] == "sb3"
    for s in (0, 1):
        d = out / f"seed_{s}"
        for name in ("model.zip", "best_model.zip", "config.json", "progress.json", "vecnormalize.pkl",
                     "learning_curve.png", "validation_curves.png"):
            assert (d / name).is_file(), (s, name)
        assert list((d / "checkpoints").glob("model_*_steps.zip"))
        cfg = strict_json.loads((d / "config.json").read_text())
        assert cfg["seed"] == s and cfg["timesteps_done"] == 1536
        assert cfg["horizon"] == {"train_episode_seconds": 0.5, "eval_episode_seconds": 0.5}
        # the last model is what a run directory loads; the best one on request
        assert load_policy(d).meta["timesteps_done"] == 1536
        assert load_policy(d, which="best").name == f"seed_{s} (best)"
    w0, _ = _weights(out / "seed_0" / "model.zip")
    w1, _ = _weights(out / "seed_1" / "model.zip")
    assert not _same_weights(w0, w1)
    assert (out / "validation_curves.png").is_file()
    data = strict_json.loads((out / "validation_curves.json").read_text())
    assert set(data["runs"]) == {"seed_0", "seed_1"} and [b["runs"] for b in data["band"]] == [2, 2, 2, 2]


@pytest.mark.slow
def test_validation_rows_and_the_reference_equal_an_independent_evaluation(two_seeds):
    from baselines.evaluation import evaluate
    from baselines.reference import ReferencePolicy
    from swarm_env.config import make_task

    out, _ = two_seeds
    text = (out / "seed_0" / "progress.json").read_text()
    strict_json.loads(text)  # strict JSON: null, never NaN
    val = read_validation(out / "seed_0" / "progress.json")
    assert val["seeds"] == protocol.seeds("validation", 2) == [20000, 20001]
    assert [r["timesteps"] for r in val["rows"]] == [0, 512, 1024, 1536]
    walls = [r["wall_s"] for r in val["rows"]]
    assert walls == sorted(walls) and all(r["eval_s"] > 0 for r in val["rows"])
    for row in val["rows"]:
        for key in ("edge_fraction_within_10pct", "settled", "collisions", "contact_time", "slip_fraction",
                    "effort", "episode_return"):
            assert len(row["values"][key]) == 2, key
    cfg = strict_json.loads((out / "seed_0" / "config.json").read_text())
    task = make_task(**validation_options(cfg["env_options"], val["episode_seconds"]))
    direct = evaluate(ReferencePolicy(task), task, val["seeds"])
    for key in ("edge_fraction_within_10pct", "edge_error_mean", "collisions", "slip_fraction", "effort"):
        assert val["reference"]["values"][key] == direct.metrics[key], key
    assert val["reference"]["mean"]["effort"] == pytest.approx(np.mean(direct.metrics["effort"]), rel=1e-15)
    # the reference is computed once per run: every seed's is the same
    other = read_validation(out / "seed_1" / "progress.json")
    assert other["reference"] == val["reference"]
    # the training rows are kept beside them
    assert read_progress(out / "seed_0" / "progress.json", 10**9)


@pytest.mark.slow
def test_best_model_is_the_best_validation_row_and_scores_it_again(two_seeds):
    from baselines.checkpoints import read_meta
    from baselines.policies import load_policy

    out, _ = two_seeds
    for s in (0, 1):
        d = out / f"seed_{s}"
        val = read_validation(d / "progress.json")
        means = [r["mean"]["edge_fraction_within_10pct"] for r in val["rows"]]
        first_best = int(np.argmax(means))  # a tie keeps the earlier model
        assert val["best"] == {"timesteps": val["rows"][first_best]["timesteps"], "value": means[first_best]}
        _, meta = read_meta(d / "best_model.zip")
        assert meta["timesteps_done"] == val["best"]["timesteps"]
        assert meta["best_on_validation"]["value"] == means[first_best]
        # scored again from the file: the very values of its row
        v = Validator(meta["env_options"], 2, val["episode_seconds"], reference=val["reference"])
        again = v.score(load_policy(d, which="best"))
        ready = strict_json.json_ready  # NaN (a seed that never settled) as null on both sides
        assert ready(again["values"]) == ready(val["rows"][first_best]["values"])


@pytest.mark.slow
def test_progress_lines_appear_for_a_short_run(two_seeds):
    _, err = two_seeds
    lines = [ln for ln in err.splitlines() if ln.startswith("[train] seed ")]
    for s in (0, 1):
        mine = [ln for ln in lines if ln.startswith(f"[train] seed {s} ({s + 1} of 2): ") and "steps/s" in ln]
        assert len(mine) >= 4, err  # at least one per evaluation
        assert any("ETA" in ln and "validation edges within 10 % of δ" in ln and "(reference " in ln
                   for ln in mine), mine
        assert mine[-1].endswith("done") or "done" in mine[-1]


@pytest.mark.slow
def test_evaluation_does_not_perturb_training(two_seeds, tmp_path):
    """The same run without evaluation (and as a single --seed run into its own directory)
    ends with bit-identical weights and observation statistics."""
    out, _ = two_seeds
    single = tmp_path / "single"
    assert _train(["--seed", "0", "--timesteps", "1536", *TINY, "--eval-every", "0",
                   "--checkpoint-every", "512", "--out", str(single)]) == 0
    assert not (single / "best_model.zip").exists()
    assert strict_json.loads((single / "progress.json").read_text())["validation"] is None
    a, ma = _weights(out / "seed_0" / "model.zip")
    b, mb = _weights(single / "model.zip")
    assert _same_weights(a, b)
    assert ma["obs_rms"] == mb["obs_rms"]
    # the comparison can fail: another seed's weights differ
    c, _ = _weights(out / "seed_1" / "model.zip")
    assert not _same_weights(a, c)


# ------------------------------------------------------------------ a killed multi-seed run
def _run_train(args):
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, str(ROOT / "train.py"), *args], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


@pytest.mark.slow
def test_a_killed_multi_seed_run_resumes_only_the_missing_seeds(tmp_path):
    """SIGKILL during seed 1 of three; ``--resume OUT`` skips seed 0, resumes seed 1 from its
    checkpoint and trains seed 2, which equals an uninterrupted run of it bit for bit (a seed
    resumed mid-run starts new swarms, so it cannot: docs/training.md)."""
    out = tmp_path / "run"
    flags = ["--timesteps", "20480", *TINY, "--eval-every", "5120", "--eval-seeds", "1",
             "--eval-seconds", "1", "--checkpoint-every", "1024", "--progress-every", "0"]
    proc = _run_train(["--seeds", "0", "1", "2", *flags, "--out", str(out)])
    try:
        t0 = time.time()
        while not list((out / "seed_1" / "checkpoints").glob("model_*_steps.zip")):
            assert proc.poll() is None, proc.stderr.read()
            assert time.time() - t0 < 300, "no checkpoint of seed 1"
            time.sleep(0.1)
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)
    finally:
        proc.kill()
    assert not (out / "seed_1" / "model.zip").exists(), "seed 1 finished before the kill"
    assert not (out / "seed_2").exists()
    seed0 = _sha(out / "seed_0" / "model.zip")
    res = _run_train(["--resume", str(out)])
    _, err = res.communicate(timeout=600)
    assert res.returncode == 0, err
    assert f"seed 0 (1 of 3): {out / 'seed_0'} is finished, skipped" in err
    assert re.search(r"resuming .*seed_1.*model_\d+_steps\.zip at [\d,]+ of 20,480", err), err
    assert "seed 2 (3 of 3): training into" in err
    assert _sha(out / "seed_0" / "model.zip") == seed0  # untouched
    for s in (1, 2):
        cfg = strict_json.loads((out / f"seed_{s}" / "config.json").read_text())
        assert cfg["timesteps_done"] >= 20480 and cfg["seed"] == s and not cfg["interrupted"]
        # judged on a longer horizon than trained on: both are recorded
        assert cfg["horizon"] == {"train_episode_seconds": 0.5, "eval_episode_seconds": 1.0}
        val = read_validation(out / f"seed_{s}" / "progress.json")
        steps = [r["timesteps"] for r in val["rows"]]
        assert steps == sorted(steps) and steps[-1] == cfg["timesteps_done"]
        assert (out / f"seed_{s}" / "best_model.zip").is_file()
    # the seed that never started equals an uninterrupted run of it
    alone = tmp_path / "alone"
    assert _train(["--seed", "2", *flags, "--out", str(alone)]) == 0
    a, _ = _weights(out / "seed_2" / "model.zip")
    b, _ = _weights(alone / "model.zip")
    assert _same_weights(a, b)
    assert _sha(out / "seed_2" / "best_model.zip") != _sha(out / "seed_1" / "best_model.zip")
    from baselines.policies import load_policy

    with pytest.raises(FileNotFoundError, match="several training seeds"):
        load_policy(out)
    # a second resume finds every seed finished and trains nothing
    again = _run_train(["--resume", str(out)])
    _, err = again.communicate(timeout=300)
    assert again.returncode == 0 and err.count("is finished, skipped") == 3, err


def test_a_multi_seed_resume_refuses_what_it_cannot_honour(tmp_path, capsys):
    from baselines import training
    from baselines.multiseed import write_plan

    write_plan(tmp_path, [0, 1], ["--seeds", "0", "1", "--timesteps", "100"], "sb3")
    for extra, message in [(["--seeds", "0"], "--seeds cannot be given"), (["--seed", "1"], "--seed cannot"),
                           (["--out", str(tmp_path / "x")], "--out cannot"),
                           (["--scenario", "leader"], "--scenario cannot change"),
                           (["--eval-seeds", "3"], "--eval-seeds cannot change"),
                           (["--n-worlds", "3"], "--n-worlds 3 differs")]:
        assert training.main(["--resume", str(tmp_path), *extra]) == 2, extra
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["seeds.json"]


def test_a_resumed_run_restores_the_best_of_the_rows_it_keeps(tmp_path):
    """Killed after a new best at 300 that its checkpoint at 250 does not have: the resumed
    run's best is the best row up to 250, its file back as best_model.zip, the later one gone."""
    from types import SimpleNamespace

    from baselines.training import _restore_best

    (tmp_path / "best").mkdir()
    for t in (0, 200, 300):
        (tmp_path / "best" / f"model_{t}_steps.zip").write_bytes(f"model {t}".encode())
    (tmp_path / "best_model.zip").write_bytes(b"model 300")
    means = {0: 0.1, 100: 0.05, 200: 0.3, 300: 0.5}
    val = {"rows": [{"timesteps": t, "mean": {"m": means[t]}} for t in (0, 100, 200)], "best": None}
    stub = SimpleNamespace(value=lambda row: row["mean"]["m"],
                           improves=lambda row, best: best is None or row["mean"]["m"] > best)
    _restore_best(tmp_path, tmp_path, val, stub, done=250)
    assert val["best"] == {"timesteps": 200, "value": 0.3}
    assert (tmp_path / "best_model.zip").read_bytes() == b"model 200"
    kept = sorted(p.name for p in (tmp_path / "best").iterdir())
    assert kept == ["model_0_steps.zip", "model_200_steps.zip"]


@pytest.mark.parametrize("scenario, keys", [
    ("leader", ("leader_distance_mean", "robots_lost", "robots_active")),
    ("obstacles", ("goal_reached_fraction", "arrival_time", "obstacle_contacts", "obstacle_clearance_min")),
])
def test_the_scenarios_keep_their_own_outcomes_beside_the_reference(scenario, keys):
    from baselines.evaluation import evaluate
    from baselines.reference import ReferencePolicy
    from swarm_env.config import make_task

    opts = {"scenario": scenario, "action_level": "velocity", "n_robots": 4, "episode_seconds": 0.3}
    v = Validator(opts, 2, 0.5)
    assert v.metric == primary_metric(opts)[0] and v.seeds == [20000, 20001] and v.episode_seconds == 0.5
    assert set(keys) <= set(v.reference["values"]) and "settled" in v.reference["values"]
    task = make_task(**dict(opts, episode_seconds=0.5))
    direct = evaluate(ReferencePolicy(task), task, [20000, 20001])
    for key in keys:
        ready = strict_json.json_ready
        assert ready(v.reference["values"][key]) == ready(direct.metrics[key]), key
    if "arrival_time" in keys:  # never within 0.5 s: the restricted mean is the horizon
        assert all(math.isnan(t) for t in direct.metrics["arrival_time"])
        assert v.reference["mean"]["arrival_time"] == 0.5
    row = v.row(ReferencePolicy(v.task), 0, 0.0)
    assert not v.improves(row, v.value(v.reference))  # equal is not better: a tie keeps the earlier
    assert v.improves(row, None)
