"""The PettingZoo ParallelEnv: API checkers, determinism, equivalence, bad input, rendering."""

import math
import sys

import numpy as np
import pettingzoo
import pytest
from pettingzoo.test import api_test, max_cycles_test, parallel_api_test, parallel_seed_test, render_test

import swarm_env as se
from baselines.reference import reference_policy
from swarm_env.metrics import trajectory_metrics


def small(**kw):
    """A small env; its infos hold the swarm's metrics too (``infos="full"``) unless asked."""
    kw.setdefault("infos", "full")
    return se.parallel_env(n_robots=kw.pop("n_robots", 7), init_radius=kw.pop("init_radius", 1.0), **kw)


@pytest.mark.parametrize("level", ["torque", "velocity"])
def test_parallel_api(level):
    parallel_api_test(small(action_level=level), num_cycles=1000)


def test_parallel_seed_test():
    parallel_seed_test(lambda: small(range_noise=0.01, dropout=0.1, randomize={"mass": 0.3}), num_cycles=300)


def test_aec_api():
    api_test(se.env(n_robots=5, init_radius=1.0), num_cycles=300)


def test_max_cycles():
    max_cycles_test(sys.modules["swarm_env"])


def test_render():
    render_test(lambda render_mode=None: se.env(n_robots=5, init_radius=1.0, render_mode=render_mode))


def test_rgb_array_shows_robots():
    e = small(render_mode="rgb_array")
    e.reset(seed=0)
    f0 = e.render()
    assert f0.dtype == np.uint8 and f0.ndim == 3 and f0.shape[2] == 3
    pol = reference_policy(e)
    obs = e.reset(seed=0)[0]
    for _ in range(50):
        obs, *_ = e.step(pol(obs))
    f1 = e.render()
    # blue robot triangles and red start triangles are drawn, and the picture changed
    blue = np.all(f1 == np.array([31, 119, 180], np.uint8), axis=-1).sum()
    red = np.all(f1 == np.array([214, 39, 40], np.uint8), axis=-1).sum()
    assert blue > 50 and red > 50
    assert not np.array_equal(f0, f1)


def test_registry_makes_versioned_scenarios():
    p = pettingzoo.make("parallel", "swarm_env/Formation-v0", n_robots=5, init_radius=1.0)
    a = pettingzoo.make("parallel", "swarm_env/Aggregation-v0")
    assert isinstance(p, se.SwarmParallelEnv) and p.task.config.swarm.delta == 1.5
    assert a.task.config.swarm.delta == 0.15 and a.task.config.swarm.sr == 3.0
    aec = pettingzoo.make("aec", "swarm_env/Formation-v0", n_robots=5, init_radius=1.0)
    aec.reset(seed=0)
    assert aec.agents == [f"robot_{i}" for i in range(5)]
    assert p.metadata["is_parallelizable"] and "rgb_array" in p.metadata["render_modes"]


def test_long_seeded_random_rollout_is_bit_identical():
    """Our own determinism test: 600 steps of seeded random actions, noise and randomisation."""

    def rollout():
        e = small(range_noise=0.02, bearing_noise=0.02, dropout=0.1,
                  randomize={"mass": 0.3, "friction": (0.5, 2.0), "motor": 0.2}, max_cycles=600)
        rng = np.random.default_rng(123)
        obs, _ = e.reset(seed=7)
        out = [np.stack(list(obs.values()))]
        rews = []
        while e.agents:
            act = {a: rng.uniform(-1.2, 1.2, 2) for a in e.agents}
            obs, r, _, _, info = e.step(act)
            out.append(np.stack(list(obs.values())))
            rews.append(list(r.values()))
        return np.array(out), np.array(rews), e.state(), info

    o1, r1, s1, i1 = rollout()
    o2, r2, s2, i2 = rollout()
    assert o1.shape[0] == 601
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(r1, r2)
    np.testing.assert_array_equal(s1, s2)
    assert i1 == i2
    assert i1["robot_0"]["swarm_clipped_actions"] > 0  # the ±1.2 actions were clipped and counted


def test_reset_seed_none_continues_the_generator():
    e = small()
    o1 = e.reset(seed=1)[0]
    o2 = e.reset()[0]
    o3 = e.reset(seed=1)[0]
    assert not np.array_equal(o1["robot_0"], o2["robot_0"])
    np.testing.assert_array_equal(o1["robot_0"], o3["robot_0"])


@pytest.mark.parametrize("scenario", ["formation", "aggregation"])
def test_reference_policy_rollout_equals_the_simulator(scenario):
    """The env with the reference PD, reading only float32 observations, follows the
    simulator running the paper's controller directly.

    Formation: positions agree to 1e-6 m over the whole run (measured: ~1e-9 m).
    Aggregation: to 1e-6 m over the first 5 s (measured: ~2e-8 m); later the float32
    rounding can flip one proximity-zone decision (``e_δ < ε_p``) in the dense cluster, and
    the paths then differ by up to a millimetre (measured: 5e-4 m), metrics by < 1e-3.
    """
    e = se.parallel_env(scenario=scenario, episode_seconds=20.0, infos="full")
    pol = reference_policy(e)
    obs, _ = e.reset(seed=4)
    traj = se.simulate(e.task.config, 20.0, seed=4)
    k = 0
    dev = []
    while e.agents:
        obs, _, _, _, info = e.step(pol(obs))
        k += 1
        dev.append(np.abs(e.world.state.pos[0] - traj.pos[k]).max())
    assert k == len(traj.t) - 1
    exact = len(dev) if scenario == "formation" else int(5.0 / e.task.config.sim.control_period)
    assert max(dev[:exact]) < 1e-6
    assert max(dev) < 2e-3
    m = trajectory_metrics(traj)
    sw = swarm_of(info["robot_0"])
    rel = 1e-6 if scenario == "formation" else 1e-3
    for key in ["edge_error_mean", "edge_fraction_within_10pct", "neighbours_mean", "isolated_robots",
                "tracking_rmse_speed", "tracking_rmse_angle", "effort", "radius_of_gyration", "min_distance"]:
        assert sw[key] == pytest.approx(m[key], rel=rel, abs=1e-9), key
    # collisions are pair-contact onsets in both; the aggregation has hundreds of them
    assert sw["collisions"] == m["collisions"]
    if scenario == "aggregation":
        assert m["collisions"] > 50
    conv = m["convergence_time"]
    assert (sw["convergence_time"] is None) == (conv != conv)
    if sw["convergence_time"] is not None:
        assert sw["convergence_time"] == pytest.approx(conv)


def test_velocity_level_reference_equals_the_simulator():
    e = se.parallel_env(action_level="velocity", episode_seconds=15.0)
    pol = reference_policy(e)
    obs, _ = e.reset(seed=2)
    traj = se.simulate(e.task.config, 15.0, seed=2)
    k, worst = 0, 0.0
    while e.agents:
        obs, _, _, _, info = e.step(pol(obs))
        k += 1
        worst = max(worst, np.abs(e.world.state.pos[0] - traj.pos[k]).max())
        assert not any(i["action_clipped"] for i in info.values())
    assert worst < 1e-6


def test_initial_swarm_from_options_is_used():
    e = small()
    pos = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [2.0, 0.0], [2.0, 1.0], [3.0, 0.0]])
    head = np.linspace(-1, 1, 7)
    e.reset(seed=0, options={"positions": pos, "headings": head})
    st = e.state()
    np.testing.assert_allclose(st[:, :2], pos, atol=1e-6)
    np.testing.assert_allclose(st[:, 2], head, atol=1e-6)
    with pytest.raises(ValueError, match="shape"):
        e.reset(options={"positions": pos[:3]})


def test_observation_layout_decodes_physical_values():
    e = small(action_level="torque")
    obs, _ = e.reset(seed=5)
    for _ in range(20):
        obs, *_ = e.step({a: np.array([0.3, -0.2]) for a in e.agents})
    L = e.layout
    o = np.stack([obs[a] for a in e.possible_agents])
    st = e.world.state
    np.testing.assert_allclose(L.decode(o, "e_t"), st.e_t[0], rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(L.decode(o, "q_dot"), st.q_dot[0], rtol=1e-6, atol=1e-5)
    # e_vec in the robot frame has polar angle ψ
    ev = L.decode(o, "e_vec")
    psi = L.decode(o, "psi")[:, 0]
    has = np.hypot(ev[:, 0], ev[:, 1]) > 1e-6
    np.testing.assert_allclose(np.arctan2(ev[has, 1], ev[has, 0]), psi[has], atol=1e-5)
    # neighbours within SR, robot frame: their distances match the true ones
    nb = L.decode(o, "neighbours").reshape(7, L.k, 2)
    mask = L.decode(o, "neighbour_mask") > 0.5
    p = st.pos[0]
    for i in range(7):
        d_obs = np.sort(np.hypot(nb[i, mask[i], 0], nb[i, mask[i], 1]))
        d_true = np.sort(np.hypot(*(p - p[i]).T))[1 : 1 + mask[i].sum()]
        np.testing.assert_allclose(d_obs, d_true, atol=1e-5)
    space = e.observation_space("robot_0")
    assert all(space.contains(v) for v in obs.values())
    assert np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))


def test_state_layout_begins_with_pose():
    e = small()
    e.reset(seed=0)
    st = e.state()
    assert st.shape == e.state_space.shape == (7, 14)
    np.testing.assert_allclose(st[:, 0:2], e.world.state.pos[0], atol=1e-6)


def test_torque_action_is_scaled_to_the_voltage_limit():
    # (perfect grip: at the full voltage the wheels would spin on a real floor, tests/test_contact.py)
    e = small(n_robots=2, init_radius=2.0, traction=False)
    e.reset(seed=0)
    st0 = e.world.state
    e.step({"robot_0": np.array([1.0, 1.0]), "robot_1": np.array([0.0, 0.0])})
    # the first robot accelerates under u = u_max on both wheels: compare one RK4 period
    from oracle.dynamics import rk4

    cfg = e.task.config
    u = np.zeros((1, 2, 2))
    u[0, 0] = cfg.robot.motor.u_max
    expect = rk4(st0.x[..., :7], u, cfg.robot.coefficients(), cfg.sim.dt, cfg.sim.substeps)
    np.testing.assert_allclose(e.world.state.x[..., :7], expect, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_action_raises_naming_the_robot(bad):
    e = small()
    e.reset(seed=0)
    act = {a: np.zeros(2) for a in e.agents}
    act["robot_3"] = np.array([0.0, bad])
    with pytest.raises(ValueError, match="robot_3"):
        e.step(act)


def test_wrong_shapes_and_missing_agents_raise():
    e = small()
    e.reset(seed=0)
    act = {a: np.zeros(2) for a in e.agents}
    with pytest.raises(ValueError, match="shape"):
        e.step({**act, "robot_1": np.zeros(3)})
    del act["robot_2"]
    with pytest.raises(ValueError, match="robot_2"):
        e.step(act)
    with pytest.raises(ValueError, match="robot_99"):
        e.step({**{a: np.zeros(2) for a in e.agents}, "robot_99": np.zeros(2)})
    with pytest.raises(TypeError):
        e.step([np.zeros(2)] * 7)


def test_out_of_range_actions_are_clipped_and_counted():
    e = small()
    e.reset(seed=0)
    act = {a: np.zeros(2) for a in e.agents}
    act["robot_1"] = np.array([5.0, 0.0])
    _, _, _, _, info = e.step(act)
    assert info["robot_1"]["action_clipped"] and not info["robot_0"]["action_clipped"]
    assert info["robot_0"]["swarm_clipped_actions"] == 1


@pytest.mark.parametrize(
    "kwargs, exc, match",
    [
        ({"n_robots": 0}, ValueError, "n_robots"),
        ({"delta": -1.0}, ValueError, "delta"),
        ({"sensing_range": 5.0}, ValueError, "sensing_range"),
        ({"action_level": "force"}, ValueError, "action_level"),
        ({"episode_seconds": 0.0}, ValueError, "episode_seconds"),
        ({"max_cycles": 0}, ValueError, "max_cycles"),
        ({"control_period": 0.007}, ValueError, "control_period"),
        ({"dt": 0.02}, ValueError, "dt"),
        ({"k_nearest": -1}, ValueError, "k_nearest"),
        ({"range_noise": -0.1}, ValueError, "range_noise"),
        ({"dropout": 1.5}, ValueError, "dropout"),
        ({"randomize": {"mass": 1.5}}, ValueError, "mass"),
        ({"randomize": {"friction": (2.0, 0.5)}}, ValueError, "friction"),
        ({"randomize": {"motor": (1.0, 3.0)}}, ValueError, "dt"),
        ({"randomize": {"colour": 0.1}}, TypeError, "colour"),
        ({"reward": {"w_speed": -1.0}}, ValueError, "w_speed"),
        ({"scenario": "flocking"}, ValueError, "scenario"),
        ({"render_mode": "ansi"}, ValueError, "render_mode"),
        ({"colour": "red"}, TypeError, "colour"),
        ({"dpd": {"k_dp": 0.0}}, ValueError, "k_dp"),
    ],
)
def test_invalid_options_raise_at_construction(kwargs, exc, match):
    with pytest.raises(exc, match=match):
        se.parallel_env(**kwargs)


def test_step_before_reset_and_after_truncation_raise():
    e = small(max_cycles=2)
    with pytest.raises(RuntimeError):
        e.step({})
    e.reset(seed=0)
    for _ in range(2):
        e.step({a: np.zeros(2) for a in e.agents})
    assert e.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        e.step({})


def test_randomisation_and_noise_come_from_the_env_generator():
    e = small(randomize={"mass": 0.3, "motor": 0.2}, range_noise=0.05, bearing_noise=0.05)
    quiet = small(randomize={"mass": 0.3, "motor": 0.2})
    from swarm_env.dynamics import C_UPV

    def upv(env):
        return env.world.state.coef[..., C_UPV]

    o1 = e.reset(seed=3)[0]
    c1 = upv(e).copy()
    o2 = e.reset(seed=3)[0]
    np.testing.assert_array_equal(upv(e), c1)
    L = e.layout
    ev = lambda o: np.stack([L.decode(o[a], "e_vec") for a in e.possible_agents])  # noqa: E731
    np.testing.assert_array_equal(ev(o1), ev(o2))  # the noise is seeded by reset(seed)
    o3 = quiet.reset(seed=3)[0]
    np.testing.assert_array_equal(upv(quiet), c1)  # noise draws come after
    assert not np.allclose(ev(o1), ev(o3))  # ... and the noise is really there
    assert np.abs(ev(o1) - ev(o3)).max() < 0.5
    e.reset(seed=4)
    assert not np.array_equal(upv(e), c1)
    nominal = se.RobotParams().motor.u_per_volt
    assert 0.8 * nominal <= c1.min() and c1.max() <= 1.2 * nominal and np.ptp(c1) > 0


@pytest.mark.parametrize("rand", [
    {"mass": 0.9, "motor": (0.2, 0.3), "friction": (1.0, 8.0)},  # heaviest robot is the stiffest
    {"mass": (0.1, 10.0)},
    {"motor": (1.0, 3.0)},
    {"mass": 0.3, "friction": (0.5, 2.0), "motor": 0.2},  # the training ranges: accepted
])
def test_randomisation_ranges_are_checked_at_every_corner(rand):
    """The env refuses exactly the ranges that contain a robot too stiff for RK4 at dt."""
    from swarm_env.dynamics import RK4_STEP_LIMIT, stiffness

    task_dt = se.SimParams().dt
    r = se.Randomization(**rand)
    p = se.RobotParams()
    # independent check: a dense grid over the ranges, not only the corners
    grids = [np.linspace(*r.bounds(n), 7) for n in ["mass", "inertia", "friction", "motor"]]
    mesh = np.meshgrid(*grids, indexing="ij")
    c = p.coefficients(mass=mesh[0], inertia=mesh[1], friction=mesh[2], motor=mesh[3])
    too_stiff = task_dt * stiffness(c) > RK4_STEP_LIMIT
    if too_stiff:
        with pytest.raises(ValueError, match="dt"):
            se.parallel_env(randomize=rand)
    else:
        se.parallel_env(randomize=rand).reset(seed=0)


def swarm_of(info: dict) -> dict:
    """The swarm metrics of one agent's flat info dict, undefined ones as None."""
    return {k[len("swarm_"):]: (None if v == se.UNDEFINED else v) for k, v in info.items()
            if k.startswith("swarm_")}


def test_infos_are_flat_numeric_with_the_same_keys_at_reset_and_step():
    import json

    e = small(n_robots=2, init_radius=3.0)
    _, info0 = e.reset(seed=0, options={"positions": np.array([[0.0, 0.0], [30.0, 0.0]])})
    _, _, _, _, info = e.step({a: np.zeros(2) for a in e.agents})
    for infos in (info0, info):
        assert set(infos) == set(e.possible_agents)
        for d in infos.values():
            assert tuple(d) == e.info_keys  # the same keys, in the same order, for every agent
            assert all(type(v) is float and math.isfinite(v) for v in d.values())
    sw = swarm_of(info["robot_0"])
    assert sw["min_distance"] is None and sw["edge_error_mean"] is None  # nobody within reach
    assert info["robot_0"]["swarm_min_distance"] == -1.0
    json.dumps(info, allow_nan=False)
    # a swarm in reach: the same metrics are defined and non-negative, so -1 is unambiguous
    e.reset(seed=0, options={"positions": np.array([[0.0, 0.0], [1.0, 0.0]])})
    _, _, _, _, info = e.step({a: np.zeros(2) for a in e.agents})
    assert info["robot_0"]["swarm_min_distance"] == pytest.approx(1.0, abs=1e-3)
    assert info["robot_0"]["swarm_edge_error_mean"] >= 0.0


def test_default_infos_hold_the_robots_own_values_and_swarm_metrics_the_rest():
    """The default infos (``infos="robot"``): each agent's own quantities, the same values
    as the full infos; the swarm's metrics come once from ``swarm_metrics()``, equal to the
    ``swarm_`` entries of the full infos."""
    lean, full = small(infos="robot"), small()
    with pytest.raises(ValueError, match="infos = 'all'"):
        small(infos="all")
    with pytest.raises(RuntimeError, match="before reset"):
        lean.swarm_metrics()
    rng = np.random.default_rng(4)
    for e in (lean, full):
        e.reset(seed=5)
    for _ in range(30):
        act = {a: rng.uniform(-1.2, 1.2, 2) for a in lean.agents}
        _, _, _, _, li = lean.step(act)
        _, _, _, _, fi = full.step(act)
        assert tuple(lean.info_keys) == tuple(k for k in full.info_keys if not k.startswith("swarm_"))
        for a in lean.agents:
            assert tuple(li[a]) == lean.info_keys
            assert li[a] == {k: fi[a][k] for k in lean.info_keys}
        assert {f"swarm_{k}": v for k, v in lean.swarm_metrics().items()} == swarm_part(fi["robot_0"])
    assert lean.swarm_metrics()["clipped_actions"] > 0


def swarm_part(info: dict) -> dict:
    return {k: v for k, v in info.items() if k.startswith("swarm_")}


def test_swarm_metrics_are_non_negative_or_undefined_in_a_random_run():
    e = small(n_robots=6)
    e.reset(seed=3)
    rng = np.random.default_rng(0)
    for _ in range(60):
        _, _, _, _, info = e.step({a: rng.uniform(-1, 1, 2) for a in e.agents})
        for k, v in info["robot_0"].items():
            if k.startswith("swarm_"):
                assert v >= 0.0 or v == se.UNDEFINED, (k, v)


def test_rewards_follow_their_documented_terms():
    e = small(action_level="torque")
    obs, _ = e.reset(seed=0)
    st0 = e.world.state
    act = {a: np.full(2, 0.1) for a in e.agents}
    _, rew, _, _, info = e.step(act)
    st1 = e.world.state
    rp = e.task.reward
    speed = np.sum(((st0.q_dot_d - st1.q_dot)[0] / rp.speed_scale) ** 2, axis=-1)
    angle = np.sum(((st0.q_d - st1.q)[0] / rp.angle_scale) ** 2, axis=-1)
    expect = -(rp.w_speed * speed + rp.w_angle * angle + rp.w_effort * 0.02)
    np.testing.assert_allclose([rew[a] for a in e.possible_agents], expect, rtol=1e-12)
    ev = small(action_level="velocity", n_robots=3, init_radius=3.0)
    ev.reset(seed=0, options={"positions": np.array([[0.0, 0.0], [1.0, 0.0], [20.0, 0.0]])})
    _, rew, _, _, info = ev.step({a: np.zeros(2) for a in ev.agents})
    assert info["robot_2"]["reward_isolated"] == -1.0 and info["robot_0"]["reward_isolated"] == 0.0
    assert rew["robot_2"] == pytest.approx(-1.0)
    # the formation term's power: (e_δ / SR)^p
    for p in (1.0, 2.0, 3.0):
        ef = small(action_level="velocity", reward={"formation_power": p, "w_formation": 2.0})
        ef.reset(seed=1)
        _, _, _, _, info = ef.step({a: np.zeros(2) for a in ef.agents})
        sr = ef.task.config.swarm.sr
        assert max(info[a]["e_delta"] for a in ef.agents) > 0.1
        for a in ef.agents:
            want = -2.0 * (info[a]["e_delta"] / sr) ** p
            assert info[a]["reward_formation"] == pytest.approx(want, rel=1e-12)
    # the bad-edge term: w_edges times the share of the robot's true edges (within SR) off δ by
    # 10 % or more, from the positions at the end of the period (an independent count)
    eb = small(action_level="velocity", reward={"w_edges": 3.0, "w_formation": 0.0})
    eb.reset(seed=2)
    _, _, _, _, info = eb.step({a: np.zeros(2) for a in eb.agents})
    sw = eb.task.config.swarm
    pos = eb.world.state.x[0][:, :2]
    d = np.hypot(*(pos[:, None, :] - pos[None, :, :]).transpose(2, 0, 1))
    np.fill_diagonal(d, np.inf)
    fractions = []
    for i, a in enumerate(eb.possible_agents):
        edges = d[i] < sw.sr
        bad = np.mean(np.abs(d[i][edges] - sw.delta) >= 0.1 * sw.delta) if edges.any() else 0.0
        fractions.append(bad)
        assert info[a]["reward_formation"] == pytest.approx(-3.0 * bad, abs=1e-12)
    assert 0.0 < max(fractions)  # some edges are off, so the term is tested where it acts
    # the slip term: w_slip times the share of wheel-substeps that slipped (full voltage slips)
    es = small(action_level="torque", reward={"w_slip": 2.0})
    es.reset(seed=0)
    _, rew, _, _, info = es.step({a: np.array([1.0, -1.0]) for a in es.agents})
    slips = [info[a]["slip"] for a in es.agents]
    assert max(slips) > 0.5
    for a in es.agents:
        d = info[a]
        assert d["reward_slip"] == pytest.approx(-2.0 * d["slip"], abs=1e-15)
        assert rew[a] == pytest.approx(d["reward_speed"] + d["reward_angle"] + d["reward_effort"]
                                       + d["reward_slip"], rel=1e-12)


def test_episode_video_helper(tmp_path):
    from swarm_env.render import record_episode

    e = small(render_mode="rgb_array", max_cycles=20)
    path = record_episode(e, reference_policy(e), tmp_path / "episode.gif", seed=0, every=5)
    from PIL import Image

    with Image.open(path) as im:
        assert im.n_frames == 5


def test_the_aec_function_and_the_parallel_module_have_distinct_names():
    """``swarm_env.env`` is the AEC constructor; no module shadows it any more."""
    import importlib

    assert callable(se.env)
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module("swarm_env.env")
    assert importlib.import_module("swarm_env.parallel").SwarmParallelEnv is se.SwarmParallelEnv


@pytest.mark.parametrize("bad", [np.array([True, False]), np.array(["0.1", "0.2"]), ["a", "b"]])
def test_actions_of_bools_or_strings_raise_naming_the_robot(bad):
    e = small()
    e.reset(seed=0)
    act = {a: np.zeros(2) for a in e.agents}
    act["robot_4"] = bad
    with pytest.raises(TypeError, match="robot_4"):
        e.step(act)


def test_state_and_render_before_reset_raise():
    e = small(render_mode="rgb_array")
    with pytest.raises(RuntimeError, match="reset"):
        e.state()
    with pytest.raises(RuntimeError, match="reset"):
        e.render()


@pytest.mark.parametrize("level", ["torque", "velocity"])
def test_policy_period_holds_the_action_over_control_periods(level):
    """One step at policy_period = 5 control periods equals five steps of the 100 Hz env
    with the action held: the same state, the rewards summed, the clip counted once."""
    slow = small(action_level=level, policy_period=0.05, episode_seconds=0.5)
    fast = small(action_level=level, episode_seconds=0.5)
    assert slow.task.policy_repeat == 5 and slow.task.policy_period == pytest.approx(0.05)
    slow.reset(seed=2)
    fast.reset(seed=2)
    rng = np.random.default_rng(0)
    steps = 0
    while slow.agents:
        act = {a: rng.uniform(-1.2, 1.2, 2) for a in slow.agents}
        _, r_slow, _, trunc, info = slow.step(act)
        total = dict.fromkeys(fast.agents, 0.0)
        for k in range(5):
            _, r, _, _, _ = fast.step(act if k == 0 else {a: np.clip(v, -1, 1) for a, v in act.items()})
            total = {a: total[a] + r[a] for a in total}
        steps += 1
        np.testing.assert_array_equal(slow.state(), fast.state())
        np.testing.assert_allclose([r_slow[a] for a in slow.possible_agents],
                                   [total[a] for a in slow.possible_agents], rtol=1e-12)
    assert steps == 10 and not fast.agents  # both episodes end together, after 0.5 s
    assert info["robot_0"]["swarm_clipped_actions"] > 0
    with pytest.raises(ValueError, match="policy_period"):
        small(policy_period=0.015)
    with pytest.raises(ValueError, match="policy_period"):
        small(policy_period=0.001)
