"""The held-out landing error a run logs while it trains (TensorBoard ``heldout/``).

A fixed set of targets spread over the target range and fixed noise, so that the curve is
comparable from step to step; measured on the analytic backend.
"""

from __future__ import annotations

import numpy as np

#: Steps between two measurements of the held-out landing error (and always at the end).
HELDOUT_EVERY = 500
#: Throws of that measurement (fixed targets and noise, so the curve is comparable over steps).
HELDOUT_N = 512


class HeldOut:
    """The landing error of a fixed set of generated throws (targets spread over the target range,
    fixed noise): ``measure(motions)`` with ``motions(targets (n,)) -> (theta_init, weights)``
    returns {mean_error_pct, valid_pct} on the analytic backend (never released = landing at 0)."""

    def __init__(self, spec, n=HELDOUT_N):
        self.spec = spec
        lo, hi = spec.target_range
        self.targets = np.linspace(lo, hi, n)

    def measure(self, motions) -> dict:
        from throwing.analytic import simulate

        th, w = motions(self.targets)
        res = simulate(np.asarray(th, np.float64), np.asarray(w, np.float64), self.spec)
        x = np.where(np.asarray(res["released"]) & np.isfinite(res["landing_x"]), res["landing_x"], 0.0)
        return {"mean_error_pct": float(np.mean(np.abs(x - self.targets) / self.targets) * 100),
                "valid_pct": float(np.mean(res["valid"]) * 100)}

    def due(self, step, stop_at) -> bool:
        return step % HELDOUT_EVERY == 0 or step == stop_at
