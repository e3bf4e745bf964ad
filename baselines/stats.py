"""Interval estimates for few runs: what every table and curve of the protocol reports.

``docs/benchmark.md`` says which statistic goes where. All intervals are two-sided at
``conf`` (default 95 %) and stay inside the range of what they estimate:

* :func:`wilson`: a fraction of successes (seeds that settled, robots in the goal);
* :func:`bootstrap`: a mean, a median or the interquartile mean (IQM) of per-seed values,
  scipy's bias-corrected and accelerated (BCa) bootstrap; a percentile interval of a
  statistic of values in ``[lo, hi]`` lies in ``[lo, hi]``, and BCa's too (it picks other
  percentiles of the same bootstrap distribution);
* :func:`paired`: the mean per-seed difference ``a - b`` of two policies on the same seeds
  (the difference against the strongest baseline in every table);
* :func:`censored_median`: a time that may never come (settling, arrival), "never" counted
  as later than any time (type I censoring at the horizon): the median with its
  distribution-free interval from order statistics, ``inf`` where the median is "never";
  and :func:`restricted_mean`, the mean of ``min(t, horizon)``;
* :func:`iqm_over_runs`: the IQM of a ``(runs, seeds)`` score matrix across training
  seeds with a stratified bootstrap over runs (the estimate ``rliable`` recommends for few
  runs: Agarwal et al., "Deep RL at the edge of the statistical precipice", 2021).

Resampling uses a fixed generator (``seed``), so a table is reproducible.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import stats as sps

__all__ = ["Estimate", "wilson", "bootstrap", "paired", "censored_median", "restricted_mean", "iqm",
           "iqm_over_runs", "CONF", "N_RESAMPLES"]

CONF = 0.95
N_RESAMPLES = 4000


@dataclass(frozen=True)
class Estimate:
    """A point estimate with its interval ``[lo, hi]`` over ``n`` values (``nan`` if none)."""

    value: float
    lo: float
    hi: float
    n: int

    def excludes_zero(self) -> bool:
        """The interval lies strictly on one side of zero."""
        return self.lo > 0.0 or self.hi < 0.0

    def as_dict(self) -> dict[str, float | int]:
        return {"value": self.value, "lo": self.lo, "hi": self.hi, "n": self.n}

    def fmt(self, digits: int = 3) -> str:
        """``value [lo, hi]``, ``never`` for an infinite value."""
        def f(v: float) -> str:
            if math.isnan(v):
                return "–"
            return "never" if math.isinf(v) else f"{v:.{digits}g}"
        return f"{f(self.value)} [{f(self.lo)}, {f(self.hi)}]"


_NAN = Estimate(math.nan, math.nan, math.nan, 0)


def iqm(x: np.ndarray, axis: int = -1) -> np.ndarray:
    """The interquartile mean: the mean of the middle 50 % (scipy's ``trim_mean`` at 25 %)."""
    return sps.trim_mean(x, 0.25, axis=axis)


def wilson(successes: int, n: int, conf: float = CONF) -> Estimate:
    """The fraction ``successes / n`` with its Wilson score interval (inside ``[0, 1]``)."""
    if n <= 0:
        return _NAN
    if not 0 <= successes <= n:
        raise ValueError(f"successes must lie in [0, n={n}], got {successes}")
    z = sps.norm.ppf(0.5 + conf / 2.0)
    p = successes / n
    den = 1.0 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return Estimate(p, max(0.0, mid - half), min(1.0, mid + half), n)


_STATS = {"mean": np.mean, "median": np.median, "iqm": iqm}


def bootstrap(values, statistic: str = "mean", conf: float = CONF, seed: int = 0) -> Estimate:
    """``statistic`` (``"mean"``, ``"median"``, ``"iqm"``) of the finite ``values`` with
    its BCa bootstrap interval. A single value, or values that are all equal, give a
    zero-width interval (nothing varies to resample)."""
    if statistic not in _STATS:
        raise ValueError(f"statistic must be one of {sorted(_STATS)}, got {statistic!r}")
    x = np.asarray(values, dtype=np.float64).ravel()
    x = x[np.isfinite(x)]
    if x.size == 0:
        return _NAN
    fn = _STATS[statistic]
    value = float(fn(x))
    if x.size == 1 or np.all(x == x[0]):
        return Estimate(value, value, value, int(x.size))
    res = sps.bootstrap((x,), lambda s, axis=-1: fn(s, axis=axis), confidence_level=conf,
                        n_resamples=N_RESAMPLES, method="BCa", rng=np.random.default_rng(seed))
    lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
    if not (math.isfinite(lo) and math.isfinite(hi)):  # BCa degenerate (e.g. one outlier): percentile
        res = sps.bootstrap((x,), lambda s, axis=-1: fn(s, axis=axis), confidence_level=conf,
                            n_resamples=N_RESAMPLES, method="percentile", rng=np.random.default_rng(seed))
        lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
    return Estimate(value, min(lo, value), max(hi, value), int(x.size))


def paired(a, b, conf: float = CONF, seed: int = 0) -> Estimate:
    """The mean of the per-seed differences ``a[k] - b[k]`` (pairs where both are finite)
    with its BCa bootstrap interval."""
    a = np.asarray(a, dtype=np.float64).ravel()
    b = np.asarray(b, dtype=np.float64).ravel()
    if a.shape != b.shape:
        raise ValueError(f"paired values need equal lengths, got {a.size} and {b.size}")
    d = a - b
    return bootstrap(d[np.isfinite(d)], "mean", conf, seed)


def censored_median(times, conf: float = CONF) -> Estimate:
    """The median of event times where ``nan`` or ``inf`` means "never" (counted as later
    than every observed time), with the distribution-free interval of the median from
    order statistics (binomial, Conover 1999 §3.2). ``value`` or ``hi`` is ``inf`` where
    the median or the upper bound is "never"."""
    t = np.asarray(times, dtype=np.float64).ravel()
    n = t.size
    if n == 0:
        return _NAN
    t = np.sort(np.where(np.isnan(t), np.inf, t))
    value = float(np.median(t)) if n % 2 else float(t[n // 2 - 1] / 2 + t[n // 2] / 2)
    # the largest j with P(B < j) <= alpha/2, B ~ Bin(n, 1/2): [t_(j), t_(n-j+1)] (1-based)
    alpha = 1.0 - conf
    j = int(sps.binom.ppf(alpha / 2.0, n, 0.5))
    if j >= 1 and sps.binom.cdf(j - 1, n, 0.5) > alpha / 2.0:
        j -= 1
    if j < 1:  # too few values for the level: the whole range
        return Estimate(value, float(t[0]), math.inf, n)
    return Estimate(value, float(t[j - 1]), float(t[n - j]), n)


def restricted_mean(times, horizon: float, conf: float = CONF, seed: int = 0) -> Estimate:
    """The mean of ``min(t, horizon)`` with "never" (``nan``/``inf``) counted as
    ``horizon``: the restricted mean time, with its bootstrap interval (inside
    ``[0, horizon]``)."""
    t = np.asarray(times, dtype=np.float64).ravel()
    t = np.minimum(np.where(np.isnan(t), np.inf, t), horizon)
    return bootstrap(t, "mean", conf, seed)


def iqm_over_runs(scores, conf: float = CONF, seed: int = 0, n_resamples: int = N_RESAMPLES) -> Estimate:
    """The IQM of a ``(runs, seeds)`` matrix (one row per training seed, one column per
    evaluation seed) with a stratified bootstrap: for each resample, runs are drawn with
    replacement independently in every column, as ``rliable`` does per task. The interval
    is the percentile interval of the resampled IQMs."""
    s = np.asarray(scores, dtype=np.float64)
    if s.ndim != 2 or s.size == 0:
        raise ValueError(f"scores must be a non-empty (runs, seeds) matrix, got shape {s.shape}")
    value = float(iqm(s.ravel()))
    runs, cols = s.shape
    if runs == 1 or np.all(s == s.flat[0]):
        return Estimate(value, value, value, runs)
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, runs, size=(n_resamples, runs, cols))
    res = np.take_along_axis(s[None, :, :].repeat(n_resamples, axis=0), idx, axis=1)
    boot = iqm(res.reshape(n_resamples, -1), axis=1)
    a = (1.0 - conf) / 2.0
    lo, hi = np.quantile(boot, [a, 1.0 - a])
    return Estimate(value, float(min(lo, value)), float(max(hi, value)), runs)
