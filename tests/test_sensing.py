"""Neighbour sensing: the compiled paths against a naive double loop, the numpy oracle and
each other; the counter-based noise; memory at 10,000 robots."""

import numpy as np
import pytest
from oracle import sensing as oracle

from swarm_env.config import SensorNoise
from swarm_env.sensing import normal, sense, uniform

METHODS = ["all_pairs", "grid"]


def naive(pos, delta, sr, k):
    """Eqs. (1)-(3) robot by robot, pair by pair, with explicit bearings γ_j."""
    n = len(pos)
    e_vec = np.zeros((n, 2))
    count = np.zeros(n, int)
    nearest = np.zeros((n, k, 2))
    mask = np.zeros((n, k), bool)
    for i in range(n):
        found = []
        for j in range(n):
            if i == j:
                continue
            dx, dy = pos[j] - pos[i]
            lj = np.hypot(dx, dy)
            if lj < sr:
                gamma = np.arctan2(dy, dx)
                e = lj - delta
                e_vec[i] += [e * np.cos(gamma), e * np.sin(gamma)]
                count[i] += 1
                found.append((lj, dx, dy))
        found.sort()
        for slot, (_, dx, dy) in enumerate(found[:k]):
            nearest[i, slot] = [dx, dy]
            mask[i, slot] = True
    return e_vec, count, nearest, mask


def neighbour_sets(pos, sr):
    """The set of robots within ``sr`` of each robot, by brute force."""
    d = np.linalg.norm(pos[:, None] - pos[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    return [set(np.flatnonzero(row < sr)) for row in d]


@pytest.mark.parametrize("method", METHODS)
def test_sensing_equals_naive_double_loop(method):
    rng = np.random.default_rng(0)
    pos = rng.uniform(-3, 3, size=(40, 2))
    e_vec, count, nearest, mask = naive(pos, 1.5, 1.8, 6)
    s = sense(pos, 1.5, 1.8, k=6, method=method)
    np.testing.assert_allclose(s.e_vec, e_vec, atol=1e-12)
    np.testing.assert_array_equal(s.count, count)
    np.testing.assert_array_equal(s.nearest_mask, mask)
    np.testing.assert_allclose(s.nearest, nearest, atol=1e-12)


def test_all_pairs_equals_the_numpy_oracle_bit_for_bit():
    """Same sums in the same order: the dense numpy oracle and the kernel agree exactly."""
    rng = np.random.default_rng(1)
    pos = rng.uniform(-2, 2, size=(5, 30, 2))
    a = sense(pos, 1.0, 1.5, k=4, diameter=0.15, method="all_pairs")
    b = oracle.sense(pos, 1.0, 1.5, k=4, diameter=0.15, method="dense")
    names = ["e_vec", "count", "nearest", "nearest_mask", "min_dist", "contacts", "true_count", "edge_ok"]
    for name in names:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    np.testing.assert_allclose(a.edge_err_sum, b.edge_err_sum, rtol=1e-14)
    assert a.contacts.sum() > 0 and a.count.sum() > 0  # the case is not trivial


def test_grid_equals_all_pairs_for_batches_and_large_swarms():
    rng = np.random.default_rng(1)
    pos = rng.uniform(-10, 10, size=(3, 400, 2))
    a = sense(pos, 1.0, 1.5, k=4, diameter=0.15, method="all_pairs")
    b = sense(pos, 1.0, 1.5, k=4, diameter=0.15, method="grid")
    for name in ["e_vec", "nearest", "min_dist", "edge_err_sum"]:
        np.testing.assert_allclose(getattr(b, name), getattr(a, name), atol=1e-12, err_msg=name)
    for name in ["count", "nearest_mask", "contacts", "true_count", "edge_ok"]:
        np.testing.assert_array_equal(getattr(b, name), getattr(a, name), err_msg=name)
    # identical neighbour sets, checked against brute force and against the oracle's KD-tree
    ref = oracle.sense(pos, 1.0, 1.5, k=4, diameter=0.15, method="pairs")
    np.testing.assert_array_equal(b.count, ref.count)
    np.testing.assert_allclose(b.e_vec, ref.e_vec, atol=1e-12)
    for w in range(3):
        sets = neighbour_sets(pos[w], 1.5)
        np.testing.assert_array_equal(b.count[w], [len(s) for s in sets])
        np.testing.assert_array_equal(b.contacts[w], [len(t) for t in neighbour_sets(pos[w], 0.15)])
    assert a.count.sum() > 0 and a.contacts.sum() > 0


def test_a_wide_spread_swarm_coarsens_the_grid_but_finds_every_neighbour():
    """Two clusters 1 km apart: the grid's cells grow (at most 4N cells) and stay correct."""
    rng = np.random.default_rng(12)
    pos = np.concatenate([rng.uniform(0, 3, (50, 2)), rng.uniform(1000, 1003, (50, 2))])
    a = sense(pos, 1.0, 1.5, k=3, method="all_pairs")
    b = sense(pos, 1.0, 1.5, k=3, method="grid")
    np.testing.assert_array_equal(a.count, b.count)
    np.testing.assert_allclose(a.e_vec, b.e_vec, atol=1e-12)


def test_large_swarm_grid_builds_no_n_squared_array():
    """10,000 robots: the grid path runs in far less memory than one N×N float array.

    numba's allocations are not seen by tracemalloc, so the peak resident memory of this
    process is read before and after (everything is compiled first on a small swarm)."""
    import resource

    rng = np.random.default_rng(2)
    sense(rng.uniform(0, 10, size=(100, 2)), 1.0, 1.2, k=6, method="grid")  # compile
    n = 10_000
    pos = rng.uniform(0, 100, size=(n, 2))  # density 1 robot per m²
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # KiB
    s = sense(pos, 1.0, 1.2, k=6, method="auto")
    grown = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) * 1024
    assert grown < 0.05 * n * n * 8  # an N×N float64 array is 800 MB
    # spot-check against the naive loop on a few robots
    for i in [0, 17, 4242, 9999]:
        d = pos - pos[i]
        lj = np.hypot(d[:, 0], d[:, 1])
        sel = (lj < 1.2) & (np.arange(n) != i)
        expect = ((lj[sel] - 1.0) / lj[sel])[:, None] * d[sel]
        np.testing.assert_allclose(s.e_vec[i], expect.sum(axis=0), atol=1e-10)
        assert s.count[i] == sel.sum()


@pytest.mark.parametrize("method", METHODS)
def test_contact_onsets_are_the_pairs_that_were_apart_before(method):
    pos = np.array([[0.0, 0.0], [0.1, 0.0], [0.2, 0.0], [5.0, 5.0]])
    prev = np.array([[0.0, 0.0], [0.1, 0.0], [0.4, 0.0], [5.0, 5.0]])  # robot 2 has just arrived
    fresh = sense(pos, 1.0, 1.2, diameter=0.15, method=method)
    later = sense(pos, 1.0, 1.2, diameter=0.15, method=method, prev_pos=prev)
    assert fresh.contacts.tolist() == [1, 2, 1, 0]
    assert fresh.onsets.tolist() == [1, 1, 0, 0]  # without a previous sample every contact begins
    assert later.onsets.tolist() == [0, 1, 0, 0]  # only 1-2 is new (counted by the lower index)


def test_fewer_neighbours_than_k_and_lonely_robots():
    pos = np.array([[0.0, 0.0], [1.0, 0.0], [10.0, 10.0]])
    for method in METHODS:
        s = sense(pos, 1.5, 1.8, k=3, method=method)
        assert s.count.tolist() == [1, 1, 0]
        assert s.nearest_mask.tolist() == [[True, False, False], [True, False, False], [False] * 3]
        np.testing.assert_allclose(s.e_vec[2], 0.0)
        np.testing.assert_allclose(s.e_vec[0], [-0.5, 0.0])  # too close: pushed away from robot 1
        assert np.isinf(s.min_dist[2])


def test_coincident_robots_give_no_nan():
    pos = np.array([[0.0, 0.0], [0.0, 0.0], [0.5, 0.0]])
    noise = SensorNoise(range_noise=0.05, bearing_noise=0.05)
    for method in METHODS:
        for nz in (None, noise):
            s = sense(pos, 1.0, 1.2, k=2, diameter=0.15, method=method, noise=nz, keys=3)
            assert np.all(np.isfinite(s.e_vec)) and np.all(np.isfinite(s.nearest))
            assert s.contacts.tolist() == [1, 1, 0]


def test_counter_based_draws_are_uniform_and_normal():
    """The hash draws: uniform in (0, 1] with the right moments, normal with mean 0 and std 1,
    and different for each (key, period, i, j, stream)."""
    u = np.array([uniform(np.uint64(7), 3, i, j, 0) for i in range(100) for j in range(100)])
    z = np.array([normal(np.uint64(7), 3, i, j, 1) for i in range(100) for j in range(100)])
    assert u.min() > 0 and u.max() <= 1
    assert abs(u.mean() - 0.5) < 0.01 and abs(u.var() - 1 / 12) < 0.003
    assert abs(z.mean()) < 0.03 and abs(z.std() - 1) < 0.03
    assert abs(np.corrcoef(u[:-1], u[1:])[0, 1]) < 0.03
    assert uniform(np.uint64(7), 3, 1, 2, 0) != uniform(np.uint64(7), 3, 2, 1, 0)
    assert uniform(np.uint64(7), 3, 1, 2, 0) != uniform(np.uint64(8), 3, 1, 2, 0)
    assert uniform(np.uint64(7), 3, 1, 2, 0) != uniform(np.uint64(7), 4, 1, 2, 0)


def test_noise_is_keyed_and_dropout_removes_neighbours():
    rng = np.random.default_rng(3)
    pos = rng.uniform(-2, 2, size=(30, 2))
    noise = SensorNoise(range_noise=0.05, bearing_noise=0.05, dropout=0.3)
    a = sense(pos, 1.0, 1.5, k=4, noise=noise, keys=7)
    b = sense(pos, 1.0, 1.5, k=4, noise=noise, keys=7)
    c = sense(pos, 1.0, 1.5, k=4, noise=noise, keys=8)
    exact = sense(pos, 1.0, 1.5, k=4)
    np.testing.assert_array_equal(a.e_vec, b.e_vec)
    assert not np.allclose(a.e_vec, c.e_vec)
    assert not np.allclose(a.e_vec, exact.e_vec)
    kept = a.count.sum() / exact.count.sum()
    assert 0.6 < kept < 0.8  # dropout 0.3
    np.testing.assert_array_equal(a.true_count, exact.true_count)  # the truth is not noisy
    # without dropout, range noise of std σ changes each measured distance by about σ
    c = sense(pos, 1.0, 1.5, k=1, noise=SensorNoise(range_noise=0.05), keys=8)
    m = c.nearest_mask[:, 0] & exact.nearest_mask[:, 0]
    dn = np.linalg.norm(c.nearest[m, 0], axis=-1) - np.linalg.norm(exact.nearest[m, 0], axis=-1)
    assert 0.02 < dn.std() < 0.1
    with pytest.raises(ValueError, match="keys"):
        sense(pos, 1.0, 1.5, noise=noise)


def test_noise_does_not_depend_on_the_visiting_order_or_the_batch():
    """A measurement's noise is a function of (key, period, i, j): grid and all pairs
    measure alike, and world w of a batch equals a single world with key w."""
    rng = np.random.default_rng(5)
    noise = SensorNoise(range_noise=0.05, bearing_noise=0.05, dropout=0.2)
    pos = rng.uniform(-3, 3, size=(3, 150, 2))
    keys = np.array([10, 11, 12], dtype=np.uint64)
    a = sense(pos, 1.0, 1.5, k=3, noise=noise, keys=keys, step=4, method="all_pairs")
    b = sense(pos, 1.0, 1.5, k=3, noise=noise, keys=keys, step=4, method="grid")
    np.testing.assert_array_equal(a.count, b.count)
    np.testing.assert_allclose(a.e_vec, b.e_vec, atol=1e-12)
    for w in range(3):
        one = sense(pos[w], 1.0, 1.5, k=3, noise=noise, keys=keys[w], step=4, method="grid")
        np.testing.assert_array_equal(b.e_vec[w], one.e_vec)
    other_period = sense(pos, 1.0, 1.5, k=3, noise=noise, keys=keys, step=5)
    assert not np.allclose(other_period.e_vec, a.e_vec)


@pytest.mark.parametrize(
    "pos, match",
    [
        (np.zeros((3, 3)), "shape"),
        (np.zeros(3), "shape"),
        (np.array([[0.0, np.nan], [1.0, 1.0]]), "NaN"),
    ],
)
def test_bad_positions_raise(pos, match):
    with pytest.raises(ValueError, match=match):
        sense(pos, 1.0, 1.2)


def test_bad_method_and_noise_raise():
    with pytest.raises(ValueError, match="method"):
        sense(np.zeros((2, 2)), 1.0, 1.2, method="dense")
    with pytest.raises(ValueError, match="dropout"):
        SensorNoise(dropout=1.0)
    with pytest.raises(ValueError, match="range_noise"):
        SensorNoise(range_noise=-0.1)
    with pytest.raises(TypeError, match="range_noise"):
        SensorNoise(range_noise="1e-2")


def test_true_edge_statistics():
    pos = np.array([[0.0, 0.0], [1.5, 0.0], [0.0, 1.7], [10.0, 0.0]])
    for method in METHODS:
        s = sense(pos, 1.5, 1.8, method=method)
        assert s.true_count.tolist() == [2, 1, 1, 0]
        np.testing.assert_allclose(s.edge_err_sum, [0.2, 0.0, 0.2, 0.0], atol=1e-12)
        assert s.edge_ok.tolist() == [1, 1, 0, 0]


@pytest.mark.parametrize("far", [5153960754.6, 1e300])
def test_a_grid_over_astronomical_spreads_stays_in_bounds(far):
    """A spread so wide that the cell count would overflow an integer coarsens the grid
    (found by review: it used to write out of bounds)."""
    pos = np.array([[0.0, 0.0], [0.1, 0.0], [far, -far]])
    s = sense(pos, 1.0, 1.2, diameter=0.15, method="grid")
    assert s.count.tolist() == [1, 1, 0] and s.contacts.tolist() == [1, 1, 0]


def test_initial_positions_beyond_the_limit_are_refused():
    import swarm_env as se
    from swarm_env import engine

    task = se.make_task(n_robots=3, init_radius=1.0)
    pos = np.array([[[0.0, 0.0], [1.0, 0.0], [2e7, 0.0]]])
    with pytest.raises(ValueError, match="within"):
        engine.initial_state(task, [np.random.default_rng(0)], positions=pos)
