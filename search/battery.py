"""`throwing search-battery`: the latent search, as a user runs it, on every cell of the battery.

For each (situation, target) cell of :func:`throwing.cells.battery_cells` and each seed it
runs exactly what ``throwing search --situation FILE --target D --seed S`` runs with no other
flag (the default generator, the default refinement, budget and popsize), and reports per cell
the solved share, the median and p90 wall seconds and evaluations to a solution, and the median
landing error of the solutions. ``--checkpoint`` / ``--refine-steps`` compare other generators
under the same loop.
"""

from __future__ import annotations

import time

import numpy as np

from throwing import geometry
from throwing.contract import FieldError

from throwing import cells as situations

from . import engine


def run(checkpoint=None, refine_steps=None, seeds=20, cells=None, progress=True, temperature=None,
        situations_dir=None, targets=None, method="plan") -> dict:
    """Search every battery cell (or those named in `cells`) for `seeds` seeds; `situations_dir` (a
    folder of situation TOML files) and `targets` replace the battery's cells as in ``throwing suite``
    (:func:`throwing.cells.resolve_cells`).

    Returns {"generator", "refine_steps", "seeds", "cells": [{cell, situation, target, solved,
    runs, seconds_median, seconds_p90, evaluations_median, landing_error_median_cm}], "all_solved"}.
    """
    from throwing.progress import bar as progress_bar

    from training.generators import load_generator

    if seeds < 1:
        raise FieldError("seeds", f"must be at least 1, got {seeds}")
    refine = engine.DEFAULT_REFINE_STEPS if refine_steps is None else int(refine_steps)
    todo = situations.resolve_cells(situations_dir, targets, cells)  # bad names -> exit 2 before any work
    gen = load_generator(checkpoint, refine_steps=refine, temperature=temperature)
    import cma  # noqa: F401  (imported once here: its first import, scipy.stats included, takes seconds)
    rows = []
    bar = progress_bar(total=len(todo) * seeds, desc=f"search-battery {gen.name}", unit="search",
                       quiet=not progress)
    for cid, sit, target in todo:
        secs, evals, errs, solved, on_target = [], [], [], 0, 0
        # The search trusts the generator for the landing where a situation has no landing term;
        # on_target counts the solutions that also land within the cell's window (as the suite asks).
        # A basket cell has no tolerance: its window is the basket's inside.
        csit = situations.cell_situation(sit)
        window = csit.landing_tolerance
        lo, hi = ((target - window, target + window) if window is not None
                  else geometry.basket_inside(csit.basket))
        for seed in range(seeds):
            t0 = time.perf_counter()
            res, _ = engine.search(sit, target, generator=gen, seed=seed, method=method)
            wall = time.perf_counter() - t0
            if res.solved:
                solved += 1
                secs.append(wall)
                evals.append(res.evaluations)
                errs.append(abs(res.landing_x - target) * 100)
                on_target += int(lo - 1e-12 <= res.landing_x <= hi + 1e-12)
            bar.update(1)
        q = lambda a, p: float(np.percentile(a, p)) if a else None
        rows.append({"cell": cid, "situation": sit.name, "target": target, "solved": solved,
                     "on_target": on_target, "window_m": window, "runs": seeds, "seconds_median": q(secs, 50), "seconds_p90": q(secs, 90),
                     "evaluations_median": q(evals, 50), "landing_error_median_cm": q(errs, 50)})
    bar.close()
    return {"generator": gen.name, "family": gen.family, "refine_steps": refine, "seeds": seeds, "cells": rows,
            "all_solved": all(r["solved"] == r["runs"] for r in rows),
            "definition": "throwing search --situation FILE --target D --seed S with no other flag "
                          "(seconds: wall time of the whole search, generator loaded and cma imported once)"}


def format_table(result) -> str:
    lines = [f"{result['generator']} ({result['family']}), refine steps {result['refine_steps']}, "
             f"{result['seeds']} seeds per cell",
             f"{'cell':<20} {'solved':>7} {'median s':>9} {'p90 s':>7} {'evals':>6} {'landing err':>11} "
             f"{'on target':>9}"]
    f = lambda v, fmt: format("-", ">" + fmt.split(".")[0]) if v is None else format(v, fmt)
    for r in result["cells"]:
        lines.append(f"{r['cell']:<20} {r['solved']:>3}/{r['runs']:<3} {f(r['seconds_median'], '9.3f')} "
                     f"{f(r['seconds_p90'], '7.3f')} {f(r['evaluations_median'], '6.0f')} "
                     f"{f(r['landing_error_median_cm'], '8.2f') + ' cm' if r['solved'] else '-':>11} "
                     f"{str(r['on_target']) + '/' + str(r['solved']) if 'on_target' in r else '-':>9}")
    return "\n".join(lines)
