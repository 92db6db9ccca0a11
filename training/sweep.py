"""Measure how the free choices of the task (shoulder height, weight range) change the
dataset recipe: valid rate, rate in the rarest bin, and the share of valid throws that
satisfy the paper's situations l1 / l2. The evidence behind the spec's defaults.

    throwing sweep [--n 1000000] [--seed 1] [--json] [--dt] [--offset]
"""

from __future__ import annotations

import numpy as np

from throwing import analytic
from throwing.spec import DEFAULT_SPEC

from .dataset import sample_candidates, situation_shares

HEIGHTS = (0.8, 0.9, 1.0)
WEIGHTS = (0.5, 0.6, 0.7, 1.0, 2.0)


def measure(spec, weight_range, n, seed):
    th, w = sample_candidates(np.random.default_rng(seed), n, weight_range, spec)
    valid, x = analytic.screen(th, w, spec)
    xv = x[valid]
    far = float((xv >= spec.target_range[1] - 0.05).sum() / n)
    shares = situation_shares(th[valid], w[valid], spec) if valid.any() else {"l1": 0.0, "l2": 0.0}
    return {"shoulder_height": spec.shoulder_height, "weight_range": list(weight_range),
            "valid_rate": float(valid.mean()), "rate_last_5cm": far, **{f"share_{k}": v for k, v in shares.items()}}


def dt_study(n, seed, dts=(0.01, 0.005, 0.002, 0.001)):
    """Landing of the same valid throws (valid at the default dt) at other sampling intervals,
    against the finest one: how much the release discretisation moves the landing. (The analytic
    backend alone: each spec gets MuJoCo's step of the finest dt, which every dt is a multiple of.)"""
    spec = DEFAULT_SPEC.replace(mj_timestep=min(dts))
    th, w = sample_candidates(np.random.default_rng(seed), n, spec.weight_range, spec)
    valid, _ = analytic.screen(th, w, spec)
    th, w = th[valid], w[valid]
    ref = analytic.simulate(th, w, spec.replace(dt=min(dts)))["landing_x"]
    rows = []
    for dt in dts:
        x = analytic.simulate(th, w, spec.replace(dt=dt))["landing_x"]
        d = np.abs(x - ref)
        rows.append({"dt": dt, "median_cm": float(np.nanmedian(d) * 100), "p90_cm": float(np.nanpercentile(d, 90) * 100)})
    return rows


def offset_study(n, seed):
    """The default spec's rates with the bowl normal at +pi/2 and at -pi/2 (rows of :func:`measure`
    with ``bowl_normal_offset``)."""
    rows = []
    for off in (np.pi / 2, -np.pi / 2):
        r = measure(DEFAULT_SPEC.replace(bowl_normal_offset=float(off)), DEFAULT_SPEC.weight_range, n, seed)
        rows.append({"bowl_normal_offset": float(off), **r})
    return rows


def grid(n, seed, each=None):
    """:func:`measure` for every shoulder height of :data:`HEIGHTS` and weight range (-a, a) of
    :data:`WEIGHTS`; ``each(row)`` is called as each row is measured (a row takes seconds)."""
    rows = []
    for h in HEIGHTS:
        for a in WEIGHTS:
            rows.append(measure(DEFAULT_SPEC.replace(shoulder_height=h), (-a, a), n, seed))
            if each is not None:
                each(rows[-1])
    return rows
