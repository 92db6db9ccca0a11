"""The inputs callers hand a generator: seeded latents and targets, and the trained-range check."""

from __future__ import annotations

import numpy as np

from throwing.errors import UserError


def sample_inputs(n, latent_dim, target=None, target_range=None, seed=0):
    """z ~ U[-1, 1]^d (n, d) and targets (n,) (fixed, or U[target_range]) from one seeded stream."""
    rng = np.random.default_rng(seed)
    z = rng.uniform(-1.0, 1.0, (n, latent_dim))
    t = np.full(n, float(target)) if target is not None else rng.uniform(*target_range, n)
    return z, t


def check_targets(targets, gen, allow_extrapolation=False):
    """Targets must be finite and inside the generator's range (unless extrapolation is allowed)."""
    lo, hi = gen.target_range
    t = np.asarray(targets, dtype=np.float64)
    if not np.isfinite(t).all():
        raise UserError("targets must be finite")
    if not allow_extrapolation and ((t < lo - 1e-12).any() or (t > hi + 1e-12).any()):
        raise UserError(f"target outside the range the generator was trained on [{lo}, {hi}] m "
                        "(pass --allow-extrapolation to generate anyway)")
