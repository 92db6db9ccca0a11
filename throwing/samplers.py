"""Samplers of motions: valid throws by the analytic rule, the motions that the MuJoCo backend's
tests, benchmarks and comparisons run (:func:`sample_valid`)."""

from __future__ import annotations

import numpy as np

from . import analytic
from .spec import DEFAULT_SPEC, TaskSpec

__all__ = ["sample_valid"]

#: About one uniform candidate in this many is a valid throw (analytic rule, default spec).
CANDIDATES_PER_VALID = 70
#: Candidates drawn per round, as a multiple of what `n` valid ones need on average: one round is
#: almost always enough.
HEADROOM = 4
#: The fewest candidates per round (small `n`: one vectorised round is cheap).
MIN_CANDIDATES = 10000


def sample_valid(n: int, seed: int = 0, spec: TaskSpec = DEFAULT_SPEC):
    """`n` valid motions (analytic rule) from uniform candidates (:func:`throwing.analytic.sample_candidates`,
    ``numpy.random.default_rng(seed)``): theta_init (n, 3), weights (n, 3, J)."""
    rng = np.random.default_rng(seed)
    ths, ws, have = [], [], 0
    while have < n:
        c = max(HEADROOM * n * CANDIDATES_PER_VALID, MIN_CANDIDATES)
        th, w = analytic.sample_candidates(rng, c, spec.weight_range, spec)
        v = analytic.simulate(th, w, spec)["valid"]
        ths.append(th[v])
        ws.append(w[v])
        have += int(v.sum())
    return np.concatenate(ths)[:n], np.concatenate(ws)[:n]
