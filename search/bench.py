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
        engine.search(sit, 1.0, generator=gen, seed=999, method="cma")  # warm up (imports, first torch call)
        res = [engine.search(sit, 1.0, generator=gen, seed=s, method="cma")[0] for s in range(n)]
        solved = [r for r in res if r.solved]
        med = float(np.median([r.seconds_to_solve for r in solved])) if solved else float("inf")
        rows.append({"name": "latent search (compare)", "unit": "solves/s (1 / median s)",
                     "rate": 1.0 / med, "baseline": 1.0 / 295.0, "baseline_name": "paper, 295 s",
                     "goal": 1.0, "median_seconds": med, "solved": len(solved), "runs": n,
                     "median_updates": float(np.median([r.updates_to_solve for r in solved])) if solved else None})
    rows.append(bench_flow_sampling(quick))
    m = 3 if quick else 10
    res = [engine.search(sit, 1.0, space="action", seed=s, method="cma")[0] for s in range(m)]
    med = float(np.median([r.seconds for r in res]))
    rows.append({"name": "action search (compare)", "unit": "searches/s (1 / median s)",
                 "rate": 1.0 / med, "baseline": 1.0 / 796.0, "baseline_name": "paper, 796 s",
                 "goal": None, "median_seconds": med, "solved": sum(r.solved for r in res), "runs": m,
                 "budget_updates": engine.MAX_UPDATES})
    return rows


def bench_planner(quick=False, split="rooms-test"):
    """Wall seconds of a warm plan (one process, archive and generator loaded, one core) on the rooms
    of a split: the default planner beside the paper's latent CMA-ES on the same rooms and seeds.
    Rate = 1 / median seconds; goal: a median of 50 ms (issue 28)."""
    import time

    from throwing.cells import cell_situation, resolve_cells
    from training.generators import load_generator

    from . import archive as archive_mod

    try:
        cells = resolve_cells(split)
    except UserError as e:
        return [{"name": f"warm plan ({split})", "error": str(e)}]
    cells = cells[:3] if quick else cells[:: max(1, len(cells) // 40)]  # quick: a smoke run, not for quoting
    gen = load_generator(None)
    archive_mod.default()
    rows = []
    for method in ("plan", "cma"):
        secs = []
        engine.search(cells[0][1], cells[0][2], generator=gen, seed=999, method=method)  # warm up
        for cid, sit, target in cells:
            t0 = time.perf_counter()
            engine.search(cell_situation(sit), target, generator=gen, seed=0, method=method)
            secs.append(time.perf_counter() - t0)
        rows.append(secs)
    plan, cma = (np.asarray(r) for r in rows)
    med, base = float(np.median(plan)), float(np.median(cma))
    return [{"name": f"warm plan ({split}, {len(cells)} rooms)", "unit": "plans/s (1 / median s)", "rate": 1 / med,
             "baseline": 1 / base, "baseline_name": "the paper's latent CMA-ES, same rooms", "goal": 1 / 0.05,
             "median_seconds": med, "p95_seconds": float(np.percentile(plan, 95)),
             "baseline_median_seconds": base, "rooms": len(cells)}]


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
