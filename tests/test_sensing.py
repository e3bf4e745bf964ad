"""Neighbour sensing: vectorised paths against a naive double loop, and against each other."""

import numpy as np
import pytest

from swarm_env.sensing import SensorNoise, sense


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


@pytest.mark.parametrize("method", ["dense", "pairs"])
def test_sensing_equals_naive_double_loop(method):
    rng = np.random.default_rng(0)
    pos = rng.uniform(-3, 3, size=(40, 2))
    e_vec, count, nearest, mask = naive(pos, 1.5, 1.8, 6)
    s = sense(pos, 1.5, 1.8, k=6, method=method)
    np.testing.assert_allclose(s.e_vec, e_vec, atol=1e-12)
    np.testing.assert_array_equal(s.count, count)
    np.testing.assert_array_equal(s.nearest_mask, mask)
    np.testing.assert_allclose(s.nearest, nearest, atol=1e-12)


def test_pairs_path_equals_dense_path_for_batches_and_large_swarms():
    rng = np.random.default_rng(1)
    pos = rng.uniform(-10, 10, size=(3, 400, 2))
    a = sense(pos, 1.0, 1.5, k=4, diameter=0.15, method="dense")
    b = sense(pos, 1.0, 1.5, k=4, diameter=0.15, method="pairs")
    for name in ["e_vec", "nearest", "min_dist"]:
        np.testing.assert_allclose(getattr(b, name), getattr(a, name), atol=1e-12, err_msg=name)
    for name in ["count", "nearest_mask", "contacts", "true_count", "edge_ok", "contact_keys"]:
        np.testing.assert_array_equal(getattr(b, name), getattr(a, name), err_msg=name)
    np.testing.assert_allclose(b.edge_err_sum, a.edge_err_sum, atol=1e-9)
    assert a.count.sum() > 0 and a.contacts.sum() > 0  # the case is not trivial


def test_large_swarm_pairs_path_builds_no_n_squared_array():
    """10,000 robots: the pairs path runs in far less memory than one N×N float array."""
    import tracemalloc

    rng = np.random.default_rng(2)
    n = 10_000
    pos = rng.uniform(0, 100, size=(n, 2))  # density 1 robot per m²
    tracemalloc.start()
    s = sense(pos, 1.0, 1.2, k=6, method="auto")
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 0.1 * n * n * 8
    # spot-check against the naive loop on a few robots
    idx = [0, 17, 4242, 9999]
    for i in idx:
        d = pos - pos[i]
        lj = np.hypot(d[:, 0], d[:, 1])
        sel = (lj < 1.2) & (np.arange(n) != i)
        expect = ((lj[sel] - 1.0) / lj[sel])[:, None] * d[sel]
        np.testing.assert_allclose(s.e_vec[i], expect.sum(axis=0), atol=1e-10)
        assert s.count[i] == sel.sum()


def test_fewer_neighbours_than_k_and_lonely_robots():
    pos = np.array([[0.0, 0.0], [1.0, 0.0], [10.0, 10.0]])
    s = sense(pos, 1.5, 1.8, k=3)
    assert s.count.tolist() == [1, 1, 0]
    assert s.nearest_mask.tolist() == [[True, False, False], [True, False, False], [False] * 3]
    np.testing.assert_allclose(s.e_vec[2], 0.0)
    np.testing.assert_allclose(s.e_vec[0], [-0.5, 0.0])  # too close: pushed away from robot 1
    assert np.isinf(s.min_dist[2])


def test_coincident_robots_give_no_nan():
    pos = np.array([[0.0, 0.0], [0.0, 0.0], [0.5, 0.0]])
    for method in ["dense", "pairs"]:
        s = sense(pos, 1.0, 1.2, k=2, diameter=0.15, method=method)
        assert np.all(np.isfinite(s.e_vec))
        assert s.contacts.tolist() == [1, 1, 0]


def test_noise_is_seeded_and_dropout_removes_neighbours():
    rng = np.random.default_rng(3)
    pos = rng.uniform(-2, 2, size=(30, 2))
    noise = SensorNoise(range_std=0.05, bearing_std=0.05, dropout=0.3)
    a = sense(pos, 1.0, 1.5, k=4, noise=noise, rng=np.random.default_rng(7))
    b = sense(pos, 1.0, 1.5, k=4, noise=noise, rng=np.random.default_rng(7))
    exact = sense(pos, 1.0, 1.5, k=4)
    np.testing.assert_array_equal(a.e_vec, b.e_vec)
    assert not np.allclose(a.e_vec, exact.e_vec)
    assert a.count.sum() < exact.count.sum()
    # without dropout, range noise of std σ changes each measured distance by about σ
    only_range = SensorNoise(range_std=0.05)
    c = sense(pos, 1.0, 1.5, k=1, noise=only_range, rng=np.random.default_rng(8))
    m = c.nearest_mask[:, 0] & exact.nearest_mask[:, 0]
    dn = np.linalg.norm(c.nearest[m, 0], axis=-1) - np.linalg.norm(exact.nearest[m, 0], axis=-1)
    assert 0.02 < dn.std() < 0.1
    with pytest.raises(ValueError, match="Generator"):
        sense(pos, 1.0, 1.5, noise=noise)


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
        sense(np.zeros((2, 2)), 1.0, 1.2, method="grid")
    with pytest.raises(ValueError, match="dropout"):
        SensorNoise(dropout=1.0)
    with pytest.raises(ValueError, match="range_std"):
        SensorNoise(range_std=-0.1)


def test_per_world_generators_make_worlds_independent():
    """World w of a batch with generators [g_0, g_1, ...] equals a single world with g_w."""
    rng = np.random.default_rng(5)
    noise = SensorNoise(range_std=0.05, bearing_std=0.05, dropout=0.2)
    for method, n in [("dense", 25), ("pairs", 150)]:
        pos = rng.uniform(-3, 3, size=(3, n, 2))
        batch = sense(pos, 1.0, 1.5, k=3, noise=noise, method=method,
                      rng=[np.random.default_rng(s) for s in (10, 11, 12)])
        for w, s in enumerate((10, 11, 12)):
            one = sense(pos[w], 1.0, 1.5, k=3, noise=noise, method=method, rng=np.random.default_rng(s))
            np.testing.assert_allclose(batch.e_vec[w], one.e_vec, atol=1e-12)
            np.testing.assert_array_equal(batch.count[w], one.count)


def test_true_edge_statistics():
    pos = np.array([[0.0, 0.0], [1.5, 0.0], [0.0, 1.7], [10.0, 0.0]])
    for method in ["dense", "pairs"]:
        s = sense(pos, 1.5, 1.8, method=method)
        assert s.true_count.tolist() == [2, 1, 1, 0]
        np.testing.assert_allclose(s.edge_err_sum, [0.2, 0.0, 0.2, 0.0], atol=1e-12)
        assert s.edge_ok.tolist() == [1, 1, 0, 0]


def test_chunked_dense_path_equals_one_block(monkeypatch):
    """Many worlds are sensed in blocks; the result equals one block, noise included."""
    import swarm_env.sensing as sensing

    rng = np.random.default_rng(11)
    pos = rng.uniform(-3, 3, size=(7, 12, 2))
    noise = SensorNoise(range_std=0.05, dropout=0.2)
    gens = lambda: [np.random.default_rng(s) for s in range(7)]  # noqa: E731
    whole = sense(pos, 1.0, 1.5, k=3, diameter=0.15, noise=noise, rng=gens())
    monkeypatch.setattr(sensing, "DENSE_CHUNK", 3)
    blocks = sense(pos, 1.0, 1.5, k=3, diameter=0.15, noise=noise, rng=gens())
    single = sense(pos, 1.0, 1.5, k=3, diameter=0.15, noise=noise, rng=np.random.default_rng(0))
    monkeypatch.setattr(sensing, "DENSE_CHUNK", 100)
    single_whole = sense(pos, 1.0, 1.5, k=3, diameter=0.15, noise=noise, rng=np.random.default_rng(0))
    for f in ["e_vec", "count", "nearest", "nearest_mask", "min_dist", "contacts", "edge_err_sum"]:
        np.testing.assert_array_equal(getattr(blocks, f), getattr(whole, f), err_msg=f)
        np.testing.assert_array_equal(getattr(single, f), getattr(single_whole, f), err_msg=f)
