"""Drawing the scenarios: obstacles, walls, goal, the leader and its path, stopped and absent
robots in rgb_array frames; the reference run of any scenario (simulate_task) and its figures."""

import numpy as np
import pytest

import swarm_env as se
from swarm_env import render
from swarm_env.controllers import path_point
from swarm_env.dynamics import ROLE, ROLE_ABSENT, ROLE_ACTIVE, ROLE_LEADER, ROLE_STOPPED
from swarm_env.sim import ScenarioTrajectory, simulate_task

pytest.importorskip("PIL")


def has(frame, colour) -> np.ndarray:
    """Where ``frame`` ``(H, W, 3)`` has exactly ``colour``, ``(H, W)`` bool."""
    return np.all(frame == np.array(colour, np.uint8), axis=-1)


def near(frame, colour, at, r: int = 2) -> bool:
    """Whether ``colour`` is within ``r`` pixels of the image point ``at`` (column, row)."""
    c, w = int(round(at[0])), int(round(at[1]))
    return bool(has(frame[max(w - r, 0):w + r + 1, max(c - r, 0):c + r + 1], colour).any())


def rendered(**options):
    env = se.parallel_env(render_mode="rgb_array", **options)
    env.reset(seed=0)
    return env, env.render()


# ------------------------------------------------------------------------ static bodies, goal
def test_obstacles_are_drawn_at_their_centres_and_not_without_obstacles():
    env, frame = rendered(scenario="obstacles")
    geo = env.world.state.geo[0]
    discs = geo[geo[:, 0] == 0]
    assert len(discs) == env.task.scenario.n_obstacles > 0
    for _, x, y, _, _ in discs:
        col, row = np.round(env._renderer.pixel(np.array([x, y]))).astype(int)
        assert tuple(frame[row, col]) == render.OBSTACLE
    # roughly the discs' area in pixels (the outline takes the rim)
    scale = env._renderer.size / (2.0 * env._renderer.view[1])
    area = np.sum(np.pi * (discs[:, 3] * scale) ** 2)
    assert 0.6 * area < has(frame, render.OBSTACLE).sum() <= area
    _, bare = rendered(scenario="obstacles", n_obstacles=0)
    assert not has(bare, render.OBSTACLE).any() and not has(bare, render.OBSTACLE_EDGE).any()
    _, paper = rendered(scenario="formation", n_robots=7, init_radius=1.0)
    assert not has(paper, render.OBSTACLE).any()


def test_goal_region_is_an_outline_and_only_in_the_goal_scenario():
    env, frame = rendered(scenario="obstacles")
    sc = env.task.scenario
    r = env._renderer
    for ang in np.linspace(0.0, 2.0 * np.pi, 12, endpoint=False):
        rim = np.array([sc.goal_distance + sc.goal_radius * np.cos(ang), sc.goal_radius * np.sin(ang)])
        assert near(frame, render.GOAL, r.pixel(rim), 1), ang
    col, row = np.round(r.pixel(np.array([sc.goal_distance, 0.0]))).astype(int)
    assert tuple(frame[row, col]) != render.GOAL  # an outline, not a filled disc
    _, paper = rendered(scenario="formation", n_robots=7, init_radius=1.0)
    assert not has(paper, render.GOAL).any()


def test_walls_of_an_obstacle_course_in_an_arena_are_drawn():
    env, frame = rendered(scenario="obstacles", arena_size=30.0)
    r = env._renderer
    assert r.walls is not None and len(r.walls) == 4 and len(r.discs) == env.task.scenario.n_obstacles
    x1, y1, x2, y2 = r.walls[0]
    mid = r.pixel(np.array([0.5 * (x1 + x2), 0.5 * (y1 + y2)]))
    assert near(frame, render.WALL, mid, 1)


# ------------------------------------------------------------------------------- the leader
def test_leader_is_drawn_in_its_colour_at_its_pixel_with_its_path():
    env, frame = rendered(scenario="leader")
    st = env.world.state
    assert st.x[0, 0, ROLE] == ROLE_LEADER
    r = env._renderer
    at = r.pixel(st.pos[0, 0])
    assert near(frame, render.LEADER, at, 1)
    # the leader's colour is found only at the leader (its trail has one sample yet)
    rows, cols = np.nonzero(has(frame, render.LEADER))
    body = 0.5 * env.task.config.robot.diameter * r.size / (2 * r.view[1])
    reach = 2.0 * render.LEADER_GROW * max(body, 3.0)
    assert np.hypot(cols - at[0], rows - at[1]).max() <= reach
    for i in range(1, env.task.config.n):
        assert not near(frame, render.LEADER, r.pixel(st.pos[0, i]), 0)
    # the scripted path, dashed, through points of path_point
    sc = env.task.scenario
    kind = se.config.LEADER_PATHS.index(sc.leader_path)
    dash = has(frame, render.LEADER_PATH)
    assert dash.sum() > 200
    hits = [near(frame, render.LEADER_PATH, r.pixel(np.array(path_point(t, kind, sc.leader_path_size,
                                                                        sc.leader_rate)[:2])), 2)
            for t in np.linspace(0.0, 2.0 * np.pi / sc.leader_rate, 40, endpoint=False)]
    assert 0.35 < np.mean(hits) < 1.0  # on the path, with gaps
    _, paper = rendered(scenario="formation", n_robots=7, init_radius=1.0)
    assert not has(paper, render.LEADER).any() and not has(paper, render.LEADER_PATH).any()


def test_leader_path_spans_one_period_through_the_origin():
    sc = se.make_task(scenario="leader").scenario
    p = render.leader_path(sc)
    np.testing.assert_allclose(p[0], 0.0, atol=1e-12)
    np.testing.assert_allclose(p[-1], 0.0, atol=1e-9)
    np.testing.assert_allclose(np.abs(p).max(axis=0), [sc.leader_path_size, 0.5 * sc.leader_path_size],
                               rtol=1e-4)


# ------------------------------------------------------------------- stopped, absent robots
def test_stopped_robots_are_grey_members_blue():
    pos = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    beta = np.zeros(3)
    roles = np.array([ROLE_ACTIVE, ROLE_STOPPED, ROLE_LEADER])
    view = (np.array([0.5, 0.5]), 1.5)
    f = render.draw_swarm(pos, beta, sensing_range=0.5, diameter=0.15, size=300, view=view, roles=roles)
    px = render.pixel(pos, view, 300)
    assert near(f, render.STOPPED, px[1]) and not near(f, render.ROBOT, px[1], 4)
    assert near(f, render.ROBOT, px[0]) and not near(f, render.STOPPED, px[0], 4)
    assert near(f, render.LEADER, px[2]) and not near(f, render.ROBOT, px[2], 4)


def test_failed_robots_of_the_env_turn_grey():
    env = se.parallel_env(n_robots=7, init_radius=1.0, failure_rate=3000.0, render_mode="rgb_array")
    obs, _ = env.reset(seed=0)
    for _ in range(10):
        obs, *_ = env.step({a: np.zeros(2, np.float32) for a in env.agents})
    stopped = np.flatnonzero(env.world.state.x[0, :, ROLE] == ROLE_STOPPED)
    assert 0 < len(stopped) < 7
    frame = env.render()
    r = env._renderer
    for i in range(7):
        grey = near(frame, render.STOPPED, r.pixel(env.world.state.pos[0, i]), 1)
        assert grey == (i in stopped), i


def test_an_absent_robot_is_not_drawn():
    pos = np.array([[0.0, 0.0], [1.0, 0.0], [2.4, 1.6]])
    beta = np.array([0.0, 1.0, 2.0])
    trails = np.stack([pos - 0.1, pos])
    roles = np.array([ROLE_ACTIVE, ROLE_ACTIVE, ROLE_ABSENT])
    kw = dict(sensing_range=3.0, diameter=0.15, size=200)
    for view in (None, (np.array([1.0, 1.0]), 1.8)):
        with_absent = render.draw_swarm(pos, beta, trails=trails, start=(pos, beta), roles=roles, view=view,
                                        **kw)
        two = render.draw_swarm(pos[:2], beta[:2], trails=trails[:, :2], start=(pos[:2], beta[:2]),
                                view=view, **kw)
        np.testing.assert_array_equal(with_absent, two)
    view = (np.array([1.0, 1.0]), 1.8)
    f = render.draw_swarm(pos, beta, trails=trails, start=(pos, beta), roles=roles, view=view, **kw)
    at = render.pixel(pos[2], view, 200)
    for colour in (render.ROBOT, render.START, render.TRAIL, render.LINK):
        assert not near(f, colour, at, 5), colour
    drawn = render.draw_swarm(pos, beta, trails=trails, start=(pos, beta), view=view, **kw)
    assert near(drawn, render.ROBOT, at, 2)  # where it would have been


def test_absent_robots_of_the_env_are_left_out_of_its_frames():
    for seed in range(30):  # a seed that draws fewer than the largest swarm
        env = se.parallel_env(n_robots=(3, 6), init_radius=1.0, render_mode="rgb_array")
        env.reset(seed=seed, options={"positions": [[0, 0], [0.8, 0], [0, 0.8], [0.8, 0.8], [3, 3], [-3, 3]]})
        roles = env.world.state.x[0, :, ROLE]
        if (roles == ROLE_ABSENT).any():
            break
    keep = roles != ROLE_ABSENT
    frame = env.render()
    r = env._renderer
    np.testing.assert_array_equal(r.roles, roles)
    st = env.world.state
    want = render.draw_swarm(st.pos[0, keep], st.beta[0, keep], sensing_range=r.sr, diameter=r.diameter,
                             trails=st.pos[0, keep][None], start=(st.pos[0, keep], st.beta[0, keep]),
                             size=r.size)
    np.testing.assert_array_equal(frame, want)


# ------------------------------------------------------------- the paper's frames unchanged
def test_a_frame_without_scene_is_drawn_as_without_the_scenario_arguments():
    rng = np.random.default_rng(0)
    pos, beta = rng.uniform(-2, 2, (9, 2)), rng.uniform(-3, 3, 9)
    trails = np.stack([pos + 0.05 * k for k in range(4)])
    walls = np.array([[-3.0, -3.0, 3.0, -3.0]])
    kw = dict(sensing_range=1.8, diameter=0.15, trails=trails, start=(pos, beta), size=240, walls=walls)
    plain = render.draw_swarm(pos, beta, **kw)
    np.testing.assert_array_equal(render.draw_swarm(pos, beta, roles=np.zeros(9), discs=None, goal=None,
                                                    path=None, **kw), plain)


def test_the_renderer_of_a_paper_task_draws_as_the_renderer_of_its_config():
    task = se.make_task(n_robots=6, init_radius=1.0, arena_size=5.0)
    env = se.parallel_env(n_robots=6, init_radius=1.0, arena_size=5.0, render_mode="rgb_array")
    env.reset(seed=1)
    st = env.world.state
    old = render.SwarmRenderer(task.config)
    old.record(st.pos[0], st.beta[0])
    np.testing.assert_array_equal(env.render(), old.frame())


def test_vec_env_frames_show_the_scene():
    from swarm_env.vec_env import SwarmVecEnv

    venv = SwarmVecEnv(n_worlds=2, scenario="obstacles", render_mode="rgb_array")
    venv.seed(0)
    venv.reset()
    frame = venv.render()
    assert has(frame, render.OBSTACLE).sum() > 100 and has(frame, render.GOAL).any()
    leader = SwarmVecEnv(n_worlds=1, scenario="leader", render_mode="rgb_array")
    leader.seed(0)
    leader.reset()
    assert has(leader.render(), render.LEADER).any()


# ------------------------------------------------------------ the reference run and figures
def test_simulate_task_records_the_scene():
    task = se.make_task(scenario="obstacles")
    tr = simulate_task(task, 2.0, seed=0)
    T, N = len(tr.t), task.config.n
    assert T == 201 and tr.roles.shape == (T, N) and tr.world.shape == (T, len(se.kernel.WORLD_COLUMNS))
    assert tr.geo.shape == (task.scenario.n_obstacles, 5) and tr.kind == "obstacles"
    assert tr.goal == (task.scenario.goal_distance, 0.0, task.scenario.goal_radius) and tr.leader_ref is None
    from swarm_env.plotting import obstacle_clearance

    # the least clearance now, run to its minimum, is the kernel's obstacle_clearance_min
    np.testing.assert_allclose(np.minimum.accumulate(obstacle_clearance(tr)),
                               tr.world_series("obstacle_clearance_min"), atol=1e-12)
    lead = simulate_task(se.make_task(scenario="leader"), 1.0, seed=0)
    sc = se.make_task(scenario="leader").scenario
    assert lead.roles[0, 0] == ROLE_LEADER and (lead.roles[:, 1:] == ROLE_ACTIVE).all()
    assert lead.geo.shape == (0, 5)
    k = 50
    want = path_point(lead.t[k], 0, sc.leader_path_size, sc.leader_rate)[:2]
    np.testing.assert_allclose(lead.leader_ref[k], want)
    assert np.isfinite(lead.world_series("leader_distance")).all()
    with pytest.raises(ValueError, match="unknown metric"):
        lead.world_series("colour")


def test_simulate_task_of_a_paper_scenario_equals_simulate():
    tr = simulate_task(se.make_task(scenario="formation"), 1.0, seed=3)
    ref = se.simulate(se.SwarmConfig.scenario("formation"), 1.0, seed=3)
    for name in ("t", "x", "y", "beta", "q", "q_dot", "u", "cmd", "e_delta", "psi", "slip", "overlap"):
        np.testing.assert_array_equal(getattr(tr, name), getattr(ref, name), err_msg=name)
    assert tr.config == ref.config and tr.kind == "lattice" and tr.goal is None


def test_scenario_trajectory_roundtrip(tmp_path):
    tr = simulate_task(se.make_task(scenario="leader", n_robots=5), 0.5, seed=0)
    path = tr.save(tmp_path / "leader.npz")
    back = ScenarioTrajectory.load(path)
    for name in ("x", "roles", "geo", "world", "leader_ref"):
        np.testing.assert_array_equal(getattr(back, name), getattr(tr, name), err_msg=name)
    assert back.scenario == tr.scenario and back.kind == "leader"
    plain = se.Trajectory.load(path)  # still a trajectory file for every reader
    np.testing.assert_array_equal(plain.x, tr.x)


def test_scenario_frames_of_a_recorded_run_and_a_small_gif(tmp_path):
    tr = simulate_task(se.make_task(scenario="obstacles"), 1.0, seed=0)
    frames = render.trajectory_frames(tr, every=25, size=200)
    assert len(frames) == 5 and all(has(f, render.OBSTACLE).sum() > 20 for f in frames)
    assert all(has(f, render.GOAL).any() for f in frames)
    gif = render.save_video(frames, tmp_path / "o.gif", fps=10)
    assert gif.stat().st_size < 200_000
    lead = simulate_task(se.make_task(scenario="leader"), 1.0, seed=0)
    f = render.trajectory_frames(lead, every=100, size=200)[-1]
    assert has(f, render.LEADER).any() and has(f, render.LEADER_PATH).any()


@pytest.mark.parametrize("scenario", ["leader", "obstacles"])
def test_paths_and_series_figures_run_headless(tmp_path, scenario):
    pytest.importorskip("matplotlib")
    from swarm_env.plotting import require_matplotlib, save_scenario_figures

    plt = require_matplotlib()
    assert plt.get_backend().lower() == "agg"
    tr = simulate_task(se.make_task(scenario=scenario), 1.0, seed=0)
    paths = save_scenario_figures(tr, tmp_path, scenario, dpi=60)
    assert [p.name for p in paths] == [f"{scenario}_paths.png", f"{scenario}_series.png"]
    for p in paths:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 5000
    assert not plt.get_fignums()  # closed


def test_paths_figure_draws_the_scene():
    pytest.importorskip("matplotlib")
    from matplotlib.patches import Circle

    from swarm_env.plotting import plot_scenario, plot_swarm, require_matplotlib

    plt = require_matplotlib()
    tr = simulate_task(se.make_task(scenario="obstacles"), 0.5, seed=0)
    ax = plot_swarm(tr)  # dispatches to plot_scenario for a ScenarioTrajectory
    circles = [p for p in ax.patches if isinstance(p, Circle)]
    assert len(circles) == tr.geo.shape[0] + 2  # the discs, the goal's fill and outline
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "obstacles" in labels and "goal region" in labels
    plt.close(ax.figure)
    lead = simulate_task(se.make_task(scenario="leader", n_robots=(4, 6)), 0.5, seed=0)
    ax = plot_scenario(lead)
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert {"leader's track", "scripted path", "leader"} <= set(labels)
    assert f"N = {int(lead.present.sum())}" in ax.get_title()
    plt.close(ax.figure)
