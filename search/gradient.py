"""Gradient-guided latent search (beyond the paper): a population of latent points moved by Adam
through the generator, the differentiable analytic simulator and the situation's hinge terms.

CMA-ES over the latent space (the paper, :mod:`search.engine`) only ranks candidates; where no
stored throw (and so few generated ones) satisfies a situation, its population can sit on a flat
plateau of violated hinges. Every term of the objective is differentiable almost everywhere
(:func:`throwing.objective.torch_terms`: the same functions as the numpy terms), so the gradient
says which way each candidate should move:

1. one population of ``pool`` latent points z ~ U[-1, 1]^d is generated and evaluated (1 simulated
   motion each, as in CMA-ES); the ``popsize`` best by fitness (objective + validity term, as
   CMA-ES ranks them) start the descent;
2. each step maps y -> z = tanh(y) -> G(z, target) -> the torch simulator -> loss = the situation's
   terms + a hinge validity term (Table I, contact at t = 0, release, landing in the task's range),
   and moves every y by one Adam step. A step costs each candidate 2 simulated motions (a forward
   simulation and a gradient pass, :data:`training.generators.REFINE_STEP_EVALUATIONS`, as the
   landing refinement counts them); on the MuJoCo backend each candidate is also judged there (+1);
3. every step's candidates are judged by the search backend exactly as CMA-ES's are (the numpy
   :class:`search.engine.Evaluator`: objective 0 and a valid throw); the search stops at the first
   solved candidate (the one landing nearest the target among them);
4. a candidate whose loss has not improved by ``STALL_RATIO`` in ``patience`` steps is replaced by a
   fresh draw (from the pool's unused best, then new random points).

The generator's non-differentiable layers (the surrogate family's exact projections) pass the
gradient straight through (:meth:`training.generators.Generator.torch_motions`).
"""

from __future__ import annotations

import time

import numpy as np

from throwing.errors import UserError, check_seed
from throwing.spec import DEFAULT_SPEC, TaskSpec

from training.generators import REFINE_MAX_STEP

from .engine import POPSIZE, Evaluator, SearchResult, check_population

#: Candidates moved at once (each step costs 2 simulated motions per candidate).
GRAD_POPSIZE = 16
#: Adam's learning rate in y (z = tanh(y)).
GRAD_LR = 0.05
#: Adam's learning rate of each candidate's motion residual delta (x = G(z) + delta) [rad per step]:
#: z moves the throw between the generator's families, delta makes the last centimetres (a landing
#: the generator misses by 3 cm, a graze of a box) that the generator's own layers would undo.
RESIDUAL_LR = 0.005
#: Steps without a relative improvement of the loss of STALL_RATIO before a candidate is redrawn.
GRAD_PATIENCE = 25
STALL_RATIO = 0.02
#: Weight of the validity term in the descent's loss: a candidate must not escape a violated
#: hinge by ceasing to be a throw (no release drops every flight term), which the situation's terms
#: alone would reward.
VALIDITY_WEIGHT = 10.0
#: Weight of the landing term in the descent's loss: the clutter terms are sums over many samples
#: and would otherwise trade the landing away (a throw under a ceiling that falls short).
LANDING_WEIGHT = 30.0
#: Slack of the validity term (as a share of each Table I range): keeps candidates off the limits.
VALIDITY_SLACK = 0.005
#: The update rules: 'adam+newton' (default) moves y by Adam on the loss and each candidate's motion
#: residual delta by the landing refinement's Gauss-Newton step (one more gradient pass, 3 simulated
#: motions per candidate step); 'adam' moves both by Adam (2 per step).
RULES = ("adam+newton", "adam")
#: Largest |y| (z = tanh(y) stays away from +-1, where the flow's base point is clamped).
Y_MAX = 3.0


def _fitness(f, vterm):
    fit = f + np.where(np.isfinite(f), vterm, 0.0)
    return np.where(np.isnan(fit), np.inf, fit)


def gradient_search(generator, evaluator: Evaluator, seed: int = 0, max_evaluations: int = 6400,
                    popsize: int = GRAD_POPSIZE, pool: int = POPSIZE, lr: float = GRAD_LR,
                    residual_lr: float = RESIDUAL_LR, rule: str = "adam+newton", max_step: float = REFINE_MAX_STEP,
                    patience: int = GRAD_PATIENCE, progress=None, spec: TaskSpec = DEFAULT_SPEC) -> SearchResult:
    """Gradient-guided latent search until solved or out of budget (see the module docstring).

    Args: generator with :meth:`torch_motions`; evaluator: the search backend's judge (its target is
    the generator's condition); max_evaluations: the budget in simulated motions; popsize:
    candidates moved at once; pool: the first population's size; progress: callable(str) or None.
    Returns a :class:`search.engine.SearchResult` (``updates`` counts gradient steps; ``extra`` holds
    the chosen y and z).
    """
    import torch

    from throwing.objective import torch_terms
    from throwing.torchsim import TorchSim

    seed = check_seed(seed, "seed")
    if rule not in RULES:
        raise UserError(f"unknown rule '{rule}' (choose from {', '.join(RULES)})")
    if popsize < 1 or pool < popsize:
        raise UserError(f"popsize must be at least 1 and pool ({pool}) at least popsize ({popsize})")
    if not (np.isfinite(lr) and lr >= 0):
        raise UserError(f"lr must be >= 0, got {lr}")
    step_cost = (3 if rule == "adam+newton" else 2) + (1 if evaluator.backend != "analytic" else 0)
    if pool + step_cost * popsize > max_evaluations:
        raise UserError(f"the budget of {max_evaluations} evaluations is less than the first population "
                        f"({pool}) and one gradient step ({popsize} x {step_cost})")
    check_population(max(pool, popsize))
    rng = np.random.default_rng(seed)
    target, situation = evaluator.target, evaluator.situation
    d, nj = int(generator.latent_dim), spec.n_joints
    sim = TorchSim(spec, dtype=torch.float64)
    lo, hi = spec.target_range
    t0 = time.perf_counter()
    hist = {k: [] for k in ("best", "best_fitness", "median", "best_so_far", "evaluations")}
    best = {"fit": np.inf}

    def judge(y, x=None):
        """The backend's verdict on the candidates at y: their motions x (N, 33) where the descent has
        them already (the torch forward's value: the generator's output plus the residual), else
        generated."""
        z = np.tanh(y)
        if x is None:
            th, w = generator.generate(z, np.full(len(z), target))
        else:
            from throwing.fileio import unflatten

            th, w = (np.ascontiguousarray(a) for a in unflatten(np.asarray(x, dtype=np.float64), spec))
        f, terms, landing, valid, vterm = evaluator(th, w)
        return z, th, w, f, terms, landing, valid, _fitness(f, vterm)

    def keep(i, z, y, th, w, f, terms, landing, valid, fit):
        best.update(fit=float(fit[i]), f=float(f[i]), terms={k: float(v[i]) for k, v in terms.items()},
                    th=th[i:i + 1].copy(), w=w[i:i + 1].copy(), extra={"y": y[i].copy(), "z": z[i].copy()},
                    landing=float(landing[i]), valid=bool(valid[i]))

    def record(f, fit, evaluations):
        hist["best"].append(float(np.min(f)))
        hist["best_fitness"].append(float(np.min(fit)))
        hist["median"].append(float(np.median(f)))
        hist["best_so_far"].append(best.get("f", np.inf))
        hist["evaluations"].append(evaluations)

    def solved_in(z, y, th, w, f, terms, landing, valid, fit):
        ok = (f <= 0) & valid
        if not ok.any():
            return False
        idx = np.flatnonzero(ok)
        err = np.abs(np.where(np.isfinite(landing[idx]), landing[idx], np.inf) - target)
        keep(int(idx[np.argmin(err)]), z, y, th, w, f, terms, landing, valid, fit)
        best["first"] = float(landing[idx[0]])
        return True

    # 1. the first population
    y_pool = np.arctanh(np.clip(rng.uniform(-1.0, 1.0, (pool, d)), -np.tanh(Y_MAX), np.tanh(Y_MAX)))
    z, th, w, f, terms, landing, valid, fit = judge(y_pool)
    evaluations, steps = pool, 0
    i = int(np.argmin(fit))
    keep(i, z, y_pool, th, w, f, terms, landing, valid, fit)
    record(f, fit, evaluations)
    solved = solved_in(z, y_pool, th, w, f, terms, landing, valid, fit)
    order = list(np.argsort(fit, kind="stable"))
    chosen, spare = order[:popsize], order[popsize:]
    y = torch.tensor(y_pool[chosen], dtype=torch.float32, requires_grad=True)
    delta = torch.zeros((popsize, spec.motion_dim), dtype=torch.float64, requires_grad=True)
    opt = torch.optim.Adam([{"params": [y], "lr": lr}, {"params": [delta], "lr": residual_lr}])
    tt = torch.full((popsize,), float(target), dtype=torch.float32)
    best_loss = np.full(popsize, np.inf)
    since = np.zeros(popsize, dtype=int)
    t_solve = None if not solved else time.perf_counter() - t0
    # 2.-4. the descent
    while not solved and evaluations + step_cost * popsize <= max_evaluations:
        with torch.enable_grad():
            x = generator.torch_motions(torch.tanh(y), tt).to(torch.float64) + delta
            out = sim(x[:, :nj], x[:, nj:].reshape(popsize, nj, -1))
            tm = torch_terms(out, situation, target, spec)
            landing_t = out["landing_x"]
            val = sim.validity_penalty(out, VALIDITY_SLACK) + torch.relu(lo - landing_t) + torch.relu(landing_t - hi)
            loss = sum(v * (LANDING_WEIGHT if k == "landing" else 1.0) for k, v in tm.items()) + VALIDITY_WEIGHT * val
        yn = y.detach().numpy().astype(np.float64)
        z, th, w, f, terms, landing, valid, fit = judge(yn, x.detach().numpy())
        evaluations += step_cost * popsize
        steps += 1
        if fit.min() < best["fit"]:
            i = int(np.argmin(fit))
            keep(i, z, yn, th, w, f, terms, landing, valid, fit)
        record(f, fit, evaluations)
        if progress is not None:
            i = int(np.argmin(fit))
            progress(f"step {steps:4d}  evals {evaluations:6d}  best {f[i]:.4g} valid {bool(valid[i])} landing "
                     f"{landing[i]:.3f}  median {np.median(f):.4g}  "
                     + " ".join(f"{k} {v[i]:.3g}" for k, v in terms.items() if v[i]))
        if solved_in(z, yn, th, w, f, terms, landing, valid, fit):
            solved, t_solve = True, time.perf_counter() - t0
            break
        if rule == "adam+newton":
            # the residual makes the linearised landing hit the target (the refinement's rule), the
            # latent point follows the loss: one more gradient pass (landing only) per candidate
            g_land, = torch.autograd.grad(landing_t.sum(), delta, retain_graph=True)
            with torch.no_grad():
                step = ((landing_t.detach() - target) / (g_land * g_land).sum(1).clamp(min=1e-12))[:, None] * g_land
                norm = step.norm(dim=1, keepdim=True)
                delta -= torch.nan_to_num(step * torch.clamp(max_step / norm.clamp(min=1e-12), max=1.0))
        opt.zero_grad()
        loss.sum().backward()
        with torch.no_grad():
            y.grad.nan_to_num_(0.0)
            delta.grad.nan_to_num_(0.0)
        if rule == "adam+newton":
            delta.grad = None  # the residual moved by its Newton step alone
        opt.step()
        with torch.no_grad():
            y.clamp_(-Y_MAX, Y_MAX)
            # stalled candidates are redrawn: the pool's next best, then fresh random points
            lv = loss.detach().numpy()
            better = lv < best_loss * (1 - STALL_RATIO)
            best_loss = np.where(better, lv, best_loss)
            since = np.where(better, 0, since + 1)
            for j in np.flatnonzero(since >= patience):
                if spare:
                    y_new = y_pool[spare.pop(0)]
                else:
                    y_new = np.arctanh(np.clip(rng.uniform(-1.0, 1.0, d), -np.tanh(Y_MAX), np.tanh(Y_MAX)))
                y[j] = torch.as_tensor(y_new, dtype=torch.float32)
                delta[j] = 0.0
                for p in (y, delta):
                    for s in opt.state[p].values():  # reset Adam's moments of that row
                        if torch.is_tensor(s) and s.shape == p.shape:
                            s[j] = 0.0
                best_loss[j], since[j] = np.inf, 0
    seconds = time.perf_counter() - t0
    return SearchResult(
        solved=solved, objective=best["f"], terms=best["terms"], theta_init=best["th"], weights=best["w"],
        extra=best["extra"], landing_x=best["landing"], valid=best["valid"], updates=steps,
        evaluations=evaluations, seconds=seconds, seconds_to_solve=t_solve,
        updates_to_solve=steps if solved else None, restarts=0,
        stop_reason="solved" if solved else "budget", history={k: np.asarray(v) for k, v in hist.items()},
        landing_x_first_solved=best.get("first"))
