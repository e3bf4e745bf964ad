"""The paper's future work as scenarios: leader following, obstacle avoidance, swarms that
change size. Each test compares the kernel with an independent numpy computation or an
invariant (docs/model.md §6, docs/env.md)."""

import math

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test
from scipy.sparse.csgraph import connected_components

import swarm_env as se
from baselines.reference import reference_policy
from swarm_env import controllers as ctl
from swarm_env import engine
from swarm_env import kernel as K
from swarm_env.config import LEADER_PATHS
from swarm_env.dynamics import ROLE, ROLE_ABSENT, ROLE_ACTIVE, ROLE_LEADER, ROLE_STOPPED


def run_reference(task, seed, periods=None, every=1):
    """The paper's controller (with the scenario's terms) on one world: the states and
    world infos after every ``every`` periods."""
    st = engine.initial_state(task, [np.random.default_rng(seed)])
    st, out = engine.reset(task, st, reference=True)
    states, infos = [st], [out.world_info()]
    for k in range(task.max_cycles if periods is None else periods):
        st, out = engine.control_period(task, st, None, observe=False, info=False)
        if (k + 1) % every == 0:
            states.append(st)
            infos.append(out.world_info())
    return states, infos


def robot_frame(v, beta):
    c, s = np.cos(beta), np.sin(beta)
    return np.stack([c * v[..., 0] + s * v[..., 1], -s * v[..., 0] + c * v[..., 1]], -1)


# ----------------------------------------------------------------------------- leader
@pytest.mark.parametrize("path", LEADER_PATHS)
def test_the_leaders_path_and_its_derivatives(path):
    task = se.make_task(scenario="leader", leader_path=path)
    sc = task.scenario
    kind, a, om = LEADER_PATHS.index(path), sc.leader_path_size, sc.leader_rate
    assert ctl.path_point(0.0, kind, a, om)[:2] == (0.0, 0.0)  # through the origin
    h = 1e-4
    speeds = []
    for t in np.linspace(0.0, 2 * math.pi / om, 400):
        p = np.array(ctl.path_point(t, kind, a, om))
        ahead = np.array(ctl.path_point(t + h, kind, a, om))
        behind = np.array(ctl.path_point(t - h, kind, a, om))
        fd = (ahead - behind) / (2 * h)
        np.testing.assert_allclose(p[2:4], fd[0:2], atol=1e-7)  # velocity = d position / dt
        np.testing.assert_allclose(p[4:6], fd[2:4], atol=1e-7)  # acceleration = d velocity / dt
        speeds.append(math.hypot(p[2], p[3]))
    assert max(speeds) == pytest.approx(sc.leader_speed, rel=1e-3)  # the peak speed is the option


def test_the_leader_tracks_its_scripted_path():
    task = se.make_task(scenario="leader", n_robots=2, episode_seconds=60.0)
    sc = task.scenario
    states, _ = run_reference(task, seed=3, every=100)
    kind = LEADER_PATHS.index(sc.leader_path)
    err = []
    for st in states:
        t = st.acc[0, K.A_STEPS] * task.config.sim.control_period
        xr, yr = ctl.path_point(t, kind, sc.leader_path_size, sc.leader_rate)[:2]
        err.append(math.hypot(st.pos[0, 0, 0] - xr, st.pos[0, 0, 1] - yr))
    assert states[0].x[0, 0, ROLE] == ROLE_LEADER and states[0].x[0, 1, ROLE] == ROLE_ACTIVE
    assert max(err[20:]) < 0.1, err  # after 20 s, within 10 cm of the moving path point (measured 6 cm)
    travelled = math.hypot(*(states[-1].pos[0, 0] - states[0].pos[0, 0]))
    assert travelled > 0.5 * sc.leader_speed * 60.0  # and it did move along


def test_leader_observation_metrics_and_lost_robots_match_numpy():
    task = se.make_task(scenario="leader", episode_seconds=20.0)
    e = se.parallel_env(scenario="leader", episode_seconds=20.0, infos="full")
    assert "robot_0" not in e.possible_agents and len(e.possible_agents) == task.config.n - 1
    obs, _ = e.reset(seed=5)
    pol = reference_policy(e)
    L, sr = e.layout, task.config.swarm.sr
    for _ in range(600):
        obs, _, _, _, infos = e.step(pol(obs))
    pos, beta = e.world.state.pos[0], e.world.state.beta[0]
    d = pos[0] - pos  # each robot to the leader
    dist = np.hypot(d[:, 0], d[:, 1])
    for i in range(1, task.config.n):
        slot = obs[f"robot_{i}"][L.slices["leader"]]
        if dist[i] < sr:
            np.testing.assert_allclose(slot[:2] * sr, robot_frame(d[i], beta[i]), atol=1e-5)
            assert slot[2] == 1.0
        else:
            assert not slot.any()
    # the swarm's leader metrics, independently
    info = infos["robot_1"]
    centroid = pos[1:].mean(axis=0)
    assert info["swarm_leader_distance"] == pytest.approx(np.hypot(*(centroid - pos[0])), abs=1e-9)
    graph = np.hypot(*(pos[:, None] - pos[None]).transpose(2, 0, 1)) < sr
    _, label = connected_components(graph, directed=False)
    assert info["swarm_robots_lost"] == np.sum(label[1:] != label[0])
    assert info["swarm_robots_active"] == task.config.n - 1


def test_robots_lost_counts_the_robots_cut_off_from_the_leader():
    task = se.make_task(scenario="leader", n_robots=5, episode_seconds=0.05)
    # a chain leader - 1 - 2 at 0.9 δ, and 3, 4 far away
    p = np.array([[0.0, 0.0], [0.9, 0.0], [1.8, 0.0], [10.0, 0.0], [10.9, 0.0]])
    st = engine.initial_state(task, [np.random.default_rng(0)], positions=p[None])
    _, out = engine.reset(task, st, reference=True)
    assert out.world_info()["robots_lost"][0] == 2.0


def test_the_reference_follows_the_leader_without_losing_robots():
    task = se.make_task(scenario="leader")
    lost, lattice, lag = [], [], []
    for seed in range(4):
        _, infos = run_reference(task, seed, every=task.max_cycles)
        lost.append(infos[-1]["robots_lost"][0])
        lattice.append(infos[-1]["edge_fraction_within_10pct"][0])
        lag.append(infos[-1]["leader_distance_mean"][0])
    assert max(lost) == 0, lost
    assert min(lattice) > 0.4, lattice  # a lattice while moving (measured 0.55 - 0.95)
    assert max(lag) < 3 * task.config.swarm.delta, lag


# -------------------------------------------------------------------------- obstacles
def test_obstacles_are_seeded_and_leave_gaps():
    task = se.make_task(scenario="obstacles")
    sc = task.scenario
    layouts = []
    for seed in range(6):
        geo = engine.initial_state(task, [np.random.default_rng(seed)]).geo[0]
        assert geo.shape == (sc.n_obstacles, K.GEO_DIM) and np.all(geo[:, 0] == K.GEO_DISC)
        c, r = geo[:, 1:3], geo[:, 3]
        x0, x1, half = sc.obstacle_field
        assert np.all((c[:, 0] >= x0) & (c[:, 0] <= x1) & (np.abs(c[:, 1]) <= half))
        assert np.all((r >= sc.obstacle_radius[0]) & (r <= sc.obstacle_radius[1]))
        gaps = np.hypot(*(c[:, None] - c[None]).transpose(2, 0, 1)) - r[:, None] - r[None]
        assert gaps[~np.eye(len(r), dtype=bool)].min() >= sc.obstacle_gap
        start = task.config.swarm.init_radius + task.config.robot.diameter
        assert np.min(np.hypot(c[:, 0], c[:, 1]) - r - start) >= sc.obstacle_gap
        assert np.min(np.hypot(c[:, 0] - sc.goal_distance, c[:, 1]) - r - sc.goal_radius) >= sc.obstacle_gap
        layouts.append(geo)
    assert not np.array_equal(layouts[0], layouts[1])
    again = engine.initial_state(task, [np.random.default_rng(0)]).geo[0]
    np.testing.assert_array_equal(again, layouts[0])


def test_a_crowded_field_is_refused_with_the_option_named():
    with pytest.raises(ValueError, match="n_obstacles = 40"):  # at construction, not at a reset
        se.make_task(scenario="obstacles", n_obstacles=40)


def test_obstacle_and_goal_observations_match_numpy():
    e = se.parallel_env(scenario="obstacles", episode_seconds=30.0, infos="full")
    obs, _ = e.reset(seed=2)
    pol = reference_policy(e)
    task, L = e.task, e.layout
    sc, radius = task.scenario, 0.5 * task.config.robot.diameter
    seen = 0
    for k in range(1500):
        obs, _, _, _, infos = e.step(pol(obs))
        if k % 100:
            continue
        pos, beta = e.world.state.pos[0], e.world.state.beta[0]
        geo = e.world.state.geo[0]
        for i, agent in enumerate(e.possible_agents):
            o = obs[agent]
            # the goal: its bearing in the robot frame and its distance
            g = np.array([sc.goal_distance, 0.0]) - pos[i]
            dg = np.hypot(*g)
            np.testing.assert_allclose(o[L.slices["goal"]][:2], robot_frame(g / dg, beta[i]), atol=1e-6)
            assert o[L.slices["goal"]][2] == pytest.approx(min(dg / (2 * sc.goal_distance), 1.0), abs=1e-6)
            # the nearest obstacle surfaces within range, nearest first
            v = geo[:, 1:3] - pos[i]
            d = np.hypot(v[:, 0], v[:, 1])
            surface = v * ((d - geo[:, 3]) / d)[:, None]  # centre to the nearest surface point
            near = np.flatnonzero(d - geo[:, 3] - radius < sc.obstacle_range)
            near = near[np.argsort(d[near] - geo[near, 3])][:sc.k_obstacles]
            mask = o[L.slices["obstacle_mask"]]
            assert mask.sum() == len(near)
            scale = sc.obstacle_range + radius
            got = o[L.slices["obstacles"]].reshape(-1, 2)[:len(near)] * scale
            np.testing.assert_allclose(got, robot_frame(surface[near], beta[i]), atol=1e-5)
            seen += len(near)
    assert seen > 0  # some robot did pass near an obstacle
    info = infos[e.possible_agents[0]]
    pos = e.world.state.pos[0]
    in_goal = np.hypot(pos[:, 0] - sc.goal_distance, pos[:, 1]) <= sc.goal_radius
    assert info["swarm_goal_reached_fraction"] == pytest.approx(in_goal.mean())


def test_the_reference_reaches_the_goal_without_touching_an_obstacle():
    """The issue's bar: on 8 seeds of the default layout, goal_reached_fraction >= 0.9 and
    no obstacle contact."""
    task = se.make_task(scenario="obstacles")
    for seed in range(8):
        _, infos = run_reference(task, seed, every=task.max_cycles)
        last = {k: v[0] for k, v in infos[-1].items()}
        assert last["goal_reached_fraction"] >= 0.9, (seed, last)
        assert last["obstacle_contacts"] == 0 and last["obstacle_clearance_min"] > 0.0, (seed, last)
        assert last["arrival_time"] < task.episode_seconds


def test_the_velocity_level_reference_reads_the_navigation_from_observations():
    """The DPD with the navigational terms computed on float32 observations drives the
    swarm as the kernel's reference does: to the goal, round the obstacles."""
    e = se.parallel_env(scenario="obstacles", action_level="velocity", infos="full")
    pol = reference_policy(e)
    obs, _ = e.reset(seed=1)
    while e.agents:
        obs, _, _, _, infos = e.step(pol(obs))
    info = infos[e.possible_agents[0]]
    _, ref = run_reference(e.task, 1, every=e.task.max_cycles)
    assert info["swarm_goal_reached_fraction"] >= 0.9 and info["swarm_obstacle_contacts"] == 0
    assert info["swarm_arrival_time"] == pytest.approx(ref[-1]["arrival_time"][0], abs=1.0)


def test_obstacles_are_solid():
    """Robots driven flat out in +x through the field hit obstacles and never pass into one."""
    task = se.make_task(scenario="obstacles", action_level="torque", episode_seconds=40.0)
    st = engine.initial_state(task, [np.random.default_rng(4)], headings=np.zeros((1, task.config.n)))
    st, out = engine.reset(task, st)
    act = np.ones((1, task.config.n, 2))
    geo = st.geo[0]
    radius = 0.5 * task.config.robot.diameter
    worst = np.inf
    for _ in range(task.max_cycles):
        st, out = engine.control_period(task, st, act, observe=False, info=False)
        d = np.hypot(*(st.pos[0][:, None] - geo[None, :, 1:3]).transpose(2, 0, 1)) - geo[None, :, 3] - radius
        worst = min(worst, d.min())
    info = out.world_info()
    assert info["obstacle_contacts"][0] >= 1  # they did hit
    assert worst > -0.02 * task.config.robot.diameter  # and never sank in by 2 % of a diameter


# ------------------------------------------------------------------ swarms that change size
def test_drawn_swarm_sizes_cover_the_range_and_set_the_agents():
    e = se.parallel_env(n_robots=(3, 8), init_radius=1.2)
    assert len(e.possible_agents) == 8
    sizes = set()
    for seed in range(40):
        e.reset(seed=seed)
        n = len(e.agents)
        sizes.add(n)
        assert e.agents == e.possible_agents[:n]  # the first n robots
        role = e.world.state.x[0, :, ROLE]
        assert np.all(role[:n] == ROLE_ACTIVE) and np.all(role[n:] == ROLE_ABSENT)
    assert sizes == set(range(3, 9))


@pytest.mark.parametrize("method", ["all_pairs", "grid"])
def test_absent_robots_are_neither_sensed_nor_touched(method):
    """A world of 10 slots with 6 robots drawn runs exactly as a world of those 6 robots."""
    task = se.make_task(n_robots=(4, 10), init_radius=1.5, sensing_method=method, episode_seconds=5.0)
    st = engine.initial_state(task, [np.random.default_rng(11)])
    n = int(np.sum(st.x[0, :, ROLE] != ROLE_ABSENT))
    assert 4 <= n < 10
    small = se.make_task(n_robots=n, init_radius=1.5, sensing_method=method, episode_seconds=5.0)
    st2 = engine.initial_state(small, [np.random.default_rng(0)], positions=st.pos[:, :n],
                               headings=st.beta[:, :n])
    st, out = engine.reset(task, st, reference=True)
    st2, out2 = engine.reset(small, st2, reference=True)
    for _ in range(300):
        st, out = engine.control_period(task, st, None)
        st2, out2 = engine.control_period(small, st2, None)
    np.testing.assert_allclose(st.x[0, :n, :ROLE], st2.x[0, :, :ROLE], atol=1e-12)
    np.testing.assert_array_equal(out.obs[0, :n], out2.obs[0])
    assert not out.obs[0, n:].any()  # the absent ones observe nothing
    for key in ("edge_fraction_within_10pct", "neighbours_mean", "collisions", "radius_of_gyration"):
        assert out.world_info()[key][0] == pytest.approx(out2.world_info()[key][0], abs=1e-12), key


def test_failed_robots_are_terminated_and_stay_as_braking_bodies():
    e = se.parallel_env(scenario="leader", failure_rate=20.0, episode_seconds=30.0)
    obs, _ = e.reset(seed=0)
    pol = reference_policy(e)
    stopped_at: dict[str, int] = {}
    k = 0
    while e.agents:
        before = list(e.agents)
        obs, rew, term, trunc, infos = e.step(pol(obs))
        k += 1
        assert set(term) == set(before)  # everything about every agent that acted
        for a, t in term.items():
            if t:
                stopped_at[a] = k
                assert a not in e.agents
    role = e.world.state.x[0, :, ROLE]
    assert role[0] == ROLE_LEADER  # never the leader
    stopped = [int(a.split("_")[1]) for a in stopped_at]
    assert 3 <= len(stopped) <= 20  # 20 a minute for 30 s: about 10
    assert np.all(role[stopped] == ROLE_STOPPED)
    assert np.sum(role == ROLE_ACTIVE) == len(e.possible_agents) - len(stopped)
    # a robot stopped for more than 2 s has motors off: its wheels have (nearly) stopped
    old = [int(a.split("_")[1]) for a, t in stopped_at.items() if k - t > 200]
    assert old and np.abs(e.world.state.q_dot[0, old]).max() < 0.5
    assert np.all(e.world.out.u[0, old] == 0.0)


def test_failures_are_seeded():
    runs = []
    for _ in range(2):
        e = se.parallel_env(failure_rate=30.0, n_robots=(5, 9), init_radius=1.2, episode_seconds=10.0)
        obs, _ = e.reset(seed=7)
        ends = []
        while e.agents:
            obs, _, term, _, _ = e.step({a: np.zeros(2) for a in e.agents})
            ends += [a for a, t in term.items() if t]
        runs.append((ends, e.world.state.x.copy()))
    assert runs[0][0] == runs[1][0] and len(runs[0][0]) > 0
    np.testing.assert_array_equal(runs[0][1], runs[1][1])


def test_failure_count_follows_the_rate():
    """Poisson failures at 6 a minute: about 6 in a minute, over 30 seeds."""
    counts = []
    e = se.parallel_env(n_robots=21, failure_rate=6.0, episode_seconds=60.0, policy_period=0.1)
    for seed in range(30):
        e.reset(seed=seed)
        n = 0
        while e.agents:
            _, _, term, _, _ = e.step({a: np.zeros(2) for a in e.agents})
            n += sum(term.values())
        counts.append(n)
    assert np.mean(counts) == pytest.approx(6.0, rel=0.25)
    assert np.var(counts) == pytest.approx(6.0, rel=0.6)  # Poisson: variance = mean


# ------------------------------------------------------------------- the interfaces
@pytest.mark.parametrize("options", [dict(scenario="leader"), dict(scenario="obstacles"),
                                     dict(n_robots=(4, 9), failure_rate=60.0, init_radius=1.2)])
def test_pettingzoo_api_and_seed_tests(options):
    parallel_api_test(se.parallel_env(episode_seconds=3.0, **options), num_cycles=400)
    parallel_seed_test(lambda: se.parallel_env(episode_seconds=3.0, **options), num_cycles=200)


@pytest.mark.parametrize("scenario", ["leader", "obstacles"])
def test_pettingzoo_render_test(scenario):
    from pettingzoo.test import render_test

    render_test(lambda render_mode=None: se.env(scenario=scenario, n_robots=5, init_radius=1.0,
                                                 render_mode=render_mode))


def test_registered():
    from pettingzoo.env_registry import registration as reg

    for name in ("swarm_env/Leader-v0", "swarm_env/Obstacles-v0"):
        assert name in reg.parallel_registry and name in reg.aec_registry


def test_vec_env_gives_non_members_zero_observations_and_rewards():
    pytest.importorskip("stable_baselines3")
    from swarm_env.vec_env import SwarmVecEnv

    v = SwarmVecEnv(n_worlds=3, scenario="leader", n_robots=(4, 7), action_level="velocity",
                    episode_seconds=1.0)
    v.seed(0)
    obs = v.reset()
    assert v.num_envs == 3 * 7
    members = v.world.members().reshape(-1)
    assert not members[0::7].any()  # each world's robot 0 leads
    assert not obs[~members].any() and obs[members].any()
    for _ in range(5):
        obs, rew, _, _ = v.step(np.ones((v.num_envs, 2), dtype=np.float32))
        assert not obs[~members].any() and np.all(rew[~members] == 0.0) and np.all(rew[members] != 0.0)


# --------------------------------------------------------------------- residual actions
@pytest.mark.parametrize("level", ["torque", "velocity"])
def test_a_zero_residual_is_the_papers_controller_and_the_reference_residual_is_zero(level):
    e = se.parallel_env(action_level=level, residual=True, episode_seconds=10.0)
    pol = reference_policy(e)
    obs, _ = e.reset(seed=2)
    traj = se.simulate(e.task.config, 10.0, seed=2)
    k = 0
    while e.agents:
        acts = pol(obs)
        assert not np.any([acts[a] for a in e.agents])  # the reference corrects nothing
        obs, _, _, _, _ = e.step(acts)
        k += 1
        assert np.abs(e.world.state.pos[0] - traj.pos[k]).max() < 1e-9


def test_a_residual_action_adds_to_the_dpd_command():
    """At the velocity level the command before shaping is the DPD's plus a · (v_max, β̇_max):
    with the ramps off, a constant residual shifts the command in force by exactly that
    (until saturation)."""
    kw = dict(action_level="velocity", episode_seconds=10.0,
              dpd={"accel_max": math.inf, "beta_acc_max": math.inf})
    plain = se.parallel_env(**kw)
    resid = se.parallel_env(residual=True, **kw)
    pol = reference_policy(plain)
    obs = plain.reset(seed=5)[0]
    resid.reset(seed=5)
    for _ in range(700):  # the same swarm under the DPD, until most commands are small
        obs = plain.step(pol(obs))[0]
        resid.step({k: np.zeros(2) for k in resid.agents})
    raw = pol(obs)  # the DPD's normalised command for the next period
    a = np.array([0.05, -0.02])
    plain.step({k: v + a for k, v in raw.items()})
    resid.step({k: a for k in resid.agents})
    inside = np.all(np.abs(np.stack(list(raw.values())) + a) < 0.9, axis=1)  # no saturation anywhere
    assert inside.sum() >= 5
    np.testing.assert_allclose(resid.world.state.cmd[0, inside], plain.world.state.cmd[0, inside], atol=1e-6)


def test_a_model_is_refused_in_a_task_whose_residual_flag_differs():
    from baselines.policies import check_compatible, layout_of

    for trained, used in [(True, False), (False, True)]:
        task = se.make_task(action_level="velocity", residual=used)
        meta = {"action_level": "velocity", "layout": layout_of(task), "env_options": {"residual": trained}}
        with pytest.raises(ValueError, match=f"trained with residual={trained}"):
            check_compatible(meta, task)
        check_compatible({**meta, "env_options": {"residual": used}}, task)  # the same flag: accepted


def test_review_fixes_leader_reward_obstacles_in_a_lattice_active_count_and_undrawn_actions():
    # the leader reward counts the robots drawn: a world of 10 slots with 6 drawn earns as 6
    task = se.make_task(scenario="leader", n_robots=(4, 10), action_level="velocity", episode_seconds=1.0)
    st = engine.initial_state(task, [np.random.default_rng(11)])
    n = int(np.sum(st.x[0, :, ROLE] != ROLE_ABSENT))
    small = se.make_task(scenario="leader", n_robots=n, action_level="velocity", episode_seconds=1.0)
    st2 = engine.initial_state(small, [np.random.default_rng(0)], positions=st.pos[:, :n],
                               headings=st.beta[:, :n])
    st, _ = engine.reset(task, st)
    st2, _ = engine.reset(small, st2)
    act = np.full((1, 10, 2), 0.3)
    for _ in range(20):
        st, out = engine.control_period(task, st, act)
        st2, out2 = engine.control_period(small, st2, act[:, :n])
    np.testing.assert_array_equal(out.reward[0, :n], out2.reward[0])
    # obstacle slots in a lattice scenario: the kernel's DPD (a zero residual) and the
    # reference DPD on observations both add the repulsion, and drive the same swarm
    kw = dict(action_level="velocity", arena_size=3.6, k_obstacles=3, episode_seconds=3.0)
    a, b = se.parallel_env(residual=True, **kw), se.parallel_env(**kw)
    pol = reference_policy(b)
    a.reset(seed=1)
    obs, _ = b.reset(seed=1)
    while b.agents:
        a.step({k: np.zeros(2) for k in a.agents})
        obs = b.step(pol(obs))[0]
    assert b.world.out.world_info()["obstacle_clearance_min"][0] < 1.0  # the walls were in range
    np.testing.assert_allclose(a.world.state.pos, b.world.state.pos, atol=1e-4)
    # robots_active counts a robot out in the step it fails; an undrawn robot's action is refused
    e = se.parallel_env(n_robots=(3, 8), failure_rate=600.0, init_radius=1.2, episode_seconds=2.0,
                        infos="full")
    for seed in range(10):
        e.reset(seed=seed)
        undrawn = [a for a in e.possible_agents if a not in e.agents]
        if undrawn:
            break
    with pytest.raises(ValueError, match="not in this episode"):
        e.step({**{a: np.zeros(2) for a in e.agents}, undrawn[0]: np.zeros(2)})
    while e.agents:
        _, _, term, _, infos = e.step({a: np.zeros(2) for a in e.possible_agents if a in e.agents or
                                       a in e._finished})
        for info in infos.values():
            assert info["swarm_robots_active"] == len(e.agents)
