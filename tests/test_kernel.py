"""The compiled kernel against the numpy oracle, and its determinism across drivers,
threads and processes."""

import hashlib
import os
import subprocess
import sys

import numba
import numpy as np
import pytest
from oracle import oracle_simulate
from oracle import sensing as oracle_sensing
from oracle.controllers import polar_error

import swarm_env as se
import swarm_env.contact
from swarm_env import engine
from swarm_env import kernel as K
from swarm_env.metrics import trajectory_metrics

CFG = se.SwarmConfig.scenario("formation")
#: the paper's model as the numpy oracle has it: no bodies, perfect grip, the paper's DPD
IDEAL = CFG.replace(physics=se.PhysicsParams(contacts=False, traction=False),
                    dpd=se.DPDParams(eps_p_exit=1.0, beta_acc_max=np.inf))
#: solid bodies and a grip too strong to slip: in a run where no robot touches another,
#: the constrained model of eq. (26) again
STRONG = IDEAL.replace(physics=se.PhysicsParams(contacts=True, traction=True, mu=1000.0))
TOUCH = CFG.robot.diameter * (1.0 + se.contact.CONTACT_TOL)


def kernel_state(tr):
    return np.concatenate([tr.x[..., None], tr.y[..., None], tr.beta[..., None], tr.q, tr.q_dot], axis=-1)


@pytest.mark.parametrize("seed, cfg", [(0, IDEAL), (2, IDEAL), (0, STRONG), (1, STRONG)],
                         ids=["ideal-0", "ideal-2", "solid-strong-grip-0", "solid-strong-grip-1"])
@pytest.mark.slow
def test_kernel_equals_the_numpy_oracle_over_a_60s_formation(seed, cfg):
    """The paper's model (the oracle) over 60 s, to 1e-9, with contacts and traction off;
    and with them on, a grip that never gives (μ = 1000) and a run in which no two robots
    touch (seed 2's robots come to 0.127 m in the paper's model, so it is not one)."""
    tr = se.simulate(cfg, 60.0, seed)
    if cfg is STRONG:
        assert trajectory_metrics(tr)["min_distance"] > 0.155  # near misses: contact candidates
    o = oracle_simulate(IDEAL, tr.pos[0][None], tr.beta[0][None], len(tr.t) - 1)
    np.testing.assert_allclose(kernel_state(tr), o["s"][:, 0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(tr.q_d, o["q_d"][:, 0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(tr.cmd, o["cmd"][:, 0], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(tr.n_neighbours, o["count"][:, 0])  # identical neighbour sets
    np.testing.assert_allclose(tr.u, o["u"][:, 0], rtol=0, atol=1e-8)
    assert np.ptp(tr.x) > 1.0  # the swarm really moved


def test_contacts_and_neighbours_in_the_kernel_are_the_oracles():
    """In the aggregation, where robots pile up, the kernel's contacts and sensed neighbours
    per robot are the oracle's and brute force's."""
    task = se.make_task(scenario="aggregation", k_nearest=6)
    state = engine.initial_state(task, [np.random.default_rng(0)])
    state, _ = engine.reset(task, state, reference=True)
    for _ in range(300):
        state, out = engine.control_period(task, state)
    pos = state.pos[0]
    d = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    touching = [set(np.flatnonzero(row < TOUCH)) for row in d]
    assert out.robot[0, :, K.R_CONTACTS].tolist() == [len(t) for t in touching]
    assert sum(map(len, touching)) > 10
    ref = oracle_sensing.sense(pos, task.config.swarm.delta, task.config.swarm.sr, k=6,
                               diameter=TOUCH, method="dense")
    np.testing.assert_array_equal(out.robot[0, :, K.R_CONTACTS], ref.contacts)
    np.testing.assert_array_equal(out.robot[0, :, K.R_N_NEIGH], ref.true_count)


def test_observation_equals_the_oracle_encoding_to_float32():
    """The kernel's observation equals the old numpy encoder (sensing, robot frame, scales)."""
    task = se.make_task(k_nearest=6)
    env = se.parallel_env(k_nearest=6)
    obs, _ = env.reset(seed=4)
    rng = np.random.default_rng(0)
    for _ in range(120):
        obs, *_ = env.step({a: rng.uniform(-1, 1, 2) for a in env.agents})
    st = env.world.state
    L = env.layout
    s = oracle_sensing.sense(st.pos, task.config.swarm.delta, task.config.swarm.sr, k=6, diameter=TOUCH,
                             method="dense")
    _, psi = polar_error(s.e_vec, st.beta)
    c, sn = np.cos(st.beta), np.sin(st.beta)

    def frame(v):
        cc = c.reshape(c.shape + (1,) * (v.ndim - 3))
        ss = sn.reshape(sn.shape + (1,) * (v.ndim - 3))
        return np.stack([cc * v[..., 0] + ss * v[..., 1], -ss * v[..., 0] + cc * v[..., 1]], axis=-1)

    parts = {"e_t": st.e_t, "q_dot": st.q_dot, "q_dot_d": st.q_dot_d, "cmd": st.cmd, "e_vec": frame(s.e_vec),
             "psi": psi[..., None], "neighbours": frame(s.nearest).reshape(1, task.config.n, -1),
             "neighbour_mask": s.nearest_mask.astype(float)}
    expect = np.empty((1, task.config.n, L.size), dtype=np.float32)
    for name, value in parts.items():
        expect[..., L.slices[name]] = value / L.scales[name]
    np.clip(expect, L.low, L.high, out=expect)
    got = np.stack([obs[a] for a in env.possible_agents])[None]
    np.testing.assert_allclose(got, expect, rtol=2e-6, atol=2e-6)
    assert s.nearest_mask.sum() > 0


def _kernel_args(task, state, action, mode):
    eng = task.engine
    E, N = state.x.shape[:2]
    L = eng.layout
    outs = (np.empty_like(state.x), np.empty_like(state.acc), np.empty((E, N, L.size), np.float32),
            np.empty((E, N, K.CORE_DIM)), np.empty((E, N, K.ROBOT_DIM)), np.empty((E, K.WORLD_DIM)),
            np.empty_like(state.nbr))
    args = (mode, True, state.x, state.coef, action, state.acc, state.keys, state.nbr, state.geo, eng.P,
            eng.I, L.entry_scale, L.entry_low, L.entry_high) + outs
    return args, outs


@pytest.mark.parametrize("n_robots, n_worlds, method", [(21, 8, "all_pairs"), (300, 3, "grid")])
def test_every_driver_and_thread_count_gives_the_same_bits(n_robots, n_worlds, method):
    task = se.make_task(n_robots=n_robots, init_radius=1.5 * np.sqrt(n_robots / 21), sensing_method=method,
                        range_noise=0.01, dropout=0.1)
    rngs = [np.random.default_rng(s) for s in range(n_worlds)]
    state, _ = engine.reset(task, engine.initial_state(task, rngs))
    action = np.random.default_rng(9).uniform(-1.2, 1.2, (n_worlds, n_robots, 2))
    results = []
    threads = numba.get_num_threads()
    try:
        for t in sorted({1, threads}):
            numba.set_num_threads(t)
            for run, extra in ((K.run_serial, ()), (K.run_worlds, (min(n_worlds, t),)), (K.run_robots, (t,))):
                args, outs = _kernel_args(task, state, action, K.MODE_TORQUE)
                run(*args, *extra)
                results.append(outs)
    finally:
        numba.set_num_threads(threads)
    for outs in results[1:]:
        for a, b in zip(results[0][:-1], outs[:-1], strict=True):
            np.testing.assert_array_equal(a, b)
        # contact candidates: the counts and the listed entries (the slots beyond are unused)
        na, nb = results[0][-1], outs[-1]
        np.testing.assert_array_equal(na[..., 0], nb[..., 0])
        used = np.arange(na.shape[-1] - 1) < na[..., :1]
        np.testing.assert_array_equal(np.where(used, na[..., 1:], -1), np.where(used, nb[..., 1:], -1))


def _digest(seconds=2.0):
    tr = se.simulate_batch(se.SwarmConfig.scenario("formation"), seconds, [0, 1, 2])
    h = hashlib.sha256()
    for t in tr:
        h.update(kernel_state(t).tobytes())
    return h.hexdigest()


@pytest.mark.slow
def test_results_are_identical_across_processes_and_thread_counts():
    code = "import sys; sys.path.insert(0, 'tests'); from test_kernel import _digest; print(_digest())"
    here = _digest()
    for threads in ("1", "2"):
        env = dict(os.environ, NUMBA_NUM_THREADS=threads)
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                             cwd=os.path.dirname(os.path.dirname(__file__)), check=True, timeout=600)
        assert out.stdout.strip() == here


@pytest.mark.parametrize("n_robots", [3, 100])
def test_contacts_are_credited_to_their_own_world(n_robots):
    """Of 256 worlds only world 200 has two robots touching: only it counts a collision
    (all pairs and grid)."""
    # positions are given; the start disc only has to be one a random draw could fill
    task = se.make_task(n_robots=n_robots, init_radius=1.2, delta=0.5,
                        sensing_method="all_pairs" if n_robots == 3 else "grid")
    E = 256 if n_robots == 3 else 8
    hit = 200 if n_robots == 3 else 5
    pos = np.zeros((E, n_robots, 2))
    pos[:, :, 0] = 0.5 * np.arange(n_robots)
    pos[hit, 1, 0] = 0.1  # robot 1 of world `hit` touches robot 0
    state = engine.initial_state(task, [np.random.default_rng(w) for w in range(E)], positions=pos,
                                 headings=np.zeros((E, n_robots)))
    state, out = engine.reset(task, state)
    collisions = out.world_info()["collisions"]
    assert collisions[hit] == 1 and collisions.sum() == 1
    contacts = out.robot[..., K.R_CONTACTS]
    assert contacts[hit, :3].tolist() == [1, 1, 0] and contacts.sum() == 2
    # the contact persists: no new onset in the next period
    state, out = engine.control_period(task, state, np.zeros((E, n_robots, 2)))
    assert out.world_info()["collisions"].sum() == 1


def test_collisions_equal_the_offline_count_when_robots_pile_up():
    """100 robots aggregating into a jammed cluster: the online count of contact onsets
    equals safety_metrics on the recorded positions, and all pairs and the grid give the
    same run (the contact candidates are kept in index order; the spring sums of eq. (1)
    add in another order, so to rounding, 1e-15 m over the first 50 periods; once the
    cluster forms, the solver's discrete decisions, a wheel sticking or a sweep stopping,
    amplify it: measured 1e-8 to 2e-8 m at 2 s and 0.3 to 1 mm at 8 s, depending on when
    the first decision differs)."""
    from swarm_env.metrics import safety_metrics

    runs = []
    for method in ("all_pairs", "grid"):
        task = se.make_task(scenario="aggregation", n_robots=100, init_radius=4.0, sensing_method=method)
        state = engine.initial_state(task, [np.random.default_rng(1)])
        state, out = engine.reset(task, state, reference=True)
        pos = [state.pos[0].copy()]
        for _ in range(800):
            state, out = engine.control_period(task, state)
            pos.append(state.pos[0].copy())
        offline = safety_metrics(np.array(pos), CFG.robot.diameter)
        assert out.world_info()["collisions"][0] == offline["collisions"] > 150
        assert out.robot[0, :, K.R_CONTACTS].max() >= 4  # a robot inside the cluster
        runs.append(np.array(pos))
    np.testing.assert_allclose(runs[0][:50], runs[1][:50], rtol=0, atol=1e-12)
    np.testing.assert_allclose(runs[0][:200], runs[1][:200], rtol=0, atol=1e-6)
    np.testing.assert_allclose(runs[0], runs[1], rtol=0, atol=5e-3)


@pytest.mark.slow
def test_compiled_code_is_cached_in_numba_cache_dir(tmp_path):
    """A fresh process with NUMBA_CACHE_DIR compiles into that directory."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    code = "import swarm_env as se; se.simulate(se.SwarmConfig.scenario('formation'), 0.05, 0)"
    cold = subprocess.run([sys.executable, "-c", code], env=env, check=True, timeout=600, capture_output=True,
                          text=True)
    cached = [p.name for p in tmp_path.rglob("*.nbi")]
    assert any("kernel" in name for name in cached), cached
    # the cold compile says so on stderr, once; a run that loads the cache says nothing
    assert cold.stderr.count("swarm_env: compiling the simulation kernel (run_serial)") == 1, cold.stderr
    assert str(tmp_path) in cold.stderr
    warm = subprocess.run([sys.executable, "-c", code], env=env, check=True, timeout=600, capture_output=True,
                          text=True)
    assert "compiling" not in warm.stderr, warm.stderr
    # a stamp of other sources marks the cache stale: this package's files are dropped
    (tmp_path / "swarm_env_sources.sha256").write_text("an older version")
    stale = next(tmp_path.rglob("kernel.*.nbi"))
    subprocess.run([sys.executable, "-c", "import swarm_env"], env=env, check=True, timeout=600)
    assert not stale.exists()
    assert (tmp_path / "swarm_env_sources.sha256").read_text() != "an older version"
