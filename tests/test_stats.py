"""The protocol's interval estimates: known values, coverage by simulation, ranges kept."""

import math

import numpy as np
import pytest

from baselines import stats


def test_wilson_matches_the_closed_form_and_stays_in_range():
    z = 1.959963984540054
    e = stats.wilson(0, 16)
    assert e.value == 0.0 and e.lo == 0.0
    assert e.hi == pytest.approx(z * z / (16 + z * z), rel=1e-12)  # k = 0: upper bound z²/(n + z²)
    e = stats.wilson(16, 16)
    assert e.hi == 1.0 and e.lo == pytest.approx(16 / (16 + z * z), rel=1e-12)
    e = stats.wilson(5, 20)
    assert e.lo < 0.25 < e.hi and 0.0 <= e.lo and e.hi <= 1.0
    assert math.isnan(stats.wilson(0, 0).value)
    with pytest.raises(ValueError):
        stats.wilson(3, 2)


def test_wilson_covers_the_true_fraction():
    rng = np.random.default_rng(1)
    p, n, reps = 0.3, 16, 2000
    est = [stats.wilson(int(k), n) for k in rng.binomial(n, p, reps)]
    hits = sum(e.lo <= p <= e.hi for e in est)
    assert 0.92 <= hits / reps <= 0.99


def test_bootstrap_mean_covers_and_is_reproducible():
    rng = np.random.default_rng(2)
    cover = 0
    for _ in range(150):
        e = stats.bootstrap(rng.normal(1.0, 2.0, 16))
        cover += e.lo <= 1.0 <= e.hi
    assert 0.85 <= cover / 150 <= 0.99  # BCa at n = 16 undercovers a little
    x = rng.normal(size=10)
    assert stats.bootstrap(x) == stats.bootstrap(x)


def test_bootstrap_of_bounded_values_stays_in_their_range_and_handles_constants():
    x = np.array([0.0] * 14 + [1.0, 3.0])  # counts, mostly zero: no negative lower bound
    e = stats.bootstrap(x)
    assert 0.0 <= e.lo <= e.value <= e.hi <= 3.0
    c = stats.bootstrap([2.0, 2.0, 2.0])
    assert (c.value, c.lo, c.hi) == (2.0, 2.0, 2.0)
    assert stats.bootstrap([np.nan, 1.0, 3.0]).n == 2
    assert math.isnan(stats.bootstrap([]).value)
    with pytest.raises(ValueError):
        stats.bootstrap([1.0], "mode")


def test_iqm_is_the_mean_of_the_middle_half():
    x = np.arange(8.0)  # middle half: 2, 3, 4, 5
    assert stats.iqm(x) == pytest.approx(3.5)
    assert stats.bootstrap(x, "iqm").value == pytest.approx(3.5)


def test_paired_difference_sees_a_shift_hidden_by_between_seed_spread():
    rng = np.random.default_rng(3)
    base = rng.normal(0.0, 5.0, 16)  # seeds differ much more than the policies do
    a, b = base + 0.5 + rng.normal(0, 0.1, 16), base
    d = stats.paired(a, b)
    assert d.excludes_zero() and d.lo > 0.3 and d.hi < 0.7
    assert not stats.bootstrap(a).lo > stats.bootstrap(b).hi  # unpaired intervals overlap
    with pytest.raises(ValueError):
        stats.paired([1.0, 2.0], [1.0])


def test_censored_median_counts_never_as_later_than_every_time():
    t = [5.0, 6.0, 7.0, np.nan, np.nan]
    e = stats.censored_median(t)
    assert e.value == 7.0  # the mean of the survivors would say 6
    assert math.isinf(stats.censored_median([5.0, np.nan, np.inf]).value)
    t16 = np.arange(1.0, 17.0)
    e = stats.censored_median(t16)  # n = 16 at 95 %: order statistics 4 and 13
    assert (e.value, e.lo, e.hi) == (8.5, 4.0, 13.0)
    rng = np.random.default_rng(4)
    cover = 0
    for _ in range(1000):
        x = rng.exponential(10.0, 16)
        x[x > 12.0] = np.nan  # censored at the horizon; the true median 10 ln 2 is below it
        m = stats.censored_median(x)
        cover += m.lo <= 10.0 * math.log(2.0) <= m.hi
    assert cover / 1000 >= 0.95  # the order-statistic interval is conservative


def test_restricted_mean_counts_never_as_the_horizon():
    e = stats.restricted_mean([10.0, np.nan, 20.0, np.inf], horizon=30.0)
    assert e.value == pytest.approx((10 + 30 + 20 + 30) / 4)
    assert 10.0 <= e.lo <= e.hi <= 30.0


def test_iqm_over_runs_is_the_pooled_iqm_with_an_interval_that_narrows_with_runs():
    rng = np.random.default_rng(5)
    few = rng.normal(0.6, 0.1, (3, 16))
    many = rng.normal(0.6, 0.1, (12, 16))
    e3, e12 = stats.iqm_over_runs(few), stats.iqm_over_runs(many)
    assert e3.value == pytest.approx(stats.iqm(few.ravel()))
    assert e3.lo <= e3.value <= e3.hi and few.min() <= e3.lo and e3.hi <= few.max()
    assert e12.hi - e12.lo < e3.hi - e3.lo
    one = stats.iqm_over_runs(few[:1])
    assert one.lo == one.hi == one.value
    with pytest.raises(ValueError):
        stats.iqm_over_runs(np.zeros(4))
