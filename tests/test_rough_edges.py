"""The rough edges of issues 19 and 20: each gives a one-line error, a warning naming the
file, or what a user expects. Strict JSON everywhere, flags never abbreviated, one version,
the train extra named, close option names suggested, and model files, checkpoints,
progress files and configs that are wrong in the ways a user meets them."""

import contextlib
import importlib
import io
import json
import math
import re
import subprocess
import sys
import zipfile
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import swarm_env as se
from swarm_env import strict_json

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--n-worlds", "1", "--n-robots", "4", "--episode-seconds", "0.2"]


def strict_loads(text: str):
    """An independent strict parser: the standard library's, refusing NaN and infinities."""

    def refuse(name):
        raise AssertionError(f"not strict JSON: {name}")

    return json.loads(text, parse_constant=refuse)


# ---------------------------------------------------------------------- strict JSON
def test_strict_dumps_writes_null_for_every_non_finite_number_and_refuses_unknown_objects():
    value = {"nan": math.nan, "inf": [math.inf, -np.inf], "f32": np.float32("nan"), "i": np.int64(3),
             "arr": np.array([1.5, np.nan]), "ok": 0.25, "b": np.bool_(True), "t": (1, math.nan),
             "path": Path("a/b")}
    text = strict_json.dumps(value)
    assert strict_loads(text) == {"nan": None, "inf": [None, None], "f32": None, "i": 3, "arr": [1.5, None],
                                  "ok": 0.25, "b": True, "t": [1, None], "path": "a/b"}
    assert strict_json.loads(text) == strict_loads(text)
    with pytest.raises(TypeError, match="not JSON serialisable"):
        strict_json.dumps({"x": object()})
    assert strict_loads(strict_json.dumps({"x": object()}, default=lambda v: math.nan)) == {"x": None}
    for bad in ("NaN", "[Infinity]", '{"a": -Infinity}'):
        with pytest.raises(ValueError, match="not strict JSON"):
            strict_json.loads(bad)


def test_no_writer_calls_json_dump_without_the_strict_encoder():
    """Every JSON the project writes goes through strict_json.dumps: a json.dump(s) left in
    a writer would write NaN again (the round trips that only copy a dict, and the JSON inside
    a trajectory's .npz, which must keep infinite gains, are listed)."""
    allowed = {("swarm_env/sim.py", "np.array(json.dumps(self.config))"),
               ("swarm_env/sim.py", "scenario=np.array(json.dumps(self.scenario))"),
               ("swarm_env/sim.py", "json.loads(json.dumps(dataclasses.asdict(sc)))"),
               ("baselines/compare.py", "json.loads(json.dumps(dataclasses.asdict(sc)))")}
    files = [*ROOT.glob("swarm_env/*.py"), *ROOT.glob("baselines/*.py"), *ROOT.glob("benchmarks/*.py"),
             ROOT / "train.py"]
    found = set()
    for f in files:
        if f.name == "strict_json.py":
            continue
        for line in f.read_text().splitlines():
            if "json.dump" in line and "strict_json.dump" not in line:
                rel = f.relative_to(ROOT).as_posix()
                match = [a for a in allowed if a[0] == rel and a[1] in line]
                assert match, f"{rel}: {line.strip()}"
                found |= set(match)
    assert found == allowed  # the list is not stale


def _tracked_json() -> list[Path]:
    try:
        names = subprocess.run(["git", "ls-files", "docs/*.json", "docs/**/*.json", "models/*.json",
                                "models/**/*.json"], cwd=ROOT, capture_output=True, text=True,
                               check=True).stdout.split()
        paths = sorted({ROOT / n for n in names})
    except (OSError, subprocess.CalledProcessError):
        paths = []
    return paths or sorted([*ROOT.glob("docs/**/*.json"), *ROOT.glob("models/**/*.json")])


def test_every_shipped_json_file_is_strict():
    paths = _tracked_json()
    assert any(p.name == "config.json" for p in paths) and any(p.name == "comparison.json" for p in paths)
    for path in paths:
        strict_loads(path.read_text())


# ------------------------------------------------------------------ flags, version, extras
@pytest.mark.parametrize("module, argv", [
    ("baselines.training", ["--timestep", "100"]),
    ("baselines.compare", ["--policies", "reference", "--out", "never", "--seed", "3"]),
    ("baselines.tune", ["--out", "never", "--trial", "1"]),
    ("baselines.benchmark", ["--policies", "reference", "--out", "never", "--prese", "quick"]),
    ("benchmarks.tune_tracking", ["--out", "never.json", "--trial", "1"]),
    ("baselines.claim", ["--inputs", "x", "--out", "never.png", "--exclud", "y"]),
    ("baselines.reproduce", ["--out", "never", "--seed", "1"]),
    ("baselines.figures", ["--se", "1"]),
    ("benchmarks.bench_step", ["--second", "1"]),
    ("benchmarks.peers", ["--second", "1"]),
    ("benchmarks.contended", ["--second", "1"]),
])
def test_a_prefix_of_a_flag_is_refused_not_expanded(module, argv, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    main = importlib.import_module(module).main
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert f"unrecognized arguments: {argv[-2]} {argv[-1]}" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_train_py_timestep_is_refused_before_anything_runs(tmp_path):
    res = subprocess.run([sys.executable, str(ROOT / "train.py"), "--timestep", "100", "--out",
                          str(tmp_path / "run")], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert res.returncode == 2 and "unrecognized arguments: --timestep 100" in res.stderr
    assert not (tmp_path / "run").exists() and not (tmp_path / "results").exists()


def test_the_version_has_one_source():
    from setuptools.config.pyprojecttoml import read_configuration

    project = read_configuration(ROOT / "pyproject.toml", expand=False)["project"]
    assert "version" not in project and "version" in project["dynamic"]  # not written twice
    # what pip would build: setuptools resolves the dynamic version from the package
    built = read_configuration(ROOT / "pyproject.toml", expand=True)["project"]
    assert built["version"] == se.__version__


def test_vec_env_without_the_train_extra_names_the_extra(monkeypatch):
    for name in [m for m in sys.modules if m.split(".")[0] == "stable_baselines3"] + ["stable_baselines3"]:
        monkeypatch.setitem(sys.modules, name, None)  # as if not installed, even if imported before
    monkeypatch.delitem(sys.modules, "swarm_env.vec_env", raising=False)
    with pytest.raises(ImportError) as exc:
        importlib.import_module("swarm_env.vec_env")
    message = str(exc.value)
    assert "pip install 'swarm_env[train]'" in message and "stable_baselines3" in message
    assert "\n" not in message


def test_an_unknown_option_suggests_the_close_ones():
    with pytest.raises(TypeError) as exc:
        se.make_task(n_robot=21)
    assert "(n_robot: did you mean 'n_robots'" in str(exc.value)
    assert "known: [" in str(exc.value)  # the full list is still there
    with pytest.raises(TypeError) as exc:
        se.parallel_env(deltaa=0.5, sensing_rnge=1.0)
    assert "deltaa: did you mean 'delta'" in str(exc.value)
    assert "sensing_rnge: did you mean 'sensing_range'" in str(exc.value)
    with pytest.raises(TypeError) as exc:
        se.make_task(qqqqqq=1)
    assert "did you mean" not in str(exc.value)


# ------------------------------------------------------------------------ policy_kwargs
def test_a_policy_kwargs_key_that_is_not_a_string_is_one_line(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    from baselines import training

    for expr, shown in [("{[1]: 2}", "[1]"), ("dict(net_arch={(1, 2): 3})", "(1, 2)"), ("{1: 2}", "1")]:
        with pytest.raises(ValueError, match=rf"the key {re.escape(shown)} is not a string"):
            training.parse_policy_kwargs(expr)
    cfg = tmp_path / "bad.yaml"
    cfg.write_text('torque:\n  n_timesteps: 100\n  policy_kwargs: "{[1]: 2}"\n')
    out = tmp_path / "run"
    assert training.main(["--config", str(cfg), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(cfg) in err and "policy_kwargs" in err and "not a string" in err, err
    assert not out.exists()


# ------------------------------------------------------------------------ progress.json
@pytest.mark.parametrize("text, problem", [
    ('[{"timesteps": {"a": 1}, "wall_s": 1.0}]', "row 0: timesteps = {'a': 1} is not a finite number"),
    ('[{"timesteps": 5.0, "wall_s": 1.0}, {"timesteps": 6.0}]', "row 1: wall_s = None"),
    ('{"timesteps": 5}', "a JSON dict, not a list of rows"),
    ("[1, 2", "not read (JSONDecodeError"),
])
def test_a_bad_progress_file_is_passed_over_with_a_warning_naming_it(tmp_path, text, problem):
    from baselines.checkpoints import read_progress

    path = tmp_path / "progress.json"
    path.write_text(text)
    with pytest.warns(UserWarning) as record:
        assert read_progress(path, 10) == []
    message = str(record[0].message)
    assert str(path) in message and problem in message and "restarts" in message


def test_a_good_progress_file_keeps_the_rows_up_to_the_checkpoint_and_reads_null_as_nan(tmp_path):
    from baselines.checkpoints import read_progress

    path = tmp_path / "progress.json"
    rows = [{"timesteps": float(t), "wall_s": 0.1 * t, "episode_return": math.nan if t == 2 else -t}
            for t in range(1, 5)]
    path.write_text(strict_json.dumps(rows))
    got = read_progress(path, 3)
    assert [r["timesteps"] for r in got] == [1.0, 2.0, 3.0]
    assert math.isnan(got[1]["episode_return"]) and got[2]["episode_return"] == -3
    assert read_progress(tmp_path / "none.json", 3) is None


# -------------------------------------------------------------- totals and whole rollouts
def test_a_total_is_rounded_up_to_whole_rollouts_as_sb3_collects_them():
    from baselines.training import rounded_total

    ppo = SimpleNamespace(n_steps=64, n_envs=4)
    assert rounded_total(ppo, 0, 512) is None  # two whole rollouts of 256
    end, why = rounded_total(ppo, 0, 600)
    assert end == 768 and "256 robot-steps" in why
    assert rounded_total(ppo, 256, 600)[0] == 768  # resumed: whole rollouts from the checkpoint
    assert rounded_total(ppo, 300, 600)[0] == 812
    freq = SimpleNamespace(frequency=2, unit=SimpleNamespace(value="step"))
    sac = SimpleNamespace(n_envs=4, train_freq=freq)
    assert rounded_total(sac, 0, 602)[0] == 608 and rounded_total(sac, 0, 800) is None
    episodes = SimpleNamespace(n_envs=4, train_freq=SimpleNamespace(frequency=1,
                                                                    unit=SimpleNamespace(value="episode")))
    assert rounded_total(episodes, 0, 602) is None


# ------------------------------------------------------------ runs: files, checkpoints
def _train(argv) -> tuple[int, str]:
    from baselines import training

    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = training.main(argv)
    return code, err.getvalue()


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    """A tiny PPO run (600 robot-steps asked, rollouts of 64 x 4 sub-envs) and its stderr."""
    pytest.importorskip("stable_baselines3")
    out = tmp_path_factory.mktemp("tiny") / "run"
    code, err = _train(["--timesteps", "600", *TINY, "--checkpoint-every", "256", "--out", str(out)])
    assert code == 0, err
    return out, err


@pytest.mark.slow
def test_the_files_a_run_and_a_comparison_write_are_strict_json(tiny_run, tmp_path):
    out, err = tiny_run
    config = strict_loads((out / "config.json").read_text())
    # the reference never settles in 0.2 s: a NaN metric, written as null (it was NaN)
    assert config["reference_scores"]["convergence_time"] is None
    rows = strict_loads((out / "progress.json").read_text())["training"]
    assert rows and all(isinstance(r["timesteps"], float) for r in rows)
    from baselines import compare

    cmp = tmp_path / "cmp"
    assert compare.main(["--policies", "reference", str(out / "model.zip"), "--seeds", "1",
                         "--episode-seconds", "0.2", "--n-robots", "4", "--no-figures",
                         "--out", str(cmp)]) == 0
    strict_loads((cmp / "comparison.json").read_text())
    from baselines import reproduce

    rep = tmp_path / "rep"
    assert reproduce.main(["--out", str(rep), "--seeds", "1", "--seconds", "0.5", "--no-figures",
                           "--experiments", "formation"]) == 0
    for path in rep.rglob("*.json"):
        strict_loads(path.read_text())
    assert list(rep.rglob("metrics.json"))


@pytest.mark.slow
def test_a_rounded_total_is_announced_and_is_what_sb3_trains(tiny_run):
    out, err = tiny_run
    assert "--timesteps 600: PPO collects whole rollouts of n_steps 64 x 4 sub-envs = 256 robot-steps, " \
           "so the run trains to 768 robot-steps" in err
    assert strict_loads((out / "config.json").read_text())["timesteps_done"] == 768  # SB3's own count


@pytest.mark.slow
def test_a_resume_over_a_bad_progress_file_warns_and_restarts_the_curve(tiny_run, tmp_path):
    import shutil

    out, _ = tiny_run
    run = tmp_path / "run"
    shutil.copytree(out, run)
    (run / "progress.json").write_text('[{"timesteps": {"a": 1}, "wall_s": 1.0}]')
    with pytest.warns(UserWarning, match=re.escape(f"{run / 'progress.json'}: row 0: timesteps")):
        code, err = _train(["--resume", str(run), "--timesteps", "1024"])
    assert code == 0, err
    rows = strict_loads((run / "progress.json").read_text())["training"]
    assert rows and all(768 < r["timesteps"] <= 1024 for r in rows)  # only the resumed part


def _rewrite_data(src: Path, dst: Path, edit=None, members=None) -> None:
    """Copy a model file, editing its ``data`` JSON and replacing members' bytes."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            payload = zin.read(item.filename)
            if item.filename == "data" and edit is not None:
                d = json.loads(payload)
                edit(d)
                payload = json.dumps(d).encode()
            if members and item.filename in members:
                payload = members[item.filename]
            zout.writestr(item, payload)


@pytest.mark.slow
def test_random_bytes_in_policy_pth_are_one_line(tiny_run, tmp_path, capsys):
    from baselines import compare
    from baselines.checkpoints import load_model

    out, _ = tiny_run
    bad = tmp_path / "noise.zip"
    _rewrite_data(out / "model.zip", bad, members={"policy.pth": np.random.default_rng(0).bytes(4096)})
    with pytest.raises(ValueError, match="cannot be loaded as a PPO model") as exc:
        load_model(bad)
    assert str(bad) in str(exc.value)
    cmp = tmp_path / "cmp"
    assert compare.main(["--policies", "reference", str(bad), "--seeds", "1", "--out", str(cmp)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(bad) in err and "Traceback" not in err, err
    code, err = _train(["--resume", str(bad), "--timesteps", "5000", "--out", str(tmp_path / "r")])
    assert code == 2 and err.count("\n") == 1 and str(bad) in err, err


@pytest.mark.slow
@pytest.mark.parametrize("steps, problem", [(10**30, "is out of range: allowed [0, 2**53)"),
                                            (1e30, "is not an integer"), (-1, "is out of range")])
def test_a_step_count_out_of_range_is_refused(tiny_run, tmp_path, steps, problem):
    from baselines.checkpoints import read_meta, resolve_model_path

    out, _ = tiny_run
    bad = tmp_path / "run" / "model.zip"
    bad.parent.mkdir()
    _rewrite_data(out / "model.zip", bad, lambda d: d.update(num_timesteps=steps))
    with pytest.raises(ValueError, match=re.escape(problem)):
        read_meta(bad)
    with pytest.raises(ValueError) as exc:  # a run directory with only that model
        resolve_model_path(bad.parent)
    assert "none of its models can be read" in str(exc.value) and problem in str(exc.value)
    code, err = _train(["--resume", str(bad.parent), "--timesteps", "5000"])
    assert code == 2 and problem in err and err.count("\n") == 1, err


@pytest.mark.slow
def test_an_unreadable_newest_checkpoint_is_passed_over_by_name_and_none_says_why(tiny_run, tmp_path):
    from baselines.checkpoints import read_meta, resolve_model_path

    out, _ = tiny_run
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    good = run / "checkpoints" / "model_512_steps.zip"
    good.write_bytes((out / "checkpoints" / "model_512_steps.zip").read_bytes())
    newest = run / "checkpoints" / "model_1024_steps.zip"
    payload = good.read_bytes()
    newest.write_bytes(payload[: len(payload) // 2])  # killed mid-copy
    with pytest.warns(UserWarning) as record:
        assert resolve_model_path(run) == good
    [warning] = [w for w in record if "passing over" in str(w.message)]
    assert str(newest) in str(warning.message) and str(good) in str(warning.message)
    # none readable: each one's reason, not only "none of its models can be read"
    good.write_bytes(b"not a zip")
    _rewrite_data(out / "model.zip", run / "model.zip", lambda d: d.update(num_timesteps=10**30))
    with pytest.raises(ValueError) as exc:
        resolve_model_path(run)
    message = str(exc.value)
    for path, reason in [(newest, "model file"), (good, "not a valid zip archive"),
                         (run / "model.zip", "out of range")]:
        assert f"{path}: " in message and reason in message, (path, message)
    assert read_meta(out / "model.zip")  # the source is untouched


@pytest.mark.parametrize("steps", [10**30, 1e30, -5, {"a": 1}, True])
def test_an_rllib_checkpoint_with_a_step_count_out_of_range_is_refused(tmp_path, steps):
    from baselines.rllib_backend import META_FILE, read_meta

    ckpt = tmp_path / "checkpoint"
    ckpt.mkdir()
    (ckpt / META_FILE).write_text(json.dumps({"algo": "rllib_ppo", "timesteps_done": steps}))
    with pytest.raises(ValueError, match=r"timesteps_done = .* is out of range") as exc:
        read_meta(ckpt)
    assert str(ckpt / META_FILE) in str(exc.value)
    (ckpt / META_FILE).write_text(json.dumps({"algo": "rllib_ppo", "timesteps_done": 4096}))
    assert read_meta(ckpt)["timesteps_done"] == 4096


# ------------------------------------------------------------------------ SAC buffers
@pytest.fixture(scope="module")
def sac_run(tmp_path_factory):
    """A tiny SAC run (learning_starts 5000 > its 600 robot-steps: no gradient step) with
    checkpoints every 256 robot-steps (at 256 and 512)."""
    pytest.importorskip("stable_baselines3")
    out = tmp_path_factory.mktemp("sac") / "run"
    code, err = _train(["--algo", "sac", "--timesteps", "600", *TINY, "--checkpoint-every", "256",
                        "--out", str(out)])
    assert code == 0, err
    return out


@pytest.mark.slow
def test_sac_saves_its_replay_buffer_beside_the_newest_checkpoint_and_the_model(sac_run):
    from baselines.checkpoints import read_meta, replay_buffer_path

    out = sac_run
    assert replay_buffer_path(out / "model.zip") == out / "model.replay_buffer.npz"
    ckpts = sorted(out.glob("checkpoints/model_*_steps.zip"), key=lambda p: int(p.name.split("_")[1]))
    assert len(ckpts) >= 2
    buffers = sorted(out.glob("checkpoints/*.replay_buffer.npz"))
    assert buffers == [replay_buffer_path(ckpts[-1])]  # only the newest checkpoint's is kept
    with np.load(buffers[0], allow_pickle=False) as z:  # saved in the callback of step 512, before
        assert int(z["num_timesteps"]) == 512 and int(z["pos"]) == 512 // 4 - 1  # SB3 stores that step
    data, _ = read_meta(out / "model.zip")
    with np.load(out / "model.replay_buffer.npz", allow_pickle=False) as z:
        n_envs = int(z["n_envs"])
        assert n_envs == 4 and int(z["num_timesteps"]) == data["num_timesteps"] == 600
        # one row per step of all sub-envs: the filled rows are the steps taken
        assert int(z["pos"]) == z["observations"].shape[0] == 600 // n_envs and not bool(z["full"])
        assert z["observations"].shape[1] == n_envs and np.abs(z["observations"]).sum() > 0


@pytest.mark.slow
def test_sac_resumes_with_its_replay_buffer(sac_run, tmp_path):
    from baselines.checkpoints import load_model, load_replay_buffer
    from baselines.training import make_vec_env

    out = sac_run
    model, meta = load_model(out / "model.zip", env=make_vec_env(meta_options(out), 1, 0))
    assert model.replay_buffer.pos == 0  # SB3 loads a model with an empty buffer
    message = load_replay_buffer(model, out / "model.zip")
    assert message.startswith("replay buffer of 600 transitions loaded from")
    with np.load(out / "model.replay_buffer.npz", allow_pickle=False) as z:
        n = int(z["pos"])
        assert model.replay_buffer.pos == n
        for key in ("observations", "next_observations", "actions", "rewards", "dones"):
            assert np.array_equal(getattr(model.replay_buffer, key)[:n], z[key]), key
    # a buffer of another step count is not used, and the run says why
    other = tmp_path / "model.zip"
    other.write_bytes((out / "model.zip").read_bytes())
    ckpt = sorted(out.glob("checkpoints/*.replay_buffer.npz"))[-1]
    (tmp_path / "model.replay_buffer.npz").write_bytes(ckpt.read_bytes())
    model, _ = load_model(other, env=make_vec_env(meta_options(out), 1, 0))
    message = load_replay_buffer(model, other)
    assert "not used (it is of step" in message and model.replay_buffer.pos == 0
    (tmp_path / "model.replay_buffer.npz").unlink()
    assert "no model.replay_buffer.npz beside" in load_replay_buffer(model, other)
    # through train.py --resume, in a copy of the run: the new checkpoint's buffer replaces the old one
    import shutil

    run = tmp_path / "run"
    shutil.copytree(out, run)
    code, err = _train(["--resume", str(run), "--timesteps", "700", "--checkpoint-every", "128"])
    assert code == 0, err
    assert "replay buffer of 600 transitions loaded" in err
    assert sorted(p.name for p in (run / "checkpoints").glob("*.replay_buffer.npz")) == \
        ["model_640_steps.replay_buffer.npz"]
    with np.load(run / "model.replay_buffer.npz", allow_pickle=False) as z:
        assert int(z["num_timesteps"]) == 700 and int(z["pos"]) == 700 // 4


def meta_options(out: Path) -> dict:
    from baselines.checkpoints import read_meta

    return read_meta(out / "model.zip")[1]["env_options"]


def test_save_replay_buffer_is_refused_for_ppo_and_for_rllib(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    from baselines import training

    out = tmp_path / "run"
    assert training.main(["--save-replay-buffer", *TINY, "--timesteps", "100", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--save-replay-buffer: --algo ppo has no replay buffer" in err and err.count("\n") == 1
    assert not out.exists()
    assert training.main(["--backend", "rllib", "--save-replay-buffer", "--out", str(out)]) == 2
    assert "--save-replay-buffer has no effect with --backend rllib" in capsys.readouterr().err

