"""Limited-range neighbour sensing and the distance-error vector of eqs. (1)-(3), compiled.

Robot ``i`` senses every robot ``j ≠ i`` whose centre lies closer than the sensing range
``SR``: its distance ``l_j`` and bearing ``γ_j``. From these it forms the distance-error
vector (our reading of eqs. (1)-(3), see ``docs/model.md``)

    e_δ⃗ = Σ_j (l_j − δ) (cos γ_j, sin γ_j),

the net pull of virtual springs of rest length ``δ``; the goal point ``R_z`` of Fig. 1 is
``A + e_δ⃗``. Two ways of finding the candidates ``j`` give the same neighbour sets:

* ``all_pairs``: every other robot of the world, in index order (small worlds);
* ``grid``: a cell grid of cell size ``≥ max(SR, diameter)`` rebuilt every period by a
  counting sort (memory ``O(N)``, never ``N × N``); robot ``i`` visits the 3 × 3 cells
  around its own.

Each robot's sums are formed by one thread in a fixed order, so results do not depend on
the number of threads.

Sensor noise (Gaussian on range and bearing) and dropout (each directed measurement lost
with a probability) are drawn from a counter-based generator: the value for "robot ``i``
measures robot ``j`` in period ``k``" is a hash (splitmix64) of a per-world key, ``k``,
``i``, ``j`` and the stream. The key is drawn from the environment's
``numpy.random.Generator`` at each reset, so all randomness comes from that generator,
and the draws do not depend on the visiting order or on threads.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ._jit import jit
from .dynamics import ROLE, ROLE_ABSENT

__all__ = [
    "Sensed", "sense", "ALL_PAIRS_MAX_N", "METHODS",
    "S_EX", "S_EY", "S_COUNT", "S_TRUE", "S_EDGE_ERR", "S_EDGE_OK", "S_MIN_DIST", "S_CONTACTS",
    "S_ONSETS", "SENSED_DIM", "uses_grid",
]

ALL_PAIRS_MAX_N = 64  # "auto" visits all pairs up to this many robots per world, else a grid
METHODS = ("auto", "all_pairs", "grid")  # as swarm_env.config.SENSING_METHODS

# columns of one robot's sensed row
S_EX, S_EY, S_COUNT, S_TRUE, S_EDGE_ERR, S_EDGE_OK, S_MIN_DIST, S_CONTACTS, S_ONSETS, S_OVERFLOW = range(10)
SENSED_DIM = 10
# sensing parameters, in this order, in the float vector ``sp``
SP_DELTA, SP_SR, SP_DIAM, SP_REACH, SP_RSTD, SP_BSTD, SP_DROP, SP_BAND, SP_CAND = range(9)
SP_DIM = 9


# ----------------------------------------------------------- counter-based random numbers
@jit
def _mix(z):
    """splitmix64's finaliser (a bijection of uint64 with good avalanche)."""
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


@jit
def uniform(key, step, i, j, stream):
    """A uniform draw in ``(0, 1]`` for (world key, period, robot i, robot j, stream)."""
    h = _mix(key ^ np.uint64(0x9E3779B97F4A7C15) * np.uint64(step + 1))
    h = _mix(h ^ np.uint64(i))
    h = _mix(h ^ (np.uint64(j) << np.uint64(20)) ^ np.uint64(stream))
    return (np.float64(h >> np.uint64(11)) + 1.0) * (1.0 / 9007199254740992.0)


@jit
def normal(key, step, i, j, stream):
    """A standard normal draw (Box-Muller on two uniform streams)."""
    u1 = uniform(key, step, i, j, 2 * stream)
    u2 = uniform(key, step, i, j, 2 * stream + 1)
    return math.sqrt(-2.0 * math.log(u1)) * math.cos(2.0 * math.pi * u2)


# ------------------------------------------------------------------ one robot's view
@jit
def build_grid(x, w, reach):
    """A cell grid over world ``w`` of positions ``x[w, :, 0:2]`` by counting sort.

    Returns ``(geom, start, items, cpos)``: ``geom = (x0, y0, h, nx, ny)``; the robots of
    cell ``c`` are ``items[start[c]:start[c+1]]`` in index order, and ``cpos`` holds their
    positions in the same order (so a robot's candidates are read from contiguous memory).
    The cell size is ``h ≥ reach``; it grows when the swarm is spread so wide that more
    than ``4 N`` cells would be needed. Memory is ``O(N)``.
    """
    n = x.shape[1]
    x0 = x1 = x[w, 0, 0]
    y0 = y1 = x[w, 0, 1]
    for i in range(1, n):  # (robot 0 is never absent: absent robots are the last ones)
        if x[w, i, ROLE] == ROLE_ABSENT:
            continue
        x0, x1 = min(x0, x[w, i, 0]), max(x1, x[w, i, 0])
        y0, y1 = min(y0, x[w, i, 1]), max(y1, x[w, i, 1])
    h = max(reach, 1e-9)
    cap = max(4 * n, 16)
    if not (math.isfinite(x1 - x0) and math.isfinite(y1 - y0)):  # guarded upstream; never index past
        h = np.inf
    while ((x1 - x0) / h + 1.0) * ((y1 - y0) / h + 1.0) > cap:  # in floats: no integer overflow
        h *= 1.5
    nx = min(int((x1 - x0) / h) + 1, cap) if math.isfinite(h) else 1
    ny = min(int((y1 - y0) / h) + 1, cap) if math.isfinite(h) else 1
    start = np.zeros(nx * ny + 1, dtype=np.int64)
    cell = np.empty(n, dtype=np.int64)
    for i in range(n):
        if x[w, i, ROLE] == ROLE_ABSENT:  # in no cell: never a candidate
            cell[i] = -1
            continue
        c = cell_of(x[w, i, 0], x[w, i, 1], x0, y0, h, nx, ny)
        cell[i] = c
        start[c + 1] += 1
    for c in range(nx * ny):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    items = np.empty(n, dtype=np.int64)
    cpos = np.empty((n, 2))
    for i in range(n):
        if cell[i] < 0:
            continue
        slot = fill[cell[i]]
        items[slot] = i
        cpos[slot, 0] = x[w, i, 0]
        cpos[slot, 1] = x[w, i, 1]
        fill[cell[i]] += 1
    geom = np.array([x0, y0, h, nx, ny])
    return geom, start, items, cpos


@jit
def cell_of(px, py, x0, y0, h, nx, ny):
    """The cell index of a position (clamped to the grid)."""
    gx = min(max(int((px - x0) / h), 0), nx - 1)
    gy = min(max(int((py - y0) / h), 0), ny - 1)
    return gy * nx + gx


#: The stand-in grid of the all-pairs path (one cell holding every robot).
@jit
def no_grid():
    return (np.array([0.0, 0.0, np.inf, 1.0, 1.0]), np.zeros(2, dtype=np.int64), np.zeros(1, dtype=np.int64),
            np.zeros((1, 2)))


@jit
def pair_distances(x, w, dist):
    """All centre distances of world ``w`` into ``dist`` ``(N, N)`` (the all-pairs path;
    the inner loop vectorises). The diagonal is 0."""
    n = x.shape[1]
    px = np.empty(n)
    py = np.empty(n)
    absent = False
    for j in range(n):
        px[j] = x[w, j, 0]
        py[j] = x[w, j, 1]
        absent |= x[w, j, ROLE] == ROLE_ABSENT
    for i in range(n):
        xi, yi = px[i], py[i]
        for j in range(n):
            dx = px[j] - xi
            dy = py[j] - yi
            dist[i, j] = math.sqrt(dx * dx + dy * dy)
    if absent:  # an absent robot is beyond every reach (the diagonal stays 0)
        for j in range(n):
            if x[w, j, ROLE] == ROLE_ABSENT:
                for i in range(n):
                    if i != j:
                        dist[i, j] = np.inf
                        dist[j, i] = np.inf


@jit(inline="always")
def sense_robot(w, i, x, x_prev, fresh, use_grid, geom, start, items, cpos, dist, sp, noisy, key, step,
                sensed, near, k, cand, nbr):
    """What robot ``i`` of world ``w`` senses (positions ``x[w, :, 0:2]``).

    Two passes. First the candidates within reach (``sp[SP_REACH]``, at least SR, the
    contact distance and the contact-candidate distance) are collected in
    the scratch ``cand`` (``(N, 4)``): with ``use_grid`` from the 3 × 3 cells around the
    robot's own, else from every other robot in index order with the distances of
    :func:`pair_distances` (the same arithmetic). Then each candidate is measured: the
    least distance, contacts and their onsets, the true edge statistics, and for those
    within ``SR`` the noisy measurement, the spring sum of eq. (1)-(3) and the K nearest.

    A contact onset is a pair ``i < j`` closer than one diameter now that was not at the
    previous sample, whose positions are ``x_prev`` (the same subtraction and square root,
    so the test repeats last period's bit for bit); with ``fresh`` (a reset) every
    contact is an onset.

    The robots of higher index closer than ``sp[SP_CAND]`` (0: none) are the contact
    candidates of the next period (:mod:`swarm_env.contact`): they go to ``nbr[w, i]``
    (count first, then in index order, at most ``CMAX``; the rest are counted in
    ``S_OVERFLOW``).

    Writes robot ``i``'s sensed row ``sensed[i]`` (columns ``S_*``; ``sensed`` and ``near``
    are one world's work space) and its K nearest measured neighbours ``near[i]``
    (``(K, 4)``: measured distance, dx, dy in the world frame, index; nearest first, ties by
    index), and returns the number of filled nearest slots.
    """
    if x[w, i, ROLE] == ROLE_ABSENT:  # senses nothing, is sensed by none
        for col in range(SENSED_DIM):
            sensed[i, col] = 0.0
        sensed[i, S_MIN_DIST] = np.inf
        nbr[w, i, 0] = 0
        return 0
    n = x.shape[1]
    delta, sr, diam, reach = sp[SP_DELTA], sp[SP_SR], sp[SP_DIAM], sp[SP_REACH]
    band = sp[SP_BAND] * delta
    drop, rstd, bstd = sp[SP_DROP], sp[SP_RSTD], sp[SP_BSTD]
    xi, yi = x[w, i, 0], x[w, i, 1]
    # pass 1: candidates within reach -> cand[:m] = (distance, dx, dy, j)
    m = 0
    if use_grid:
        far2 = reach * reach * (1.0 + 1e-9)  # a margin keeps the rejection exact
        x0, y0, h = geom[0], geom[1], geom[2]
        nx, ny = int(geom[3]), int(geom[4])
        home = cell_of(xi, yi, x0, y0, h, nx, ny)
        cx, cy = home % nx, home // nx
        for gy in range(max(cy - 1, 0), min(cy + 2, ny)):
            for gx in range(max(cx - 1, 0), min(cx + 2, nx)):
                c = gy * nx + gx
                for slot in range(start[c], start[c + 1]):
                    dx = cpos[slot, 0] - xi
                    dy = cpos[slot, 1] - yi
                    d2 = dx * dx + dy * dy
                    if d2 > far2 or items[slot] == i:
                        continue
                    d = math.sqrt(d2)
                    if d < reach:
                        cand[m, 0], cand[m, 1], cand[m, 2], cand[m, 3] = d, dx, dy, items[slot]
                        m += 1
    else:
        for j in range(n):
            d = dist[i, j]
            if d < reach and j != i:
                cand[m, 0], cand[m, 3] = d, j
                m += 1
        for c in range(m):
            j = int(cand[c, 3])
            cand[c, 1] = x[w, j, 0] - xi
            cand[c, 2] = x[w, j, 1] - yi
    # pass 2: measure each candidate; the kept measurements go back into cand[:kept]
    pxi, pyi = x_prev[w, i, 0], x_prev[w, i, 1]
    ex = ey = edge_err = 0.0
    count = true = edge_ok = contacts = onsets = 0
    d_min = np.inf
    kept = 0
    near_d = sp[SP_CAND]
    slots = nbr.shape[2] - 1
    n_nbr = overflow = 0
    for c in range(m):
        d, dx, dy = cand[c, 0], cand[c, 1], cand[c, 2]
        j = int(cand[c, 3])
        if d < d_min:
            d_min = d
        if d < near_d and j > i:
            if n_nbr < slots:
                nbr[w, i, 1 + n_nbr] = j
                n_nbr += 1
            else:
                overflow += 1
        if d < diam:
            contacts += 1
            if j > i:
                if fresh:
                    onsets += 1
                else:
                    qx = x_prev[w, j, 0] - pxi
                    qy = x_prev[w, j, 1] - pyi
                    if not math.sqrt(qx * qx + qy * qy) < diam:
                        onsets += 1
        if d >= sr:
            continue
        true += 1
        err = abs(d - delta)
        edge_err += err
        if err < band:
            edge_ok += 1
        md, mx, my = d, dx, dy
        if noisy:
            if drop > 0.0 and uniform(key, step, i, j, 0) < drop:
                continue
            if rstd > 0.0 or bstd > 0.0:
                ux = dx / d if d > 0.0 else 0.0
                uy = dy / d if d > 0.0 else 0.0
                if rstd > 0.0:
                    md = max(d + rstd * normal(key, step, i, j, 1), 0.0)
                if bstd > 0.0:
                    ang = bstd * normal(key, step, i, j, 2)
                    ca, sa = math.cos(ang), math.sin(ang)
                    ux, uy = ca * ux - sa * uy, sa * ux + ca * uy
                mx, my = ux * md, uy * md
        count += 1
        if md > 0.0:
            wgt = (md - delta) / md  # e_j (cos γ_j, sin γ_j) = wgt · (dx, dy)
            ex += wgt * mx
            ey += wgt * my
        cand[kept, 0], cand[kept, 1], cand[kept, 2], cand[kept, 3] = md, mx, my, j
        kept += 1
    # the K nearest of the kept measurements, by selection (nearest first, ties by index)
    n_near = min(k, kept)
    for q in range(n_near):
        best = q
        for c in range(q + 1, kept):
            if cand[c, 0] < cand[best, 0] or (cand[c, 0] == cand[best, 0] and cand[c, 3] < cand[best, 3]):
                best = c
        for col in range(4):
            near[i, q, col] = cand[best, col]
            cand[best, col] = cand[q, col]
    sensed[i, S_EX] = ex
    sensed[i, S_EY] = ey
    sensed[i, S_COUNT] = count
    sensed[i, S_TRUE] = true
    sensed[i, S_EDGE_ERR] = edge_err
    sensed[i, S_EDGE_OK] = edge_ok
    sensed[i, S_MIN_DIST] = d_min
    sensed[i, S_CONTACTS] = contacts
    sensed[i, S_ONSETS] = onsets
    sensed[i, S_OVERFLOW] = overflow
    for a in range(2, n_nbr + 1):  # in index order, whichever way they were found
        v = nbr[w, i, a]
        b = a - 1
        while b >= 1 and nbr[w, i, b] > v:
            nbr[w, i, b + 1] = nbr[w, i, b]
            b -= 1
        nbr[w, i, b + 1] = v
    nbr[w, i, 0] = n_nbr
    return n_near


@jit
def _sense_worlds(x, x_prev, fresh, sp, noisy, keys, step, k, use_grid, sensed, near, n_near):
    dist = np.empty((1, 1)) if use_grid else np.empty((x.shape[1], x.shape[1]))
    cand = np.empty((x.shape[1], 4))
    nbr = np.zeros((x.shape[0], x.shape[1], 1), dtype=np.int64)
    for w in range(x.shape[0]):
        if use_grid:
            geom, start, items, cpos = build_grid(x, w, sp[SP_REACH])
        else:
            geom, start, items, cpos = no_grid()
            pair_distances(x, w, dist)
        for i in range(x.shape[1]):
            n_near[w, i] = sense_robot(w, i, x, x_prev, fresh, use_grid, geom, start, items, cpos, dist, sp,
                                       noisy, keys[w], step, sensed[w], near[w], k, cand, nbr)


def uses_grid(method: str, n: int) -> bool:
    """Whether ``method`` (``"auto"``, ``"all_pairs"``, ``"grid"``) visits a grid for ``n`` robots."""
    return method == "grid" or (method == "auto" and n > ALL_PAIRS_MAX_N)


def sensing_params(delta: float, sr: float, contact: float, noise: Any, edge_band: float,
                   candidates: float = 0.0) -> np.ndarray:
    """The float vector ``sp`` the compiled sensing reads.

    ``contact`` is the centre distance below which two robots are in contact,
    ``candidates`` the one below which they are contact candidates of the next period
    (0: none), ``noise`` a :class:`~swarm_env.config.SensorNoise` or ``None``.
    """
    rn, bn, dr = (0.0, 0.0, 0.0) if noise is None else (noise.range_noise, noise.bearing_noise, noise.dropout)
    reach = max(sr, contact, candidates)
    return np.array([delta, sr, contact, reach, rn, bn, dr, edge_band, candidates], dtype=np.float64)


@dataclass(frozen=True)
class Sensed:
    """What each robot senses, in the world frame (from :func:`sense`).

    Attributes:
        e_vec: distance-error vector ``e_δ⃗`` ``(..., N, 2)`` [m].
        count: number of sensed neighbours (after dropout) ``(..., N)``.
        nearest: relative positions of the ``K`` nearest sensed neighbours, nearest first,
            zero where missing, ``(..., N, K, 2)`` [m].
        nearest_mask: which of those ``K`` slots hold a neighbour ``(..., N, K)``.
        min_dist: true distance to the nearest other robot if closer than
            ``max(SR, diameter)``, else ``inf`` ``(..., N)`` [m].
        contacts: number of robots closer than ``diameter`` ``(..., N)``.
        true_count: robots truly within ``SR`` (before dropout) ``(..., N)``.
        edge_err_sum: ``Σ_j |l_j − δ|`` over the robots truly within ``SR`` ``(..., N)`` [m].
        edge_ok: how many of those have ``|l_j − δ| < EDGE_BAND · δ`` ``(..., N)``.
        onsets: contacts with a higher-index robot that begin here ``(..., N)`` (all of them
            without ``prev_pos``).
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
    onsets: np.ndarray


def sense(
    pos: np.ndarray,
    delta: float,
    sr: float,
    *,
    k: int = 0,
    diameter: float = 0.0,
    noise: Any = None,
    keys: np.ndarray | int | None = None,
    step: int = 0,
    method: str = "auto",
    edge_band: float | None = None,
    prev_pos: np.ndarray | None = None,
) -> Sensed:
    """Sense the neighbours of every robot (the kernel's sensing, for Python callers).

    Args:
        pos: positions of point A, ``(..., N, 2)`` [m].
        delta: desired distance ``δ`` [m].
        sr: sensing range ``SR`` [m]; robots closer than ``SR`` are sensed.
        k: number of nearest neighbours to report (observations).
        diameter: robot diameter, for contacts and ``min_dist`` [m].
        noise: optional :class:`~swarm_env.config.SensorNoise`.
        keys: noise key per world (``uint64``; one value for all), required with noise.
        step: the period counter that the noise draws depend on.
        method: ``"all_pairs"``, ``"grid"`` or ``"auto"`` (all pairs up to ``ALL_PAIRS_MAX_N``).
        edge_band: relative band of a good edge; default :data:`swarm_env.metrics.EDGE_BAND`.
        prev_pos: positions at the previous sample, for contact onsets (none: every contact
            is an onset).
    """
    from .metrics import EDGE_BAND

    pos = np.asarray(pos, dtype=float)
    if pos.ndim < 2 or pos.shape[-1] != 2:
        raise ValueError(f"sense: pos must have shape (..., N, 2), got {pos.shape}")
    if not np.all(np.isfinite(pos)):
        raise ValueError("sense: positions contain NaN or infinity")
    if method not in METHODS:
        raise ValueError(f"sense: method = {method!r}; allowed {METHODS}")
    noisy = noise is not None and noise.active
    if noisy and keys is None:
        raise ValueError("sense: noise is active but no keys were given")
    batch, n = pos.shape[:-2], pos.shape[-2]
    flat = pos.reshape(-1, n, 2)
    E = flat.shape[0]
    key_arr = np.broadcast_to(np.asarray(0 if keys is None else keys, dtype=np.uint64), (E,))
    use_grid = uses_grid(method, n)
    sp = sensing_params(delta, sr, diameter, noise, EDGE_BAND if edge_band is None else edge_band)
    rows = np.empty((E, n, SENSED_DIM))
    near = np.zeros((E, n, max(k, 1), 4))
    n_near = np.zeros((E, n), dtype=np.int64)
    # rows as the kernel's state holds them: x, y, then ROLE (every robot present)
    rows_of = np.zeros((E, n, ROLE + 1))
    rows_of[..., 0:2] = flat
    flat = rows_of
    if prev_pos is None:
        prev = flat
    else:
        prev = np.zeros_like(flat)
        prev[..., 0:2] = np.asarray(prev_pos, float).reshape(E, n, 2)
    _sense_worlds(flat, prev, prev_pos is None, sp, noisy, np.ascontiguousarray(key_arr), int(step), int(k),
                  use_grid, rows, near, n_near)
    mask = np.arange(k)[None, None, :] < n_near[..., None]
    nearest = np.where(mask[..., None], near[..., :k, 1:3], 0.0)
    shp = batch + (n,)
    return Sensed(
        e_vec=rows[..., [S_EX, S_EY]].reshape(shp + (2,)),
        count=rows[..., S_COUNT].astype(np.int64).reshape(shp),
        nearest=nearest.reshape(shp + (k, 2)),
        nearest_mask=mask.reshape(shp + (k,)),
        min_dist=rows[..., S_MIN_DIST].reshape(shp),
        contacts=rows[..., S_CONTACTS].astype(np.int64).reshape(shp),
        true_count=rows[..., S_TRUE].astype(np.int64).reshape(shp),
        edge_err_sum=rows[..., S_EDGE_ERR].reshape(shp),
        edge_ok=rows[..., S_EDGE_OK].astype(np.int64).reshape(shp),
        onsets=rows[..., S_ONSETS].astype(np.int64).reshape(shp),
    )
