"""Crowds that stay solid (docs/model.md §5, swarm_env issue 18): dense crowds driven at full
voltage into each other, into the walls and into the corners of an arena overlap by less
than 2 % of the diameter in every physics step, robot-robot and robot-wall. The kernel's own
``overlap_max`` is checked against the positions at the end of every period (a k-d tree over
the robots, the arena's walls), which it does not compute."""

import numpy as np
import pytest
from scipy.spatial import cKDTree
from test_contact import carried

import swarm_env as se
from swarm_env import engine
from swarm_env import kernel as K
from swarm_env.dynamics import BETA, C_MASS, C_MD, OM, U, V
from swarm_env.params import START_DENSITY_MAX

D = se.RobotParams().diameter
LIMIT = 0.02 * D
RANDOM = dict(mass=0.3, motor=0.3, traction=(0.5, 1.5))


def ring(n, seed=0):
    """``n`` robots on a ring (1.6 m radius, wider where they would not fit), all heading to
    its centre, a little jitter in their headings."""
    radius = max(1.6, n * (D + 0.02) / (2 * np.pi))
    ang = np.arange(n) * 2 * np.pi / n
    head = ang + np.pi + np.random.default_rng(seed).uniform(-0.05, 0.05, n)
    return radius * np.stack([np.cos(ang), np.sin(ang)], -1), head, dict(init_radius=radius + 0.5)


def block(n, arena, heading, seed=0):
    """``n`` robots in a loose hexagonal block in the middle of a square arena of side
    ``arena``, all heading ``heading`` ± 0.3 rad."""
    side = int(np.ceil(np.sqrt(n)))
    step = D + 0.03
    rows = [((i + 0.5 * (j % 2)) * step, j * step * 0.87) for j in range(side) for i in range(side)]
    pts = np.array(rows[:n])
    head = heading + np.random.default_rng(seed).uniform(-0.3, 0.3, n)
    # the positions are given; the start disc only has to admit a random draw of n robots
    # (params.check_start_disc), which a dense block in a small arena is not
    radius = max(arena / 2 - 0.2, 0.5 * D * np.sqrt(n / START_DENSITY_MAX) + 0.01)
    return pts - pts.mean(0), head, dict(arena_size=arena, init_radius=radius)


def drive(layout, seconds, seed=0, randomize=None, robot=None, disc=None):
    """Every robot at full voltage on both wheels for ``seconds``; ``disc`` the radius of an
    obstacle at the origin. Returns the kernel's deepest overlap (every physics step), the
    deepest from the positions at the period ends (robot-robot, robot-wall and
    robot-obstacle) [m], and the share of periods with an overlap above 2 %."""
    pos, head, options = layout
    n = len(pos)
    if disc is not None:  # the obstacle scenario's static discs: one at the origin, the rest far off
        options = dict(options, scenario="obstacles")
    task = se.make_task(n_robots=n, delta=0.5, allow_any_range=True, sensing_range=0.5, action_level="torque",
                        episode_seconds=seconds, randomize=randomize, robot=robot, **options)
    st = engine.initial_state(task, [np.random.default_rng(seed)], positions=pos[None], headings=head[None])
    if disc is not None:
        st.geo[0, :, 1:] = [100.0, 0.0, 0.1, 0.0]
        st.geo[0, 0, 1:] = [0.0, 0.0, disc, 0.0]
    st, _ = engine.reset(task, st)
    act = np.ones((1, n, 2))
    half = options.get("arena_size", np.inf) / 2 - D / 2
    seen = 0.0
    above = 0
    for _ in range(task.max_cycles):
        st, out = engine.control_period(task, st, act)
        p = st.pos[0]
        d, _ = cKDTree(p).query(p, k=2)
        deepest = max(D - d[:, 1].min(), (np.abs(p) - half).max())
        if disc is not None:
            deepest = max(deepest, (D / 2 + disc - np.linalg.norm(p, axis=1)).max())
        seen = max(seen, deepest)
        above += out.robot[0, :, K.R_OVERLAP].max() > LIMIT
    info = out.world_info()
    assert info["candidates_dropped"][0] == 0
    return info["overlap_max"][0], seen, above / task.max_cycles


def check(layout, seconds, **kw):
    kernel, positions, share = drive(layout, seconds, **kw)
    assert positions <= kernel + 1e-12  # the kernel sees every physics step, the positions only the ends
    assert kernel < LIMIT, (kernel / D, share)
    assert positions > 0.0  # (a crowd that is pressed together)
    return kernel


@pytest.mark.parametrize("n", [60, 100])
def test_a_ring_driven_into_its_centre_stays_solid(n):
    check(ring(n), 6.0)


def test_a_ring_driven_onto_an_obstacle_stays_solid():
    """60 robots at full voltage onto a static disc of 0.4 m radius at the ring's centre."""
    check(ring(60), 6.0, disc=0.4)


@pytest.mark.parametrize("shells", ["default", "frictionless"])
def test_a_hundred_robots_driven_into_a_wall_stay_solid(shells):
    """With the default shells, and with inelastic frictionless ones (the laws before shell
    friction and restitution, for which the solver without warm start left 3.5 %)."""
    robot = se.RobotParams() if shells == "default" else se.RobotParams(shell_friction=0.0, restitution=0.0)
    check(block(100, 3.0, 0.0), 8.0, robot=robot)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_crowds_of_up_to_300_randomised_robots_stay_solid_in_walls_and_corners(seed):
    """Randomised dynamics (mass, motors, traction) and another jitter per seed: 100 robots
    into a corner of the 3 m arena, 200 into a wall of a 3.6 m one and 300 into a corner of a
    4.4 m one (the smallest arenas whose start disc admits a random draw of that many robots,
    which construction checks although the positions are given), and a ring of 300."""
    check(block(100, 3.0, np.pi / 4, seed), 8.0, seed=seed, randomize=RANDOM)
    check(block(200, 3.6, 0.0, seed), 8.0, seed=seed, randomize=RANDOM)
    check(block(300, 4.4, np.pi / 4, seed), 10.0, seed=seed, randomize=RANDOM)
    check(ring(300, seed), 8.0, seed=seed, randomize=RANDOM)


def test_a_pile_carries_its_impulses_from_period_to_period():
    """Three robots in a row pushed at full voltage into a wall: the impulses each pair carries
    to the next period (``SwarmState.lam``) settle to what holds the pile, and restarting
    from a saved state continues the run bit for bit (the carried impulses are state)."""
    pos = np.array([[0.6 - D / 2 - k * D - 1e-3, 0.0] for k in range(3)])
    task = se.make_task(n_robots=3, delta=0.5, allow_any_range=True, sensing_range=0.5, action_level="torque",
                        arena_size=1.4, init_radius=0.6)
    st = engine.initial_state(task, [np.random.default_rng(0)], positions=pos[None],
                              headings=np.zeros((1, 3)))
    st, _ = engine.reset(task, st)
    act = np.ones((1, 3, 2))
    for _ in range(200):
        st, _ = engine.control_period(task, st, act)
    saved = st
    h = task.config.sim.dt
    # robot 2 pushes robot 1 pushes robot 0 pushes the wall: the normal impulses grow along
    # the row, each by what one robot's slipping or gripping wheels add (at most 2 μ N h)
    lam = {p: v[0] for p, v in carried(st).items()}
    wall = max(v for (i, j), v in lam.items() if i == 0 and j >= 3)
    assert lam[(1, 2)] > 0 and lam[(0, 1)] > lam[(1, 2)] and wall > lam[(0, 1)]
    step = 2 * task.config.physics.mu * se.RobotParams().wheel_load * h
    assert wall - lam[(0, 1)] <= step * (1 + 1e-6) and lam[(1, 2)] <= step * (1 + 1e-6)
    runs = []
    for _ in range(2):
        s = saved
        for _ in range(20):
            s, _ = engine.control_period(task, s, act)
        runs.append(s)
    np.testing.assert_array_equal(runs[0].x, runs[1].x)
    assert carried(runs[0]) == carried(runs[1])


@pytest.mark.slow
def test_the_jammed_aggregation_drifts_by_its_momentum():
    """The jammed aggregation cluster drifts (docs/model.md §5), and only by its momentum:
    between 15 s and 45 s the displacement of its centre of mass equals ``∫ P/M dt`` to
    0.5 mm, so the position pass and the pose update move no centre of mass; the momentum
    comes from the floor, from slipping wheels whose headings do not cancel."""
    task = se.make_task(scenario="aggregation", episode_seconds=45.0)
    st, _ = engine.reset(task, engine.initial_state(task, [np.random.default_rng(0)]), reference=True)
    c = st.coef[0]
    m = c[:, C_MASS]
    dc = c[:, C_MD] / m
    dt = task.config.sim.control_period

    def centre_and_momentum(s):
        b = s.x[0, :, BETA]
        e = np.stack([np.cos(b), np.sin(b)], -1)
        centre = (m[:, None] * (s.pos[0] + dc[:, None] * e)).sum(0) / m.sum()
        vt = s.x[0, :, V] + s.x[0, :, OM] * dc
        v = s.x[0, :, U, None] * e + vt[:, None] * np.stack([-e[:, 1], e[:, 0]], -1)
        return centre, (m[:, None] * v).sum(0), np.linalg.norm(e.sum(0))

    rec = []
    for k in range(task.max_cycles):
        st, out = engine.control_period(task, st)
        if (k + 1) * dt >= 15.0 - 1e-9:
            rec.append(centre_and_momentum(st))
    centre = np.array([r[0] for r in rec])
    momentum = np.array([r[1] for r in rec])
    moved = centre[-1] - centre[0]
    carried = 0.5 * (momentum[1:] + momentum[:-1]).sum(0) * dt / m.sum()
    assert np.linalg.norm(moved) > 0.05
    np.testing.assert_allclose(moved, carried, rtol=0, atol=5e-4)
    assert np.mean([r[2] for r in rec]) > 0.02 * task.config.n  # the headings' unbalanced thrust
    assert out.world_info()["slip_fraction"][0] > 0.5
