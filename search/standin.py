"""A stand-in generator with the trained generator's interface, for tests and smoke runs.

It never depends on a trained model being good: a fixed set of anchors z_k in [-1, 1]^d is
paired with real dataset motions landing near each target bin; ``generate(z, target)``
returns the motion of the nearest anchor (a Voronoi lookup, piecewise constant in z), so
every output is a real, valid throw from the dataset that lands within ``bin_width`` of the
target. Deterministic.
"""

from __future__ import annotations

import numpy as np

from throwing.errors import UserError


class StandInGenerator:
    def __init__(self, theta_init, weights, landing_x, latent_dim=4, n_anchors=256, bin_width=0.02,
                 target_range=(0.8, 1.4), seed=0):
        self.latent_dim = int(latent_dim)
        self.target_range = tuple(target_range)
        self._th = np.asarray(theta_init, dtype=np.float64)
        self._w = np.asarray(weights, dtype=np.float64)
        self._x = np.asarray(landing_x, dtype=np.float64)
        self._n = int(n_anchors)
        self._bin = float(bin_width)
        self._anchors = np.random.default_rng(seed).uniform(-1, 1, (self._n, self.latent_dim))
        self._cache = {}

    def _pool(self, target):
        key = round(float(target), 6)
        if key not in self._cache:
            d = np.abs(self._x - target)
            idx = np.flatnonzero(d <= self._bin)
            if len(idx) == 0:
                idx = np.argsort(d)[:1]
            self._cache[key] = idx[np.arange(self._n) % len(idx)]
        return self._cache[key]

    def generate(self, z, target):
        z = np.asarray(z, dtype=np.float64)
        if z.ndim != 2 or z.shape[1] != self.latent_dim:
            raise UserError(f"z must have shape (N, {self.latent_dim}), got {z.shape}")
        t = np.broadcast_to(np.asarray(target, dtype=np.float64), (len(z),))
        th = np.empty((len(z), 3))
        w = np.empty((len(z),) + self._w.shape[1:])
        for tv in np.unique(t):
            rows = np.flatnonzero(t == tv)
            pool = self._pool(tv)
            k = ((z[rows, None, :] - self._anchors[None]) ** 2).sum(-1).argmin(1)
            th[rows], w[rows] = self._th[pool[k]], self._w[pool[k]]
        return th, w


def from_dataset(path, **kw) -> StandInGenerator:
    from training.dataset import load_dataset

    th, w, x, _ = load_dataset(path)
    return StandInGenerator(th, w, x, **kw)
