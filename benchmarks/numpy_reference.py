"""The floor for one large world: a plain numpy + ``cKDTree.query_pairs`` swarm.

It does the least a swarm step can do: find the pairs within the sensing range with
scipy's KD-tree, sum each robot's spring pulls ``(l − δ)/l · (x_j − x_i)`` over its pairs
with ``np.bincount``, and integrate kinematic unicycles with one Euler step (speed and
turn rate proportional to the pull). No wheel dynamics, no motors, no command shaping,
no observation. ``benchmarks/bench_step.py`` measures our kernel at N = 10,000 against it.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


class NumpyKDTreeSwarm:
    """``n`` unicycles in a disc of ``radius`` [m] pulled by virtual springs of rest length
    ``delta`` [m] to the neighbours within ``sr`` [m]."""

    def __init__(self, n: int, radius: float, sr: float = 1.8, delta: float = 1.5, seed: int = 0):
        rng = np.random.default_rng(seed)
        rho = radius * np.sqrt(rng.random(n))
        phi = 2 * np.pi * rng.random(n)
        self.pos = np.stack([rho * np.cos(phi), rho * np.sin(phi)], axis=-1)
        self.beta = rng.uniform(-np.pi, np.pi, n)
        self.n, self.sr, self.delta = n, sr, delta

    def step(self, dt: float = 0.01) -> None:
        pairs = cKDTree(self.pos).query_pairs(self.sr, output_type="ndarray")
        i, j = pairs[:, 0], pairs[:, 1]
        d = self.pos[j] - self.pos[i]
        dist = np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2)
        w = (dist - self.delta) / np.maximum(dist, 1e-12)
        ex = np.bincount(i, w * d[:, 0], self.n) - np.bincount(j, w * d[:, 0], self.n)
        ey = np.bincount(i, w * d[:, 1], self.n) - np.bincount(j, w * d[:, 1], self.n)
        psi = np.arctan2(ey, ex) - self.beta
        psi = np.arctan2(np.sin(psi), np.cos(psi))
        v = np.clip(2.4 * np.hypot(ex, ey) * np.cos(psi), -0.3, 0.3)
        self.pos[:, 0] += dt * v * np.cos(self.beta)
        self.pos[:, 1] += dt * v * np.sin(self.beta)
        self.beta += dt * 10.0 * psi
