"""Metrics against hand-built cases with known answers."""

import numpy as np
import pytest

from swarm_env.metrics import (
    aggregation_metrics,
    convergence_time,
    formation_metrics,
    safety_metrics,
)


def triangular_lattice(rows, cols, a):
    pts = [[(c + 0.5 * (r % 2)) * a, r * a * np.sqrt(3) / 2] for r in range(rows) for c in range(cols)]
    return np.array(pts)


def test_perfect_lattice_scores_perfectly():
    pos = triangular_lattice(5, 5, 1.5)
    m = formation_metrics(pos, 1.5, 1.8)
    assert m["edge_error_mean"] == pytest.approx(0.0, abs=1e-12)
    assert m["edge_fraction_within_10pct"] == 1.0
    assert m["neighbours_max"] == 6  # interior robots of a triangular lattice
    assert m["isolated_robots"] == 0


def test_compressed_lattice_has_the_compression_as_error():
    pos = triangular_lattice(4, 4, 1.2)
    m = formation_metrics(pos, 1.5, 1.8)
    assert m["edge_error_mean"] == pytest.approx(0.2)
    assert m["edge_fraction_within_10pct"] == 0.0


def test_convergence_time_is_the_last_entry_into_tolerance():
    t = np.arange(6) * 1.0
    e = np.array([[1.0, 1.0], [0.01, 0.5], [0.01, 0.01], [0.2, 0.01], [0.01, 0.01], [0.0, 0.0]])
    assert convergence_time(t, e, 0.05) == 4.0
    e_late = e.copy()
    e_late[-1, 1] = 1.0
    assert np.isnan(convergence_time(t, e_late, 0.05))


def test_collisions_count_contact_onsets():
    # robot 1 approaches robot 0, touches for two samples, leaves, touches again
    x1 = np.array([1.0, 0.1, 0.1, 1.0, 0.05])
    pos = np.zeros((5, 2, 2))
    pos[:, 1, 0] = x1
    m = safety_metrics(pos, 0.15)
    assert m["collisions"] == 2
    assert m["min_distance"] == pytest.approx(0.05)
    assert m["contact_fraction"] == pytest.approx(3 / 5)


def test_large_swarm_safety_path_equals_the_dense_one():
    rng = np.random.default_rng(0)
    pos = rng.uniform(0, 6, size=(4, 250, 2))
    big = safety_metrics(pos, 0.15)
    small = [safety_metrics(pos[:, :200], 0.15)]  # dense path on a subset
    assert big["min_distance"] <= small[0]["min_distance"]
    from swarm_env.metrics import pair_distances

    d = pair_distances(pos)
    contact = d < 0.15
    assert big["min_distance"] == pytest.approx(d.min())
    assert big["collisions"] == contact[0].sum() + np.sum(contact[1:] & ~contact[:-1])


def test_aggregation_metrics_on_a_square():
    pos = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])
    m = aggregation_metrics(pos)
    assert m["radius_of_gyration"] == pytest.approx(np.sqrt(2))
    assert m["nearest_neighbour_mean"] == pytest.approx(2.0)
