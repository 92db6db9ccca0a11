"""The suite's baselines without CMA-ES: latent random sampling and dataset lookup.

Both return the engine's :class:`search.engine.SearchResult` and count evaluations as the
engine does: every motion sent through the search backend costs 1, each landing-refinement step
:data:`training.generators.REFINE_STEP_EVALUATIONS` more per motion. Candidates are evaluated in
populations of ``popsize``; a population that would overrun the budget is not evaluated, and the
first population holding a solved candidate ends the run (the solved one landing closest to the
target is returned, as in the engine).

- :func:`random_sampling`: z ~ U[-1, 1]^d from the seed's stream, G(z, target), until solved.
- :func:`dataset_lookup`: the stored throws ranked by :func:`rank_dataset` (satisfying the
  situation's kinematic and clutter terms first, then nearest the target), each refined ``refine_steps``
  times towards the target and evaluated, best first. Ranking the stored throws costs no
  simulation (their landing is stored; the kinematic terms come from the planned joint
  trajectory), so only the candidates sent through the backend count. Deterministic: every seed
  runs the same lookup.
"""

from __future__ import annotations

import time

import numpy as np

from throwing import fileio
from throwing.errors import UserError
from throwing.spec import DEFAULT_SPEC, TaskSpec

from throwing import objective
from .engine import Evaluator, SearchResult

#: Stored throws whose kinematic terms are computed per chunk (memory of (chunk, 3, K) arrays).
RANK_CHUNK = 4096
#: Only stored throws landing within this distance of the target [m] are screened first; the
#: rest only where none of those satisfies the situation's kinematic terms.
RANK_WINDOW = 0.1


def kinematic_objective(theta_init, weights, situation, spec: TaskSpec = DEFAULT_SPEC):
    """Sum of the situation's penalty terms of N stored throws, (N,), in chunks: the kinematic terms,
    and for a situation with clutter also the clutter terms (they need each throw's release state,
    a property of the stored throw like its landing: the analytic backend recomputes it here, and the
    suite does not count it, as it does not count making the dataset)."""
    out = np.empty(len(theta_init))
    for i in range(0, len(theta_init), RANK_CHUNK):
        th, w = theta_init[i:i + RANK_CHUNK], weights[i:i + RANK_CHUNK]
        if situation.has_clutter:
            out[i:i + RANK_CHUNK] = objective.evaluate(th, w, situation.without_landing(), spec)[0]
        else:
            out[i:i + RANK_CHUNK] = sum(objective.kinematic_terms(th, w, situation, spec).values())
    return np.where(np.isnan(out), np.inf, out)


def rank_dataset(theta_init, weights, landing_x, situation, target, spec: TaskSpec = DEFAULT_SPEC):
    """Indices of stored throws, best first: objective 0 (the situation's terms without the landing
    window: kinematic, and clutter where it has any) before the rest, then by |landing - target|;
    among throws violating the situation, smaller penalty first.
    Returns (order (M,), that objective of those (M,))."""
    d = np.abs(landing_x - target)
    near = np.flatnonzero(d <= RANK_WINDOW)
    kin = kinematic_objective(theta_init[near], weights[near], situation, spec)
    if not (kin <= 0).any():  # nothing near satisfies it: screen every stored throw
        near = np.arange(len(landing_x))
        kin = kinematic_objective(theta_init, weights, situation, spec)
    order = np.lexsort((d[near], kin))  # primary key: kinematic objective, then distance
    return near[order], kin[order]


def _result(best, t0, updates, evaluations, solved_at, stop_reason):
    return SearchResult(
        solved=solved_at is not None, objective=best["f"], terms=best["terms"], theta_init=best["th"],
        weights=best["w"], extra=best["extra"], landing_x=best["landing"], valid=best["valid"], updates=updates,
        evaluations=evaluations, seconds=time.perf_counter() - t0,
        seconds_to_solve=None if solved_at is None else solved_at[1],
        updates_to_solve=None if solved_at is None else solved_at[0], restarts=0, stop_reason=stop_reason,
        history={}, landing_x_first_solved=best.get("first"))


def _populations(batches, evaluator: Evaluator, cost, budget, require_valid=True):
    """Evaluate candidate populations from the iterator `batches` ((theta_init, weights, extra)
    per population) until one is solved or the budget is spent; returns a SearchResult."""
    t0 = time.perf_counter()
    best = {"fit": np.inf}
    updates = evaluations = 0
    solved_at, stop_reason = None, "budget"
    for th, w, extra in batches:
        if evaluations + cost * len(th) > budget:
            break
        f, terms, landing, valid, vterm = evaluator(th, w)
        fit = f + np.where(np.isfinite(f), vterm, 0.0) if require_valid else f
        fit = np.where(np.isnan(fit), np.inf, fit)
        updates += 1
        evaluations += cost * len(th)
        ok = (f <= 0) & (valid if require_valid else True)
        if ok.any():
            idx = np.flatnonzero(ok)
            i = int(idx[np.argmin(np.abs(np.where(np.isfinite(landing[idx]), landing[idx], np.inf)
                                          - evaluator.target))])
            first = float(landing[idx[0]])
        else:
            i, first = int(np.argmin(fit)), None
        if ok.any() or fit[i] < best["fit"] or "th" not in best:
            best.update(fit=float(fit[i]), f=float(f[i]), terms={k: float(v[i]) for k, v in terms.items()},
                        th=th[i:i + 1].copy(), w=w[i:i + 1].copy(), extra={k: v[i].copy() for k, v in extra.items()},
                        landing=float(landing[i]), valid=bool(valid[i]))
        if ok.any():
            best["first"] = first
            solved_at, stop_reason = (updates, time.perf_counter() - t0), "solved"
            break
    else:
        stop_reason = "candidates exhausted"
    if "th" not in best:
        raise UserError(f"the budget of {budget} evaluations is less than one population")
    return _result(best, t0, updates, evaluations, solved_at, stop_reason)


def random_sampling(generator, evaluator: Evaluator, seed=0, budget=6400, popsize=64):
    """Latent random sampling: z ~ U[-1, 1]^d, popsize per population, until solved or out of budget."""
    from training.generators import REFINE_STEP_EVALUATIONS

    from .engine import torch_threads

    cost = 1 + REFINE_STEP_EVALUATIONS * int(getattr(generator, "refine_steps", 0) or 0)
    rng = np.random.default_rng(int(seed))
    d = int(generator.latent_dim)

    def batches():
        while True:
            z = rng.uniform(-1.0, 1.0, (popsize, d))
            with torch_threads(1):
                th, w = generator.generate(z, np.full(popsize, evaluator.target))
            yield np.asarray(th, np.float64), np.asarray(w, np.float64), {"z": z}

    return _populations(batches(), evaluator, cost, budget)


def dataset_lookup(theta_init, weights, order, evaluator: Evaluator, refine_steps=0, budget=6400, popsize=64,
                   spec: TaskSpec = DEFAULT_SPEC):
    """Stored throws in the order `order` (:func:`rank_dataset`), refined `refine_steps` times
    towards the target, evaluated popsize at a time until one is solved or the budget is spent."""
    from training.generators import REFINE_STEP_EVALUATIONS, refine

    cost = 1 + REFINE_STEP_EVALUATIONS * int(refine_steps)

    def batches():
        for i in range(0, len(order), popsize):
            idx = order[i:i + popsize]
            x = fileio.flatten(theta_init[idx], weights[idx])
            if refine_steps:
                x = refine(x, np.full(len(idx), evaluator.target), int(refine_steps), spec)
            th, w = fileio.unflatten(x, spec)
            yield np.ascontiguousarray(th), np.ascontiguousarray(w), {"index": idx.astype(np.int64)}

    return _populations(batches(), evaluator, cost, budget)
