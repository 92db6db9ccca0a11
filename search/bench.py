"""`throwing bench` rows of the search stage (registered in app.bench.EXTRA).

Time-like metrics are reported as rates: rate = 1 / (median seconds to solve), in
"searches/s"; the baseline is the paper's time (1 / 295 s latent, 1 / 796 s action space),
the goal 1 / (1 s) for the latent search. ``median_seconds`` is stored beside each rate.
"""

from __future__ import annotations

import numpy as np

from throwing.errors import UserError

from throwing import situation as situations

from . import engine


def bench_search(quick=False, checkpoint=None):
    n = 5 if quick else 20
    sit = situations.load("compare")
    rows = []
    try:
        from training.generators import load_generator

        gen = load_generator(checkpoint)
    except (UserError, ImportError) as e:
        rows.append({"name": "latent search (compare)", "error": str(e)})
        gen = None
    if gen is not None:
        engine.search(sit, 1.0, generator=gen, seed=999)  # warm up (imports, first torch call)
        res = [engine.search(sit, 1.0, generator=gen, seed=s)[0] for s in range(n)]
        solved = [r for r in res if r.solved]
        med = float(np.median([r.seconds_to_solve for r in solved])) if solved else float("inf")
        rows.append({"name": "latent search (compare)", "unit": "solves/s (1 / median s)",
                     "rate": 1.0 / med, "baseline": 1.0 / 295.0, "baseline_name": "paper, 295 s",
                     "goal": 1.0, "median_seconds": med, "solved": len(solved), "runs": n,
                     "median_updates": float(np.median([r.updates_to_solve for r in solved])) if solved else None})
    rows.append(bench_flow_sampling(quick))
    m = 3 if quick else 10
    res = [engine.search(sit, 1.0, space="action", seed=s)[0] for s in range(m)]
    med = float(np.median([r.seconds for r in res]))
    rows.append({"name": "action search (compare)", "unit": "searches/s (1 / median s)",
                 "rate": 1.0 / med, "baseline": 1.0 / 796.0, "baseline_name": "paper, 796 s",
                 "goal": None, "median_seconds": med, "solved": sum(r.solved for r in res), "runs": m,
                 "budget_updates": engine.MAX_UPDATES})
    return rows


def bench_flow_sampling(quick=False, name="flow"):
    """Motions/s of the shipped flow's generation for one search population (64), the fast inverse
    (training/flow_sampler.py) against zuko's inverse of the same flow, same inputs, this run."""
    import time

    try:
        from training.generators import load_generator

        gen = load_generator(name)
    except (UserError, ImportError) as e:
        return {"name": "flow sampling (64 per call)", "error": str(e)}
    rng = np.random.default_rng(0)
    z, t = rng.uniform(-1, 1, (engine.POPSIZE, gen.latent_dim)), np.full(engine.POPSIZE, 1.1)

    def rate(fast_inverse, seconds=0.5 if quick else 2.0):
        gen.fast_inverse = fast_inverse
        gen.motion_vectors(z, t)
        reps, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            gen.motion_vectors(z, t)
            reps += 1
        return engine.POPSIZE * reps / (time.perf_counter() - t0)

    fast = gen.fast_inverse
    slow_rate = rate(None)
    fast_rate = rate(fast)
    return {"name": "flow sampling (64 per call)", "unit": "motions/s", "rate": fast_rate, "baseline": slow_rate,
            "baseline_name": "zuko's inverse", "goal": None}
