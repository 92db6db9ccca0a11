"""Measure how the free choices of the task (shoulder height, weight range) change the
dataset recipe: valid rate, rate in the rarest bin, and the share of valid throws that
satisfy the paper's situations l1 / l2. The evidence behind the spec's defaults.

    python -m training.sweep [--n 1000000] [--seed 1] [--json]
"""

from __future__ import annotations

import argparse

import numpy as np

from throwing import analytic, fileio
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
    against the finest one: how much the release discretisation moves the landing."""
    spec = DEFAULT_SPEC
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


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=1_000_000, help="candidates per row")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--dt", action="store_true", help="only the sampling-interval study")
    ap.add_argument("--offset", action="store_true", help="only the bowl-normal comparison (+pi/2 vs -pi/2)")
    args = ap.parse_args(argv)
    if args.dt:
        rows = dt_study(args.n, args.seed)
        for r in rows:
            print(f"dt={r['dt'] * 1000:g} ms  |landing - landing(1 ms)| median {r['median_cm']:.2f} cm  p90 {r['p90_cm']:.2f} cm")
        return
    if args.offset:
        for off in (np.pi / 2, -np.pi / 2):
            r = measure(DEFAULT_SPEC.replace(bowl_normal_offset=float(off)), DEFAULT_SPEC.weight_range, args.n, args.seed)
            print(f"bowl_normal_offset={off:+.4f}  valid {r['valid_rate']:.2e}  last 5 cm {r['rate_last_5cm']:.2e}"
                  f"  l1 {r['share_l1']:.3f}  l2 {r['share_l2']:.3f}")
        return
    rows = []
    for h in HEIGHTS:
        for a in WEIGHTS:
            rows.append(measure(DEFAULT_SPEC.replace(shoulder_height=h), (-a, a), args.n, args.seed))
            r = rows[-1]
            if not args.json:
                print(f"h={h:.1f} m  w=[-{a}, {a})  valid {r['valid_rate']:.2e}  last 5 cm {r['rate_last_5cm']:.2e}"
                      f"  l1 {r['share_l1']:.3f}  l2 {r['share_l2']:.3f}", flush=True)
    if args.json:
        print(fileio.json_text(rows))


if __name__ == "__main__":
    main()
