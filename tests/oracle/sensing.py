"""Limited-range neighbour sensing and the distance-error vector of eqs. (1)-(3).

Robot ``i`` senses every robot ``j ≠ i`` whose centre lies closer than the sensing range
``SR``: its distance ``l_j`` and bearing ``γ_j``. From these it forms the distance-error
vector (our reading of eqs. (1)-(3), see ``docs/model.md``)

    e_δ⃗ = Σ_j (l_j − δ) (cos γ_j, sin γ_j),

the net pull of virtual springs of rest length ``δ``; the goal point ``R_z`` of Fig. 1 is
``A + e_δ⃗``. Two implementations give the same result:

* ``dense``: all pairs at once as ``(..., N, N)`` arrays; fastest for small swarms and
  for many worlds of a small swarm.
* ``pairs``: a KD-tree (``scipy.spatial.cKDTree``) finds the pairs within range, and the
  sums are accumulated with ``np.bincount``; memory grows with the number of sensed
  pairs, never ``N²``. Many worlds go into one tree, each shifted far from the others.

Optional sensor noise (Gaussian on range and bearing) and dropout (each directed
measurement lost with a probability) draw from an explicit ``numpy.random.Generator``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["SensorNoise", "Sensed", "sense", "DENSE_MAX_N"]

DENSE_MAX_N = 128  # "auto" uses the dense path up to this many robots per world
DENSE_CHUNK = 128  # worlds per block in the dense path (measured: blocks of 64-256 are fastest)


@dataclass(frozen=True)
class SensorNoise:
    """Sensor imperfections.

    Attributes:
        range_std: standard deviation of the range noise [m].
        bearing_std: standard deviation of the bearing noise [rad].
        dropout: probability that one robot misses one neighbour in one period [-].
    """

    range_std: float = 0.0
    bearing_std: float = 0.0
    dropout: float = 0.0

    def __post_init__(self) -> None:
        from swarm_env.params import check_range

        check_range("SensorNoise", "range_std", self.range_std, 0.0)
        check_range("SensorNoise", "bearing_std", self.bearing_std, 0.0)
        check_range("SensorNoise", "dropout", self.dropout, 0.0, 1.0, hi_open=True)

    @property
    def active(self) -> bool:
        """Whether any imperfection is switched on."""
        return self.range_std > 0 or self.bearing_std > 0 or self.dropout > 0


@dataclass(frozen=True)
class Sensed:
    """What each robot senses, in the world frame.

    Attributes:
        e_vec: distance-error vector ``e_δ⃗`` ``(..., N, 2)`` [m].
        count: number of sensed neighbours ``(..., N)``.
        nearest: relative positions of the ``K`` nearest sensed neighbours, nearest first,
            zero where missing, ``(..., N, K, 2)`` [m].
        nearest_mask: which of those ``K`` slots hold a neighbour ``(..., N, K)``.
        min_dist: true distance to the nearest other robot if closer than
            ``max(SR, diameter)``, else ``inf`` ``(..., N)`` [m].
        contacts: number of robots closer than ``diameter`` (collisions) ``(..., N)``.
        true_count: robots truly within ``SR`` (before dropout) ``(..., N)``.
        edge_err_sum: ``Σ_j |l_j − δ|`` over the robots truly within ``SR`` ``(..., N)`` [m].
        edge_ok: how many of those have ``|l_j − δ| < 0.1 δ`` ``(..., N)``.
        contact_keys: sorted keys ``w·N² + i·N + j`` (``i < j``, ``w`` the flat world index)
            of the pairs closer than ``diameter``, 1-D int64.
    """

    e_vec: np.ndarray
    count: np.ndarray
    nearest: np.ndarray
    nearest_mask: np.ndarray
    min_dist: np.ndarray
    contacts: np.ndarray
    true_count: np.ndarray
    edge_err_sum: np.ndarray
    edge_ok: np.ndarray
    contact_keys: np.ndarray




def _seq_sum(a: np.ndarray) -> np.ndarray:
    """Sum over the last axis in index order (numpy's ``sum`` is pairwise)."""
    out = np.zeros(a.shape[:-1])
    for j in range(a.shape[-1]):
        out = out + a[..., j]
    return out


def _draw(rng, sizes: Sequence[int], fn) -> np.ndarray:
    """Draw ``sum(sizes)`` values; with one generator per world, world ``w`` draws ``sizes[w]``."""
    if isinstance(rng, np.random.Generator):
        return fn(rng, int(sum(sizes)))
    if len(rng) != len(sizes):
        raise ValueError(f"sense: {len(rng)} generators given for {len(sizes)} worlds")
    return np.concatenate([fn(g, int(k)) for g, k in zip(rng, sizes, strict=True)])


def _measure(
    dx: np.ndarray, dy: np.ndarray, dist: np.ndarray, noise: SensorNoise | None, rng, sizes: Sequence[int]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """Apply dropout, range and bearing noise to flat-ordered measurements.

    ``dx, dy`` are the relative positions and ``dist`` the distances, all of one shape;
    ``sizes`` splits the measurements, in C order, into worlds (for per-world generators).
    Returns the measured ``dx, dy``, the measured distance and the kept mask.
    """
    if noise is None or not noise.active:
        return dx, dy, dist, None
    if rng is None:
        raise ValueError("sense: noise is active but no numpy.random.Generator was given")
    shape = dist.shape
    keep = None
    if noise.dropout > 0:
        keep = _draw(rng, sizes, lambda g, k: g.random(k)).reshape(shape) >= noise.dropout
    m_dist = dist
    if noise.range_std > 0:
        n_r = _draw(rng, sizes, lambda g, k: g.standard_normal(k)).reshape(shape)
        m_dist = np.maximum(dist + noise.range_std * n_r, 0.0)
    finite = np.isfinite(dist) & (dist > 0)
    ux = np.divide(dx, dist, out=np.zeros_like(dx), where=finite)
    uy = np.divide(dy, dist, out=np.zeros_like(dy), where=finite)
    if noise.bearing_std > 0:
        ang = noise.bearing_std * _draw(rng, sizes, lambda g, k: g.standard_normal(k)).reshape(shape)
        c, s = np.cos(ang), np.sin(ang)
        ux, uy = c * ux - s * uy, s * ux + c * uy
    m_fin = np.where(np.isfinite(m_dist), m_dist, 0.0)
    return ux * m_fin, uy * m_fin, m_dist, keep


def _spring_weight(m_dist: np.ndarray, delta: float, valid: np.ndarray) -> np.ndarray:
    """``(l_j − δ) / l_j`` for valid pairs, 0 elsewhere: ``e_j (cos γ_j, sin γ_j) = w_j · rel_j``.

    Guarded: a neighbour at distance 0 has no bearing and contributes nothing.
    """
    ok = valid & (m_dist > 0)
    return np.divide(m_dist - delta, m_dist, out=np.zeros_like(m_dist), where=ok)


def _dense(pos, delta, sr, k, diameter, noise, rng) -> Sensed:
    n = pos.shape[-2]
    x, y = pos[..., 0], pos[..., 1]
    dx = x[..., None, :] - x[..., :, None]  # dx[..., i, j] = x_j − x_i (component-wise: fast)
    dy = y[..., None, :] - y[..., :, None]
    dist = np.sqrt(dx * dx + dy * dy)
    diag = np.arange(n)
    dist[..., diag, diag] = np.inf  # a robot does not sense itself
    true_valid = dist < sr
    true_count = true_valid.sum(axis=-1)
    n_worlds = int(np.prod(pos.shape[:-2])) if pos.ndim > 2 else 1
    m_dx, m_dy, m_dist, keep = _measure(dx, dy, dist, noise, rng, [n * n] * n_worlds)
    if keep is None:
        valid, count = true_valid, true_count
    else:
        valid = true_valid & keep
        count = valid.sum(axis=-1)
    w = _spring_weight(m_dist, delta, valid)
    e_vec = np.stack([_seq_sum(w * m_dx), _seq_sum(w * m_dy)], axis=-1)
    d_min = dist.min(axis=-1)
    min_dist = np.where(d_min < max(sr, diameter), d_min, np.inf)
    touching = dist < diameter
    contacts = touching.sum(axis=-1)
    flat_touch = np.triu(touching.reshape((-1, n, n)), k=1)
    w_, i_, j_ = np.nonzero(flat_touch)
    contact_keys = (w_ * n * n + i_ * n + j_).astype(np.int64)
    err = np.where(true_valid, np.abs(dist - delta), np.inf)
    stats = (
        true_count,
        np.where(true_valid, err, 0.0).sum(axis=-1),
        (err < 0.1 * delta).sum(axis=-1),
    )
    nearest = np.zeros(pos.shape[:-1] + (k, 2))
    nearest_mask = np.zeros(pos.shape[:-1] + (k,), dtype=bool)
    if k > 0 and n > 1:
        key = np.where(valid, m_dist, np.inf)
        kk = min(k, n - 1)
        if kk < n - 1:  # the kk smallest, then sorted: cheaper than sorting every row
            idx = np.argpartition(key, kk - 1, axis=-1)[..., :kk]
            sel_d = np.take_along_axis(key, idx, axis=-1)
            order = np.argsort(sel_d, axis=-1)
            idx = np.take_along_axis(idx, order, axis=-1)
            sel_d = np.take_along_axis(sel_d, order, axis=-1)
        else:
            idx = np.argsort(key, axis=-1)[..., :kk]
            sel_d = np.take_along_axis(key, idx, axis=-1)
        mask = np.isfinite(sel_d)
        nearest[..., :kk, 0] = np.where(mask, np.take_along_axis(m_dx, idx, axis=-1), 0.0)
        nearest[..., :kk, 1] = np.where(mask, np.take_along_axis(m_dy, idx, axis=-1), 0.0)
        nearest_mask[..., :kk] = mask
    return Sensed(e_vec, count, nearest, nearest_mask, min_dist, contacts, *stats, contact_keys)


def _pair_keys(a: np.ndarray, b: np.ndarray, n: int) -> np.ndarray:
    """Sorted keys ``w·N² + i·N + j`` (``i < j``) for flat robot indices ``a, b`` of one world."""
    lo, hi = np.minimum(a, b), np.maximum(a, b)
    return np.sort((lo // n) * n * n + (lo % n) * n + (hi % n)).astype(np.int64)


def _directed_sums(flat, pr, n, delta, sr, diameter, noise, rng):
    """Sums over directed measurements (with noise: i's view of j differs from j's of i)."""
    n_tot = flat.shape[0]
    reach = max(sr, diameter)
    # Order by (i, j) so that noise draws do not depend on the tree's order.
    i = np.concatenate([pr[:, 0], pr[:, 1]])
    j = np.concatenate([pr[:, 1], pr[:, 0]])
    order = np.argsort(i * n_tot + j, kind="stable")
    i, j = i[order], j[order]
    dx = flat[j, 0] - flat[i, 0]
    dy = flat[j, 1] - flat[i, 1]
    dist = np.sqrt(dx * dx + dy * dy)
    near = dist < reach
    i, j, dx, dy, dist = i[near], j[near], dx[near], dy[near], dist[near]
    contacts = np.bincount(i, weights=(dist < diameter), minlength=n_tot).astype(int)
    in_range = dist < sr
    i, dx, dy, dist = i[in_range], dx[in_range], dy[in_range], dist[in_range]
    err = np.abs(dist - delta)
    true_count = np.bincount(i, minlength=n_tot)
    stats = (
        true_count,
        np.bincount(i, weights=err, minlength=n_tot),
        np.bincount(i, weights=err < 0.1 * delta, minlength=n_tot).astype(int),
    )
    sizes = np.bincount(i // n, minlength=n_tot // n)  # the pairs are sorted by i, hence by world
    m_dx, m_dy, m_dist, keep = _measure(dx, dy, dist, noise, rng, sizes)
    valid = np.ones(i.shape, dtype=bool) if keep is None else keep
    w = _spring_weight(m_dist, delta, valid)
    e_vec = np.stack([np.bincount(i, weights=w * m_dx, minlength=n_tot),
                      np.bincount(i, weights=w * m_dy, minlength=n_tot)], axis=-1)
    count = true_count if keep is None else np.bincount(i, weights=valid, minlength=n_tot).astype(int)
    return e_vec, count, contacts, stats, i, m_dx, m_dy, m_dist, valid


def _pairs(pos, delta, sr, k, diameter, noise, rng) -> Sensed:
    from scipy.spatial import cKDTree

    batch = pos.shape[:-2]
    n = pos.shape[-2]
    flat = pos.reshape(-1, 2)
    n_tot = flat.shape[0]
    reach = max(sr, diameter)
    pad = reach * (1.0 + 1e-9) + 1e-12  # the tree's radius; the exact test is done below
    if batch:
        # One tree for all worlds: world w is shifted by w * gap along x.
        lo, hi = flat.min(axis=0), flat.max(axis=0)
        gap = float(hi[0] - lo[0]) + 4.0 * reach + 1.0
        world = np.repeat(np.arange(n_tot // n), n)
        tree_pts = flat - lo + np.stack([world * gap, np.zeros(n_tot)], -1)
    else:
        tree_pts = flat
    tree = cKDTree(tree_pts)
    pr = tree.query_pairs(pad, output_type="ndarray")
    noisy = noise is not None and noise.active
    if noisy:
        e_vec, count, contacts, stats, i, m_dx, m_dy, m_dist, valid = _directed_sums(
            flat, pr, n, delta, sr, diameter, noise, rng)
        dxp = flat[pr[:, 1]] - flat[pr[:, 0]]
        touch = np.hypot(dxp[:, 0], dxp[:, 1]) < diameter
        contact_keys = _pair_keys(pr[touch, 0], pr[touch, 1], n)
    else:
        # noise-free: each unordered pair once; robot j gets the opposite contribution
        a, b = pr[:, 0], pr[:, 1]
        dx = flat[b, 0] - flat[a, 0]
        dy = flat[b, 1] - flat[a, 1]
        dist = np.sqrt(dx * dx + dy * dy)
        near = dist < reach  # the tree used a padded radius: drop the (rare) pairs beyond
        if not near.all():
            a, b, dx, dy, dist = a[near], b[near], dx[near], dy[near], dist[near]
        touch = (dist < diameter).astype(float)
        contacts = (np.bincount(a, weights=touch, minlength=n_tot)
                    + np.bincount(b, weights=touch, minlength=n_tot)).astype(int)
        contact_keys = _pair_keys(a[touch > 0], b[touch > 0], n)
        ok = dist < sr
        if not ok.all():
            a, b, dx, dy, dist = a[ok], b[ok], dx[ok], dy[ok], dist[ok]
        err = np.abs(dist - delta)
        good = (err < 0.1 * delta).astype(float)

        def both(weights=None):
            return np.bincount(a, weights=weights, minlength=n_tot) + np.bincount(b, weights=weights,
                                                                                  minlength=n_tot)

        count = both().astype(int)
        stats = (count, both(err), both(good).astype(int))
        w = _spring_weight(dist, delta, np.ones(dist.shape, dtype=bool))

        def opposite(weights):
            return np.bincount(a, weights=weights, minlength=n_tot) - np.bincount(b, weights=weights,
                                                                                  minlength=n_tot)

        e_vec = np.stack([opposite(w * dx), opposite(w * dy)], axis=-1)
    nearest = np.zeros((n_tot, k, 2))
    nearest_mask = np.zeros((n_tot, k), dtype=bool)
    # nearest other robot (true distance): the tree's k-nearest query, self removed
    kq = max(k, 1) + 1
    dd, ii = tree.query(tree_pts, k=min(kq, n_tot), distance_upper_bound=pad, workers=-1)
    dd = np.atleast_2d(dd.T).T if dd.ndim == 1 else dd
    ii = np.atleast_2d(ii.T).T if ii.ndim == 1 else ii
    own = np.arange(n_tot)[:, None]
    dd = np.where(ii == own, np.inf, dd)
    order = np.argsort(dd, axis=1, kind="stable")
    dd = np.take_along_axis(dd, order, axis=1)
    ii = np.take_along_axis(ii, order, axis=1)
    min_dist = np.where(dd[:, 0] < reach, dd[:, 0], np.inf)
    if k > 0 and not noisy:
        # exact distances from the unshifted coordinates; the K nearest within SR
        cols = min(k, dd.shape[1])
        ii_k = np.where(np.isfinite(dd[:, :cols]), ii[:, :cols], own)
        ndx = flat[ii_k, 0] - flat[:, None, 0]
        ndy = flat[ii_k, 1] - flat[:, None, 1]
        mask = np.isfinite(dd[:, :cols]) & (np.sqrt(ndx * ndx + ndy * ndy) < sr)
        nearest[:, :cols, 0] = np.where(mask, ndx, 0.0)
        nearest[:, :cols, 1] = np.where(mask, ndy, 0.0)
        nearest_mask[:, :cols] = mask
    elif k > 0:
        # with noise: the K nearest by measured distance among the measurements kept
        vi, vd = i[valid], m_dist[valid]
        vdx, vdy = m_dx[valid], m_dy[valid]
        order = np.lexsort((vd, vi))
        vi, vdx, vdy = vi[order], vdx[order], vdy[order]
        starts = np.searchsorted(vi, vi, side="left")
        rank = np.arange(vi.size) - starts
        take = rank < k
        nearest[vi[take], rank[take], 0] = vdx[take]
        nearest[vi[take], rank[take], 1] = vdy[take]
        nearest_mask[vi[take], rank[take]] = True
    shp = batch + (n,)
    return Sensed(
        e_vec.reshape(shp + (2,)),
        count.reshape(shp),
        nearest.reshape(shp + (k, 2)),
        nearest_mask.reshape(shp + (k,)),
        min_dist.reshape(shp),
        contacts.reshape(shp),
        *(a.reshape(shp) for a in stats),
        contact_keys,
    )


def sense(
    pos: np.ndarray,
    delta: float,
    sr: float,
    *,
    k: int = 0,
    diameter: float = 0.0,
    noise: SensorNoise | None = None,
    rng: np.random.Generator | Sequence[np.random.Generator] | None = None,
    method: str = "auto",
) -> Sensed:
    """Sense the neighbours of every robot.

    Args:
        pos: positions of point A, ``(..., N, 2)`` [m].
        delta: desired distance ``δ`` [m].
        sr: sensing range ``SR`` [m]; robots closer than ``SR`` are sensed.
        k: number of nearest neighbours to report (observations).
        diameter: robot diameter, for contacts and ``min_dist`` [m].
        noise: optional sensor noise and dropout.
        rng: generator for the noise, required when ``noise`` is active: one
            ``numpy.random.Generator``, or a sequence of one per world (batch shape
            ``(E,)``), so that world ``w`` draws only from ``rng[w]``.
        method: ``"dense"``, ``"pairs"`` or ``"auto"`` (dense up to ``DENSE_MAX_N`` robots).

    Returns:
        :class:`Sensed`, all in the world frame.
    """
    pos = np.asarray(pos, dtype=float)
    if pos.ndim < 2 or pos.shape[-1] != 2:
        raise ValueError(f"sense: pos must have shape (..., N, 2), got {pos.shape}")
    if not np.all(np.isfinite(pos)):
        raise ValueError("sense: positions contain NaN or infinity")
    if method == "auto":
        method = "dense" if pos.shape[-2] <= DENSE_MAX_N else "pairs"
    if method == "dense":
        active = noise is not None and noise.active
        shared_rng = active and isinstance(rng, np.random.Generator)
        if pos.ndim == 3 and pos.shape[0] > DENSE_CHUNK and not shared_rng:
            # many worlds: blocks of DENSE_CHUNK worlds keep the (E, N, N) temporaries in cache
            # (not with one shared generator and noise: the draws would come in another order)
            parts = []
            n = pos.shape[1]
            for lo in range(0, pos.shape[0], DENSE_CHUNK):
                g = rng[lo:lo + DENSE_CHUNK] if active else None
                part = _dense(pos[lo:lo + DENSE_CHUNK], delta, sr, k, diameter, noise, g)
                parts.append(dataclasses.replace(part, contact_keys=part.contact_keys + lo * n * n))
            return Sensed(*(np.concatenate([getattr(p, f.name) for p in parts])
                            for f in dataclasses.fields(Sensed)))
        return _dense(pos, delta, sr, k, diameter, noise, rng)
    if method == "pairs":
        return _pairs(pos, delta, sr, k, diameter, noise, rng)
    raise ValueError(f"sense: method = {method!r}; allowed 'auto', 'dense', 'pairs'")
