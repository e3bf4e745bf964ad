"""Bad input gets one clear error naming the file, array or option.

Trajectory files that are missing, not archives, truncated, corrupt or inconsistent;
non-finite trajectories handed to the metrics; length options so large that positions
would not stay finite; and the command lines, which fail in one line (no traceback) before
they simulate or create anything.
"""

import dataclasses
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
from baselines import figures, reproduce
from swarm_env import engine
from swarm_env.config import EPISODE_SECONDS_MAX, MAX_CYCLES, RewardParams, SensorNoise, make_task
from swarm_env.metrics import trajectory_metrics
from swarm_env.params import INIT_RADIUS_MIN, LENGTH_MAX, MU_MIN, START_DENSITY_MAX
from swarm_env.sim import Trajectory

ROOT = Path(__file__).resolve().parents[1]
N = 3


# ------------------------------------------------------------------ Trajectory.load
@pytest.fixture(scope="module")
def traj() -> Trajectory:
    return se.simulate(se.SwarmConfig.scenario("formation", n_robots=N), 0.1, seed=0)


@pytest.fixture()
def saved(traj, tmp_path) -> tuple[Path, dict[str, np.ndarray]]:
    """A trajectory saved by ``Trajectory.save`` and its arrays as read back by numpy."""
    path = traj.save(tmp_path / "traj.npz")
    with np.load(path) as z:
        return path, {k: z[k] for k in z.files}


def write(path: Path, arrays: dict[str, np.ndarray], **changes) -> Path:
    """``arrays`` with ``changes`` (``None`` drops one) written to ``path`` as ``.npz``."""
    out = dict(arrays)
    for name, value in changes.items():
        if value is None:
            out.pop(name)
        else:
            out[name] = value
    np.savez(path, **out)
    return path


def test_the_saved_trajectory_loads(saved, traj):
    path, _ = saved
    back = Trajectory.load(path)
    np.testing.assert_array_equal(back.x, traj.x)
    assert back.swarm_config == traj.swarm_config


def test_a_missing_file_raises_file_not_found_naming_it(tmp_path):
    path = tmp_path / "nowhere.npz"
    with pytest.raises(FileNotFoundError, match="nowhere.npz"):
        Trajectory.load(path)


@pytest.mark.parametrize("content", [b"t,x,y\n0.0,1.0,2.0\n", b"", b"\x93NUMPY\x01\x00v\x00"],
                         ids=["text", "empty", "npy"])
def test_a_file_that_is_no_archive_is_refused_naming_it(tmp_path, content):
    path = tmp_path / "notes.npz"
    path.write_bytes(content)
    with pytest.raises(ValueError, match="notes.npz: not a trajectory .npz archive"):
        Trajectory.load(path)


def test_a_directory_is_refused_naming_it(tmp_path):
    (tmp_path / "run.npz").mkdir()
    with pytest.raises(ValueError, match="run.npz: not a file"):
        Trajectory.load(tmp_path / "run.npz")


def test_a_truncated_archive_is_refused_naming_the_file(saved, tmp_path):
    path, _ = saved
    data = path.read_bytes()
    cut = tmp_path / "cut.npz"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="cut.npz: not a readable .npz archive"):
        Trajectory.load(cut)


@pytest.mark.parametrize("damage", ["truncated", "garbage"])
def test_a_damaged_member_is_refused_naming_the_file_and_the_array(saved, tmp_path, damage):
    path, _ = saved
    bad = tmp_path / "bad.npz"
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(bad, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename == "psi.npy":
                data = data[: len(data) // 2] if damage == "truncated" else b"not an array" * 10
            dst.writestr(item, data)
    with pytest.raises(ValueError, match=r"bad.npz: array 'psi' cannot be read"):
        Trajectory.load(bad)


def test_an_object_array_is_refused_naming_it(saved, tmp_path):
    path, arrays = saved
    objects = np.empty(arrays["x"].shape, dtype=object)
    objects[...] = 1.0
    with pytest.raises(ValueError, match=r"obj.npz: array 'x' cannot be read.*Python objects"):
        Trajectory.load(write(tmp_path / "obj.npz", arrays, x=objects))


@pytest.mark.parametrize("name", ["t", "x", "psi", "q_dot", "clipped", "config"])
def test_a_missing_array_is_refused_naming_it(saved, name):
    path, arrays = saved
    with pytest.raises(ValueError, match=f"traj.npz: array '{name}' is missing"):
        Trajectory.load(write(path, arrays, **{name: None}))


def test_a_trajectory_without_body_records_loads(saved):
    path, arrays = saved
    drop = dict.fromkeys(["body", "slip", "slip_speed", "contact_force", "overlap"])
    back = Trajectory.load(write(path, arrays, **drop))
    assert back.slip is None and back.body is None


def test_body_records_come_all_or_none(saved):
    path, arrays = saved
    with pytest.raises(ValueError, match=r"traj.npz: array\(s\) \['slip_speed'\] are missing"):
        Trajectory.load(write(path, arrays, slip_speed=None))


@pytest.mark.parametrize("name, cut", [
    ("x", np.s_[:-1]),            # one sample short of t
    ("beta", np.s_[:, :-1]),      # one robot short of the config
    ("q", np.s_[..., :1]),        # one wheel
    ("body", np.s_[..., :2]),     # (U, V) without the yaw rate
    ("overlap", np.s_[1:]),
])
def test_an_array_of_the_wrong_shape_is_refused_naming_it_and_the_lengths(saved, name, cut):
    path, arrays = saved
    a = arrays[name][cut]
    T = arrays["t"].size
    with pytest.raises(ValueError) as info:
        Trajectory.load(write(path, arrays, **{name: a}))
    msg = str(info.value)
    assert f"traj.npz: array '{name}' has shape {a.shape}" in msg
    assert f"t has {T} samples and the config {N} robots" in msg


def test_arrays_that_agree_with_each_other_but_not_with_the_config_are_refused(saved):
    path, arrays = saved
    cfg = json.loads(str(arrays["config"]))
    cfg["swarm"]["n_robots"] = N + 1
    with pytest.raises(ValueError, match=f"array 'x' has shape .* the config {N + 1} robots"):
        Trajectory.load(write(path, arrays, config=np.array(json.dumps(cfg))))


@pytest.mark.parametrize("name, dtype, kind", [
    ("clipped", float, "bool"), ("n_neighbours", float, "integer"), ("x", np.int64, "float"),
    ("t", np.int64, None), ("u", "U3", "float"),
])
def test_an_array_of_the_wrong_dtype_is_refused_naming_it(saved, name, dtype, kind):
    path, arrays = saved
    with pytest.raises(ValueError, match=f"traj.npz: array '{name}'") as info:
        Trajectory.load(write(path, arrays, **{name: arrays[name].astype(dtype)}))
    assert str(np.dtype(dtype)) in str(info.value)
    if kind:
        assert f"a {kind} array is needed" in str(info.value)


@pytest.mark.parametrize("t", [np.zeros(0), np.zeros((2, 2))])
def test_a_time_axis_of_the_wrong_shape_is_refused(saved, t):
    path, arrays = saved
    with pytest.raises(ValueError, match="traj.npz: array 't' must be a non-empty 1-D float array"):
        Trajectory.load(write(path, arrays, t=t))


@pytest.mark.parametrize("change", ["nan", "repeat", "reverse"])
def test_a_time_axis_that_is_not_finite_and_increasing_is_refused(saved, change):
    path, arrays = saved
    t = arrays["t"].copy()
    if change == "nan":
        t[3] = np.nan
    elif change == "repeat":
        t[3] = t[2]
    else:
        t = t[::-1].copy()
    with pytest.raises(ValueError, match="traj.npz: array 't' must be finite and increasing"):
        Trajectory.load(write(path, arrays, t=t))


@pytest.mark.parametrize("config, says", [
    ("{not json", "is not valid JSON"),
    ("[1, 2]", "must hold a JSON object"),
    ('{"swarm": {"delta": NaN}}', "SwarmParams.delta = nan"),
    ('{"pd": {"k_p": Infinity}}', "PDParams.k_p = inf"),
    ('{"swarm": {"delta": "1.5"}}', "SwarmParams.delta"),
    ('{"swarm": {"colour": 1}}', "colour"),
    ('{"robot": 5}', "not a valid SwarmConfig"),
])
def test_a_config_that_does_not_validate_is_refused_naming_it(saved, config, says):
    path, arrays = saved
    with pytest.raises(ValueError, match="traj.npz: array 'config'") as info:
        Trajectory.load(write(path, arrays, config=np.array(config)))
    assert says in str(info.value)


def test_a_config_that_is_not_a_string_is_refused(saved):
    path, arrays = saved
    with pytest.raises(ValueError, match="traj.npz: array 'config' must be a JSON string"):
        Trajectory.load(write(path, arrays, config=np.arange(3)))


def test_an_infinite_parameter_where_allowed_loads(traj, tmp_path):
    # the paper's DPD has no angular ramp: beta_acc_max = inf is saved as JSON "Infinity"
    cfg = traj.swarm_config.replace(dpd=se.DPDParams(beta_acc_max=math.inf))
    tr = Trajectory(**{**vars(traj), "config": cfg.to_dict()})
    back = Trajectory.load(tr.save(tmp_path / "ideal.npz"))
    assert back.swarm_config.dpd.beta_acc_max == math.inf


# ------------------------------------------------------------------ trajectory_metrics
@pytest.mark.parametrize("name, index, value", [
    ("x", (4, 1), np.nan), ("e_delta", (2, 0), np.inf), ("q_dot", (1, 2, 1), -np.inf),
    ("t", (5,), np.nan), ("u", (3, 0, 0), np.nan), ("slip", (0, 2), np.nan), ("body", (6, 1, 2), np.inf),
])
def test_metrics_refuse_a_non_finite_array_naming_it_and_the_first_bad_index(traj, name, index, value):
    arr = getattr(traj, name).copy()
    arr[index] = value
    later = tuple(i + 1 if k == 0 else i for k, i in enumerate(index))  # a second bad entry, later
    if later[0] < arr.shape[0]:
        arr[later] = np.nan
    bad = Trajectory(**{**vars(traj), name: arr})
    with pytest.raises(ValueError, match=re.escape(f"array '{name}' holds {value!r} at index {index} ")):
        trajectory_metrics(bad)


def test_metrics_of_a_finite_trajectory_are_computed(traj):
    m = trajectory_metrics(traj)
    assert m["n_robots"] == N and math.isfinite(m["lyapunov_final_mean"])


@pytest.mark.parametrize("tol", [np.nan, -0.1, 0.0, np.inf])
def test_metrics_refuse_a_tolerance_that_is_not_positive_and_finite(traj, tol):
    with pytest.raises(ValueError, match="trajectory_metrics.tol"):
        trajectory_metrics(traj, tol=tol)


# ------------------------------------------------------------------ bounded lengths
@pytest.mark.parametrize("option, value, owner, allowed", [
    ("init_radius", 1e5, "SwarmParams", f"[{INIT_RADIUS_MIN}, {LENGTH_MAX}]"),
    ("init_radius", 1e-4, "SwarmParams", f"[{INIT_RADIUS_MIN}, {LENGTH_MAX}]"),
    ("delta", 1e5, "SwarmParams", f"[0.0, {LENGTH_MAX}]"),
    ("sensing_range", 1e300, "SwarmParams", f"(0.0, {LENGTH_MAX}]"),
    ("init_min_separation", 2e4, "SwarmParams", f"[0.0, {LENGTH_MAX}]"),
    ("arena_size", 1e5, "PhysicsParams", f"(0.0, {LENGTH_MAX}]"),
    ("range_noise", 1e5, "SensorNoise", f"[0.0, {LENGTH_MAX}]"),
    ("bearing_noise", 4.0, "SensorNoise", f"[0.0, {math.pi}]"),
    ("mu", 1e-9, "PhysicsParams", f"0 or [{MU_MIN}, 1000.0]"),
    ("episode_seconds", 1e10, "swarm_env", f"(0.0, {EPISODE_SECONDS_MAX}]"),
    ("max_cycles", 10**400, "TaskParams", f"[1, {MAX_CYCLES}]"),
], ids=lambda v: v if isinstance(v, str) else None)
def test_unbounded_options_are_bounded_naming_the_option_value_and_range(option, value, owner, allowed):
    kwargs = {option: value}
    if option == "sensing_range":
        kwargs["allow_any_range"] = True
    with pytest.raises(ValueError) as info:
        se.parallel_env(**kwargs)
    msg = str(info.value)
    assert f"{owner}.{option} = " in msg
    assert "out of range" in msg and f"allowed {allowed}" in msg


@pytest.mark.parametrize("field, value", [("w_speed", 1e7), ("speed_scale", 1e-7), ("angle_scale", 1e7)])
def test_reward_weights_and_scales_are_bounded(field, value):
    with pytest.raises(ValueError, match=f"RewardParams.{field} = .* out of range"):
        se.parallel_env(reward={field: value})
    assert RewardParams(**{field: RewardParams.SCALE_MIN if "scale" in field else RewardParams.WEIGHT_MAX})


@pytest.mark.parametrize("randomize, field, allowed", [
    ({"traction": (1e-200, 1.0)}, "traction", "[0.001, 1000.0]"),  # a traction limit that underflows
    ({"mass": (1.0, 1e300)}, "mass", "[1.0, 1000.0]"),
    ({"friction": 0.9995}, "friction", "[0.0, 0.999]"),
])
def test_randomisation_factors_are_bounded(randomize, field, allowed):
    with pytest.raises(ValueError) as info:
        se.parallel_env(randomize=randomize)
    msg = str(info.value)
    assert f"Randomization.{field} = " in msg and f"allowed {allowed}" in msg


def test_episode_seconds_is_checked_even_when_max_cycles_overrides_it():
    with pytest.raises(ValueError, match="episode_seconds"):
        make_task(max_cycles=10, episode_seconds=-1.0)
    with pytest.raises(TypeError, match="episode_seconds"):
        make_task(max_cycles=10, episode_seconds="30")
    assert make_task(max_cycles=10, episode_seconds=5.0).max_cycles == 10


def test_the_largest_lengths_still_run_finite():
    # the arena must hold the start disc, so the largest start comes without walls
    env = se.parallel_env(n_robots=3, delta=LENGTH_MAX, sensing_range=LENGTH_MAX, allow_any_range=True,
                          init_radius=LENGTH_MAX, range_noise=LENGTH_MAX, max_cycles=5)
    obs, infos = env.reset(seed=0)
    for _ in range(5):
        obs, rewards, *_, infos = env.step({a: np.ones(2, np.float32) for a in env.agents})
        assert np.all(np.isfinite(np.stack(list(obs.values()))))
        assert np.all(np.isfinite(list(rewards.values())))
    assert np.abs(env.state()[:, :2]).max() <= LENGTH_MAX + 1.0


def test_a_start_disc_too_small_for_the_swarm_is_refused_at_construction():
    # refused even though every reset could give its positions: a reset without them would fail
    with pytest.raises(ValueError) as info:
        se.parallel_env(n_robots=8, init_min_separation=5.0, max_cycles=5)
    msg = str(info.value)
    assert "SwarmParams.init_radius = 1.5" in msg and "n_robots = 8" in msg and "separation of 5.0 m" in msg
    assert "allowed init_radius >= 11.19" in msg  # 2.5 m · √(8 / 0.4) = 11.18 rounded up


@pytest.mark.parametrize("n, sep", [(2, 0.15), (21, 0.15), (2000, 0.15), (50, 1.0)])
def test_a_start_disc_is_refused_below_the_bound_it_names_and_drawn_at_it(n, sep):
    """N = 2,000 in a 4.8 m disc (42 % of it covered) used to fail at reset; now construction
    refuses it, and the bound the message names constructs and draws."""
    kw = dict(n_robots=n, init_min_separation=sep, delta=1.5, max_cycles=1)
    with pytest.raises(ValueError, match="init_radius") as info:
        make_task(init_radius=0.9 * 0.5 * sep * math.sqrt(n / START_DENSITY_MAX), **kw)
    bound = float(str(info.value).rsplit(">=", 1)[1])
    assert bound == pytest.approx(0.5 * sep * math.sqrt(n / START_DENSITY_MAX), rel=1e-3)
    task = make_task(init_radius=bound, **kw)
    from swarm_env.metrics import pair_distances

    for seed in range(2 if n >= 2000 else 5):
        rng = np.random.default_rng(seed)
        p = engine.sample_positions(task.config.swarm, task.config.robot.diameter, rng)
        assert pair_distances(p[None]).min() >= sep and np.hypot(*p.T).max() <= bound


def test_the_start_disc_bound_holds_for_the_largest_swarm_of_a_range():
    with pytest.raises(ValueError, match="n_robots = 300"):
        make_task(n_robots=(2, 300), init_radius=1.5)
    assert make_task(n_robots=(2, 300), init_radius=2.1).n_min == 2


def test_the_goal_outside_the_arena_is_refused_naming_both_options():
    with pytest.raises(ValueError) as info:
        make_task(scenario="obstacles", arena_size=12.0)
    msg = str(info.value)
    assert "goal_distance = 9.0" in msg and "arena_size = 12.0" in msg
    assert "allowed arena_size >= 21" in msg and "goal_distance <= 4.5" in msg
    make_task(scenario="obstacles", arena_size=21.0)  # the goal region touches the walls
    make_task(scenario="obstacles", arena_size=12.0, goal_distance=4.5, obstacle_field=(2.0, 2.6, 2.5),
              n_obstacles=2)
    with pytest.raises(ValueError, match="goal_distance"):
        make_task(scenario="obstacles", arena_size=20.9)
    make_task(arena_size=12.0)  # no goal, no constraint


@pytest.mark.parametrize("n_obstacles", [9, 12, 20, 64])  # docs/env.md: 8 accepted, 9 not
def test_an_obstacle_layout_that_cannot_be_placed_is_refused_at_construction(n_obstacles):
    with pytest.raises(ValueError) as info:
        make_task(scenario="obstacles", n_obstacles=n_obstacles)
    msg = str(info.value)
    assert f"ScenarioParams.n_obstacles = {n_obstacles}" in msg and "obstacle_gap" in msg
    placed = int(re.search(r"fitted only (\d+) obstacle", msg).group(1))
    assert placed < n_obstacles


def layout_ok(task, rows) -> bool:
    """Every gap of ScenarioParams.obstacle_gap, computed from the rows alone."""
    sc = task.scenario
    x, y, rad = rows[:, 1], rows[:, 2], rows[:, 3]
    gap = np.hypot(x[:, None] - x, y[:, None] - y) - rad[:, None] - rad
    np.fill_diagonal(gap, np.inf)
    start = np.hypot(x, y) - rad - (task.config.swarm.init_radius + task.config.robot.diameter)
    goal = np.hypot(x - sc.goal_distance, y) - rad - sc.goal_radius
    x0, x1, half = sc.obstacle_field
    inside = (x0 <= x) & (x <= x1) & (np.abs(y) <= half)
    return bool(gap.min() >= sc.obstacle_gap and start.min() >= sc.obstacle_gap
                and goal.min() >= sc.obstacle_gap and inside.all() and (rows[:, 0] == 0).all())


@pytest.mark.parametrize("n_obstacles", [6, 8])
def test_an_accepted_obstacle_layout_places_at_every_reset(n_obstacles):
    task = make_task(scenario="obstacles", n_obstacles=n_obstacles)
    for seed in range(20):
        rows = engine.place_obstacles(task, np.random.default_rng(seed))
        assert rows.shape == (n_obstacles, 5) and layout_ok(task, rows)
    env = se.parallel_env(scenario="obstacles", n_obstacles=n_obstacles)
    for seed in range(3):
        env.reset(seed=seed)


def test_a_layout_attempt_that_finds_no_room_restarts_deterministically():
    """A first attempt that fails (found by search for a crowded field) is followed by a
    fresh layout from the same generator: valid, and the same for the same seed."""
    task = make_task(scenario="obstacles", n_obstacles=8)
    sc = dataclasses.replace(task.scenario, n_obstacles=10)  # 65 % of first attempts fail
    crowded = SimpleNamespace(scenario=sc, config=task.config)
    reach = engine._start_reach(task)
    seed = next(s for s in range(100) if engine._layout_attempt(sc, reach, np.random.default_rng(s))[1] < 10)
    rows = engine.place_obstacles(crowded, np.random.default_rng(seed))
    assert layout_ok(crowded, rows) and rows.shape == (10, 5)
    np.testing.assert_array_equal(rows, engine.place_obstacles(crowded, np.random.default_rng(seed)))


def test_a_first_attempt_that_succeeds_is_the_layout_of_old():
    """Restarts change nothing where the first attempt succeeds: the same draws, in order."""
    task = make_task(scenario="obstacles")
    rng = np.random.default_rng(3)
    first, placed = engine._layout_attempt(task.scenario, engine._start_reach(task), np.random.default_rng(3))
    assert placed == 6
    np.testing.assert_array_equal(engine.place_obstacles(task, rng), first)


def test_sensor_noise_bounds_are_the_documented_ones():
    assert SensorNoise(range_noise=LENGTH_MAX, bearing_noise=math.pi).active


# ------------------------------------------------------------------ command lines
def one_line_error(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


@pytest.mark.parametrize("argv, says", [
    (["--seconds", "nan"], "--seconds"),
    (["--seconds", "inf"], "--seconds"),
    (["--seconds", "-1"], "--seconds"),
    (["--seconds", "0"], "--seconds"),
    (["--seconds", "1e9"], "allowed [0.01, 600] s"),
    (["--seconds", "abc"], "invalid number of seconds 'abc'"),
    (["--seeds", "-1"], "invalid seed -1"),
    (["--seeds", "1.5"], "invalid seed '1.5'"),
    (["--seeds", "1", "1"], "repeats a seed"),
    (["--experiments", "flocking"], "--experiments"),
    (["--colour", "red"], "unrecognized arguments"),
])
def test_reproduce_refuses_bad_arguments_in_one_line_before_creating_the_output(tmp_path, capsys, argv, says):
    out = tmp_path / "deep" / "out"
    with pytest.raises(SystemExit) as info:
        reproduce.main(["--out", str(out), *argv])
    assert info.value.code == 2
    line = one_line_error(capsys.readouterr().err)
    assert line.startswith("python -m baselines.reproduce: error:") and says in line
    assert not out.exists() and not out.parent.exists()


@pytest.mark.parametrize("main", [reproduce.main, figures.main], ids=["reproduce", "figures"])
def test_an_output_path_that_is_a_file_is_refused_in_one_line(tmp_path, capsys, main):
    out = tmp_path / "out"
    out.write_text("a file")
    with pytest.raises(SystemExit) as info:
        main(["--out", str(out)])
    assert info.value.code == 2
    assert "is not a directory" in one_line_error(capsys.readouterr().err)


def test_figures_refuses_a_bad_seed_in_one_line(tmp_path, capsys):
    out = tmp_path / "figs"
    with pytest.raises(SystemExit) as info:
        figures.main(["--out", str(out), "--seed", "-3"])
    assert info.value.code == 2
    assert "invalid seed -3" in one_line_error(capsys.readouterr().err)
    assert not out.exists()


def test_reproduce_runs_without_figures(tmp_path, capsys):
    out = tmp_path / "paper"
    argv = ["--out", str(out), "--seconds", "0.05", "--seeds", "0", "--experiments", "formation",
            "--no-figures"]
    assert reproduce.main(argv) == 0
    assert (out / "formation" / "seed_0" / "trajectory.npz").is_file()
    assert (out / "report.md").is_file()
    assert not list((out / "formation" / "seed_0").glob("*.png"))


#: Runs a module as ``python -m`` would, with ``import matplotlib`` failing.
NO_MATPLOTLIB = """
import importlib.abc, runpy, sys

class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name == "matplotlib" or name.startswith("matplotlib."):
            raise ImportError(f"No module named {name!r} (blocked by the test)")
        return None

sys.meta_path.insert(0, Block())
module, *sys.argv[1:] = sys.argv[1:]
sys.argv[0] = module
runpy.run_module(module, run_name="__main__", alter_sys=True)
"""


@pytest.mark.parametrize("module", ["baselines.reproduce", "baselines.figures"])
def test_a_missing_matplotlib_fails_in_one_line_before_simulating(tmp_path, module):
    out = tmp_path / "out"
    res = subprocess.run([sys.executable, "-c", NO_MATPLOTLIB, module, "--out", str(out)], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 1, res.stderr
    line = one_line_error(res.stderr)  # no progress bar either: nothing was simulated
    assert line.startswith(f"python -m {module}: error:") and "matplotlib" in line
    assert "pip install" in line
    assert not out.exists()
    assert res.stdout == ""


def test_reproduce_without_matplotlib_runs_with_no_figures(tmp_path):
    out = tmp_path / "out"
    argv = ["--out", str(out), "--seconds", "0.02", "--seeds", "0", "--experiments", "aggregation",
            "--no-figures"]
    res = subprocess.run([sys.executable, "-c", NO_MATPLOTLIB, "baselines.reproduce", *argv], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert (out / "aggregation" / "seed_0" / "metrics.json").is_file()
