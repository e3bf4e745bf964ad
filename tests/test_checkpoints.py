"""Crashes, resumption, bad files and bad flags of the training and comparison commands,
and the trust boundary of model files."""

import base64
import json
import os
import pickle
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from baselines import compare, training  # noqa: E402
from baselines.checkpoints import SAFE_ENTRIES, load_model, read_meta  # noqa: E402
from baselines.policies import load_policy  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--n-worlds", "1", "--n-robots", "4", "--episode-seconds", "0.5"]


def run_train(args, **kw):
    env = dict(os.environ, OMP_NUM_THREADS="1", PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, str(ROOT / "train.py"), *args], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def wait_for(pattern_dir: Path, glob: str, proc, timeout=120.0) -> list[Path]:
    t0 = time.time()
    while time.time() - t0 < timeout:
        found = sorted(pattern_dir.glob(glob))
        if found:
            return found
        if proc.poll() is not None:
            raise AssertionError(f"the run ended before {glob}: {proc.stderr.read()}")
        time.sleep(0.2)
    raise AssertionError(f"no {glob} after {timeout} s")


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory):
    out = tmp_path_factory.mktemp("tiny")
    assert training.main(["--timesteps", "600", *TINY, "--episode-seconds", "0.2", "--out", str(out)]) == 0
    return out


# ----------------------------------------------------------------- crashes and resumption
@pytest.mark.slow
def test_a_run_killed_with_sigkill_resumes_from_its_last_checkpoint(tmp_path):
    out = tmp_path / "run"
    # the total is ten times what a kill 0.3 s after the first checkpoint can reach on a
    # fast machine (about 3,000 robot-steps a second here), so the kill lands mid-run
    proc = run_train(["--timesteps", "40000", *TINY, "--checkpoint-every", "1000", "--seed", "3",
                      "--out", str(out)])
    try:
        wait_for(out / "checkpoints", "model_*_steps.zip", proc)
        time.sleep(0.3)  # maybe a second checkpoint; the kill lands anywhere
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)
    finally:
        proc.kill()
    assert proc.returncode == -signal.SIGKILL
    assert not (out / "model.zip").exists()
    ckpts = sorted((out / "checkpoints").glob("model_*_steps.zip"),
                   key=lambda p: int(p.name.split("_")[1]))
    last = ckpts[-1]
    data, meta = read_meta(last)  # a complete file: saves are atomic
    done = data["num_timesteps"]
    assert 1000 <= done < 40000 and meta["timesteps_done"] == done
    count_before = meta["obs_rms"]["count"]
    # resume the run directory: it takes the newest checkpoint and the run's own total
    res = run_train(["--resume", str(out)])
    _, err = res.communicate(timeout=300)
    assert res.returncode == 0, err
    assert f"resuming {last} at {done:,} of 40,000" in err
    final, fmeta = load_model(out / "model.zip")
    assert 40000 <= final.num_timesteps < 40000 + 4 * 2048
    # the normalisation statistics continue from the checkpoint's: one observation a step
    added = final.num_timesteps - done
    assert fmeta["obs_rms"]["count"] == pytest.approx(count_before + added, rel=0.05)
    assert fmeta["obs_rms"]["count"] > count_before + 0.9 * added
    # progress.json kept the killed run's rows up to the checkpoint and appended the rest
    rows = json.loads((out / "progress.json").read_text())["training"]
    steps = [r["timesteps"] for r in rows]
    assert steps == sorted(steps) and steps[0] <= done < steps[-1]
    assert len(fmeta["commands"]) == 2


@pytest.mark.slow
def test_sigterm_saves_a_checkpoint_with_metadata_and_exits_non_zero(tmp_path):
    out = tmp_path / "run"
    proc = run_train(["--timesteps", "1e7", *TINY, "--checkpoint-every", "500", "--out", str(out)])
    try:
        wait_for(out / "checkpoints", "model_*_steps.zip", proc)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert "SIGTERM: saving a checkpoint" in err
    _, meta = read_meta(out / "interrupted.zip")
    assert meta["interrupted"] is True
    assert json.loads((out / "config.json").read_text())["interrupted"] is True
    assert meta["env_options"]["n_robots"] == 4 and meta["obs_rms"] is not None
    # the checkpoints carry everything too
    for ck in (out / "checkpoints").glob("*.zip"):
        _, m = read_meta(ck)
        assert m["layout"] == meta["layout"] and m["action_level"] == "torque"


@pytest.mark.slow
def test_resume_refuses_flags_it_would_ignore(tiny_model, capsys):
    model = str(tiny_model / "model.zip")
    cases = [
        (["--scenario", "aggregation"], "--scenario"),
        (["--n-robots", "9"], "--n-robots"),
        (["--config", "x.yaml"], "--config"),
        (["--algo", "sac"], "trained with --algo ppo"),
        (["--n-worlds", "3"], "--n-worlds 3"),
        (["--timesteps", "10"], "larger --timesteps"),
    ]
    for extra, message in cases:
        assert training.main(["--resume", model, *extra]) == 2, extra
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err and err.count("\n") == 1, err


# ------------------------------------------------------------------------ bad flags
@pytest.mark.parametrize("flags, name", [
    (["--n-worlds", "0"], "--n-worlds"),
    (["--timesteps", "-5"], "--timesteps"),
    (["--timesteps", "0"], "--timesteps"),
    (["--episode-seconds", "nan"], "--episode-seconds"),
    (["--range-noise", "inf"], "--range-noise"),
])
def test_bad_numbers_are_refused_before_anything_is_written(tmp_path, capsys, flags, name):
    out = tmp_path / "never"
    with pytest.raises(SystemExit) as exc:
        training.main([*flags, "--out", str(out)])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert name in err and "Traceback" not in err
    assert not out.exists()


def test_config_errors_are_one_line_and_leave_no_directory(tmp_path, capsys):
    out = tmp_path / "never"
    bad_yaml = tmp_path / "bad.yaml"
    bad_yaml.write_text("torque: [unclosed\n")
    unknown = tmp_path / "unknown.yaml"
    unknown.write_text("torque:\n  n_timesteps: 100\n  learning_rat: 0.1\n")
    evil = tmp_path / "evil.yaml"
    marker = tmp_path / "pwned"
    evil.write_text("torque:\n  n_timesteps: 100\n"
                    f"  policy_kwargs: \"__import__('os').system('touch {marker}')\"\n")
    for cfg, message in [(tmp_path / "missing.yaml", "no such file"), (bad_yaml, "not valid YAML"),
                         (unknown, "learning_rat"), (evil, "not allowed")]:
        assert training.main(["--config", str(cfg), *TINY, "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert message in err and str(cfg.name) in err and err.count("\n") == 1, err
        assert not out.exists()
    assert not marker.exists()


def test_policy_kwargs_are_parsed_without_eval():
    import torch.nn as nn

    parsed = training.parse_policy_kwargs(
        "dict(net_arch=dict(pi=[64, 64], vf=[32]), log_std_init=-1.5, activation_fn=nn.Tanh, "
        "ortho_init=False)")
    assert parsed == {"net_arch": {"pi": [64, 64], "vf": [32]}, "log_std_init": -1.5,
                      "activation_fn": nn.Tanh, "ortho_init": False}
    assert training.parse_policy_kwargs("{'net_arch': [8]}") == {"net_arch": [8]}
    for expr in ["__import__('os').getcwd()", "dict(net_arch=open('x'))", "nn.Module", "dict(**{'a': 1})",
                 "[1, 2]", "dict(a=(lambda: 1)())", "dict(a=nn.ReLU())"]:
        with pytest.raises(ValueError, match="policy_kwargs"):
            training.parse_policy_kwargs(expr)


# ------------------------------------------------------------------------ bad files
def _rewrite_data(src: Path, dst: Path, edit) -> None:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            payload = zin.read(item.filename)
            if item.filename == "data":
                d = json.loads(payload)
                edit(d)
                payload = json.dumps(d).encode()
            zout.writestr(item, payload)


class _Plant:
    """A pickle that writes a file when it is unpickled."""

    def __init__(self, path):
        self.path = str(path)

    def __reduce__(self):
        return (Path.touch, (Path(self.path),))


def test_model_files_that_are_not_ours_are_refused_by_name(tiny_model, tmp_path, capsys):
    good = tiny_model / "model.zip"
    text = tmp_path / "notes.zip"
    text.write_text("not a zip")
    truncated = tmp_path / "truncated.zip"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    no_meta = tmp_path / "no_meta.zip"
    _rewrite_data(good, no_meta, lambda d: d.pop("swarm_env_meta"))
    wrong_meta = tmp_path / "wrong_meta.zip"
    _rewrite_data(good, wrong_meta, lambda d: d["swarm_env_meta"].update(action_level="flying"))
    marker = tmp_path / "unpickled"
    evil = tmp_path / "evil.zip"
    blob = base64.b64encode(pickle.dumps(_Plant(marker))).decode()
    _rewrite_data(good, evil, lambda d: d.update(hook={":type:": "<class 'x'>", ":serialized:": blob}))
    # the replacement list really covers what SB3 pickles: the good file needs nothing else
    data, _ = read_meta(good)
    assert {k for k, v in data.items() if isinstance(v, dict) and ":serialized:" in v} <= SAFE_ENTRIES
    cases = [(text, "not a valid zip"), (truncated, "model file"), (no_meta, "no swarm_env metadata"),
             (wrong_meta, "action_level"), (evil, "refusing to unpickle ['hook']"),
             (tmp_path / "missing.zip", "no such model file")]
    for path, message in cases:
        with pytest.raises((ValueError, FileNotFoundError)) as exc:
            load_policy(path)
        assert str(path) in str(exc.value) and message in str(exc.value), exc.value
        out = tmp_path / f"cmp_{path.stem}"
        assert compare.main(["--policies", "reference", str(path), "--seeds", "1", "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert message in err and "Traceback" not in err and err.count("\n") == 1, err
        assert not out.exists()
        assert training.main(["--resume", str(path), "--timesteps", "5000", "--out", str(out)]) == 2
        assert message in capsys.readouterr().err and not out.exists()
    assert not marker.exists()  # nothing was unpickled
    # the evil entry would have run on a plain SB3 load: the test's pickle is live
    pickle.loads(base64.b64decode(blob))
    assert marker.exists()


@pytest.mark.parametrize("key", sorted(SAFE_ENTRIES | {"hook", "policy_kwargs", "seed"}))
def test_no_planted_pickle_runs_whatever_entry_it_hides_in(tiny_model, tmp_path, key):
    """A live pickle under any entry, allowed or not, is either replaced by our object or
    refused: it never runs."""
    marker = tmp_path / "unpickled"
    blob = base64.b64encode(pickle.dumps(_Plant(marker))).decode()
    evil = tmp_path / "evil.zip"
    _rewrite_data(tiny_model / "model.zip", evil,
                  lambda d: d.update({key: {":type:": "<class 'x'>", ":serialized:": blob}}))
    try:
        load_policy(evil)
    except ValueError as exc:
        assert "refusing to unpickle" in str(exc) or "cannot be loaded" in str(exc), exc
    assert not marker.exists(), key


def test_a_tanh_policy_saves_and_loads_without_unpickling(tmp_path):
    cfg = tmp_path / "tanh.yaml"
    cfg.write_text("torque:\n  n_timesteps: 300\n  normalize: true\n  n_steps: 16\n  batch_size: 64\n"
                   "  policy_kwargs: \"dict(net_arch=[8], activation_fn=nn.Tanh)\"\n  clip_range_vf: 0.3\n")
    out = tmp_path / "run"
    assert training.main(["--config", str(cfg), *TINY, "--episode-seconds", "0.2", "--out", str(out)]) == 0
    data, _ = read_meta(out / "model.zip")
    assert ":serialized:" in data["policy_kwargs"]  # SB3 pickled the class: we replace it
    model, _ = load_model(out)
    import torch.nn as nn

    assert model.policy_kwargs["activation_fn"] is nn.Tanh and model.clip_range_vf(1.0) == pytest.approx(0.3)


def test_a_directory_stands_for_its_model_and_the_zip_suffix_is_not_doubled(tiny_model, tmp_path):
    pol = load_policy(tiny_model)
    assert pol.name == tiny_model.name
    a = np.zeros((2, pol.meta["layout"]["size"]), np.float32)
    np.testing.assert_array_equal(pol.predict(a)[0], load_policy(tiny_model / "model.zip").predict(a)[0])
    with pytest.raises(FileNotFoundError, match=r"x\.zip: no such model file"):
        load_policy(tmp_path / "x.zip")
    with pytest.raises(FileNotFoundError, match="no model.zip"):
        load_policy(tmp_path)


def test_a_run_directory_resumes_from_the_model_trained_furthest(tiny_model, tmp_path):
    from baselines.checkpoints import resolve_model_path

    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    good = tiny_model / "model.zip"
    done = read_meta(good)[0]["num_timesteps"]
    # an old interrupted.zip beside a newer checkpoint, as after a resumed run was killed
    _rewrite_data(good, run / "interrupted.zip", lambda d: d.update(num_timesteps=done // 2))
    _rewrite_data(good, run / "checkpoints" / "model_10_steps.zip", lambda d: d.update(num_timesteps=10))
    (run / "checkpoints" / f"model_{done}_steps.zip").write_bytes(good.read_bytes())
    assert resolve_model_path(run) == run / "checkpoints" / f"model_{done}_steps.zip"
    assert resolve_model_path(run / "checkpoints") == run / "checkpoints" / f"model_{done}_steps.zip"


def test_incomplete_metadata_and_backend_flags_are_refused_in_one_line(tiny_model, tmp_path, capsys):
    bad = tmp_path / "no_eps.zip"
    _rewrite_data(tiny_model / "model.zip", bad, lambda d: d["swarm_env_meta"]["obs_rms"].pop("epsilon"))
    with pytest.raises(ValueError, match="no_eps.zip: wrong swarm_env metadata: obs_rms"):
        load_policy(bad)
    for argv, message in [(["--ray-address", "auto"], "--ray-address has no effect with --backend sb3"),
                          (["--num-env-runners", "2"], "--num-env-runners has no effect"),
                          (["--timesteps", "0.5"], "less than one robot-step")]:
        assert training.main([*argv, *TINY, "--out", str(tmp_path / "never")]) == 2
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, err
        assert not (tmp_path / "never").exists()
