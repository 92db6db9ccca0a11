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

from .engine import POPSIZE, Evaluator, Population, SearchResult, check_population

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


def _draw(rng, shape):
    """Latent points y with z = tanh(y) ~ U[-1, 1] (clipped to |y| <= Y_MAX)."""
    return np.arctanh(np.clip(rng.uniform(-1.0, 1.0, shape), -np.tanh(Y_MAX), np.tanh(Y_MAX)))


def _check_settings(rule, popsize, pool, lr, max_evaluations, backend) -> int:
    """The simulated motions one gradient step costs a candidate; UserError where a setting is out of
    bounds or the budget pays for less than the first population and one step."""
    if rule not in RULES:
        raise UserError(f"unknown rule '{rule}' (choose from {', '.join(RULES)})")
    if popsize < 1 or pool < popsize:
        raise UserError(f"popsize must be at least 1 and pool ({pool}) at least popsize ({popsize})")
    if not (np.isfinite(lr) and lr >= 0):
        raise UserError(f"lr must be >= 0, got {lr}")
    step_cost = (3 if rule == "adam+newton" else 2) + (1 if backend != "analytic" else 0)
    if pool + step_cost * popsize > max_evaluations:
        raise UserError(f"the budget of {max_evaluations} evaluations is less than the first population "
                        f"({pool}) and one gradient step ({popsize} x {step_cost})")
    check_population(max(pool, popsize))
    return step_cost


def _judge(generator, evaluator: Evaluator, spec, y, x=None) -> Population:
    """The backend's verdict on the candidates at y: their motions x (N, 33) where the descent has
    them already (the torch forward's value: the generator's output plus the residual), else
    generated."""
    z = np.tanh(y)
    if x is None:
        th, w = generator.generate(z, np.full(len(z), evaluator.target))
    else:
        from throwing.fileio import unflatten

        th, w = (np.ascontiguousarray(a) for a in unflatten(np.asarray(x, dtype=np.float64), spec))
    f, terms, landing, valid, vterm = evaluator(th, w)
    return Population(th, w, {"y": y, "z": z}, f, terms, landing, valid, _fitness(f, vterm), (f <= 0) & valid)


def _progress_line(steps, evaluations, p: Population) -> str:
    """One step's progress line: its best candidate's objective, validity, landing and nonzero terms."""
    i = int(np.argmin(p.fit))
    return (f"step {steps:4d}  evals {evaluations:6d}  best {p.f[i]:.4g} valid {bool(p.valid[i])} landing "
            f"{p.landing[i]:.3f}  median {np.median(p.f):.4g}  "
            + " ".join(f"{k} {v[i]:.3g}" for k, v in p.terms.items() if v[i]))


class _Best:
    """The search's best candidate so far (its fitness and :meth:`Population.row`), the first solved
    landing, and the per-step history."""

    def __init__(self, target):
        self.target, self.fit, self.row, self.first = target, np.inf, {}, None
        self.hist = {k: [] for k in ("best", "best_fitness", "median", "best_so_far", "evaluations")}

    def keep(self, p: Population, i):
        """Candidate i of `p` is the best so far."""
        self.fit, self.row = float(p.fit[i]), p.row(i)

    def record(self, p: Population, evaluations):
        """The history's row of one population (`evaluations`: spent with it)."""
        self.hist["best"].append(float(np.min(p.f)))
        self.hist["best_fitness"].append(float(np.min(p.fit)))
        self.hist["median"].append(float(np.median(p.f)))
        self.hist["best_so_far"].append(self.row.get("f", np.inf))
        self.hist["evaluations"].append(evaluations)

    def solved_in(self, p: Population) -> bool:
        """Whether `p` holds a solved candidate; keeps the one landing closest to the target."""
        if not p.ok.any():
            return False
        self.keep(p, int(p.solved_order(self.target)[0]))
        self.first = p.first_solved_landing()
        return True

    def result(self, solved, steps, evaluations, seconds, t_solve, timed_out=False) -> SearchResult:
        """The search's result: the kept candidate, the counts, the history."""
        b = self.row
        return SearchResult(
            solved=solved, objective=b["f"], terms=b["terms"], theta_init=b["th"], weights=b["w"],
            extra=b["extra"], landing_x=b["landing"], valid=b["valid"], updates=steps,
            evaluations=evaluations, seconds=seconds, seconds_to_solve=t_solve,
            updates_to_solve=steps if solved else None, restarts=0,
            stop_reason="solved" if solved else "time limit" if timed_out else "budget",
            history={k: np.asarray(v) for k, v in self.hist.items()},
            landing_x_first_solved=self.first)


class _Descent:
    """The candidates the gradient moves: latent points y (float32) and motion residuals delta, Adam on
    both, each candidate's best loss and the steps since it improved, and the draws that replace a
    stalled candidate (the pool's unused best, then new random points from `rng`)."""

    def __init__(self, generator, y_pool, order, popsize, lr, residual_lr, target, rng, spec: TaskSpec):
        import torch

        self.generator, self.y_pool, self.rng, self.spec, self.target = generator, y_pool, rng, spec, target
        chosen, self.spare = order[:popsize], order[popsize:]
        self.y = torch.tensor(y_pool[chosen], dtype=torch.float32, requires_grad=True)
        self.delta = torch.zeros((popsize, spec.motion_dim), dtype=torch.float64, requires_grad=True)
        self.opt = torch.optim.Adam([{"params": [self.y], "lr": lr}, {"params": [self.delta], "lr": residual_lr}])
        self.tt = torch.full((popsize,), float(target), dtype=torch.float32)
        self.best_loss = np.full(popsize, np.inf)
        self.since = np.zeros(popsize, dtype=int)

    def forward(self, sim, situation):
        """(motions x (N, 33), landings, loss (N,)) of the candidates, with their graph."""
        import torch

        from throwing.objective import torch_terms

        nj, lo, hi = self.spec.n_joints, *self.spec.target_range
        with torch.enable_grad():
            x = self.generator.torch_motions(torch.tanh(self.y), self.tt).to(torch.float64) + self.delta
            out = sim(x[:, :nj], x[:, nj:].reshape(len(x), nj, -1))
            tm = torch_terms(out, situation, self.target, self.spec)
            landing_t = out["landing_x"]
            val = sim.validity_penalty(out, VALIDITY_SLACK) + torch.relu(lo - landing_t) + torch.relu(landing_t - hi)
            loss = sum(v * (LANDING_WEIGHT if k == "landing" else 1.0) for k, v in tm.items()) + VALIDITY_WEIGHT * val
        return x, landing_t, loss

    def step(self, loss, landing_t, rule, max_step):
        """One update of y by Adam, and of delta by the Newton step ('adam+newton') or Adam."""
        import torch

        y, delta = self.y, self.delta
        if rule == "adam+newton":
            # the residual makes the linearised landing hit the target (the refinement's rule), the
            # latent point follows the loss: one more gradient pass (landing only) per candidate
            g_land, = torch.autograd.grad(landing_t.sum(), delta, retain_graph=True)
            with torch.no_grad():
                miss = (landing_t.detach() - self.target) / (g_land * g_land).sum(1).clamp(min=1e-12)
                newton = miss[:, None] * g_land
                norm = newton.norm(dim=1, keepdim=True)
                delta -= torch.nan_to_num(newton * torch.clamp(max_step / norm.clamp(min=1e-12), max=1.0))
        self.opt.zero_grad()
        loss.sum().backward()
        with torch.no_grad():
            y.grad.nan_to_num_(0.0)
            delta.grad.nan_to_num_(0.0)
        if rule == "adam+newton":
            delta.grad = None  # the residual moved by its Newton step alone
        self.opt.step()
        with torch.no_grad():
            y.clamp_(-Y_MAX, Y_MAX)

    def redraw_stalled(self, loss, patience):
        """Candidates whose loss has not improved by STALL_RATIO in `patience` steps start afresh."""
        import torch

        with torch.no_grad():
            lv = loss.detach().numpy()
            better = lv < self.best_loss * (1 - STALL_RATIO)
            self.best_loss = np.where(better, lv, self.best_loss)
            self.since = np.where(better, 0, self.since + 1)
            for j in np.flatnonzero(self.since >= patience):
                y_new = self.y_pool[self.spare.pop(0)] if self.spare else _draw(self.rng, self.y_pool.shape[1])
                self.y[j] = torch.as_tensor(y_new, dtype=torch.float32)
                self.delta[j] = 0.0
                for p in (self.y, self.delta):
                    for s in self.opt.state[p].values():  # reset Adam's moments of that row
                        if torch.is_tensor(s) and s.shape == p.shape:
                            s[j] = 0.0
                self.best_loss[j], self.since[j] = np.inf, 0


def gradient_search(generator, evaluator: Evaluator, seed: int = 0, max_evaluations: int = 6400,
                    popsize: int = GRAD_POPSIZE, pool: int = POPSIZE, lr: float = GRAD_LR,
                    residual_lr: float = RESIDUAL_LR, rule: str = "adam+newton", max_step: float = REFINE_MAX_STEP,
                    patience: int = GRAD_PATIENCE, progress=None, spec: TaskSpec = DEFAULT_SPEC,
                    deadline: float | None = None) -> SearchResult:
    """Gradient-guided latent search until solved or out of budget (see the module docstring).

    Args: generator with :meth:`torch_motions`; evaluator: the search backend's judge (its target is
    the generator's condition); max_evaluations: the budget in simulated motions; popsize:
    candidates moved at once; pool: the first population's size; progress: callable(str) or None;
    deadline: a time.perf_counter() value after which no further step is started (the best so far is
    returned, ``stop_reason`` "time limit"; the service's time limit).
    Returns a :class:`search.engine.SearchResult` (``updates`` counts gradient steps; ``extra`` holds
    the chosen y and z).
    """
    import torch

    from throwing.torchsim import TorchSim

    seed = check_seed(seed, "seed")
    step_cost = _check_settings(rule, popsize, pool, lr, max_evaluations, evaluator.backend)
    rng = np.random.default_rng(seed)
    sim = TorchSim(spec, dtype=torch.float64)
    t0 = time.perf_counter()
    best = _Best(evaluator.target)
    # 1. the first population
    y_pool = _draw(rng, (pool, int(generator.latent_dim)))
    p = _judge(generator, evaluator, spec, y_pool)
    evaluations, steps = pool, 0
    best.keep(p, int(np.argmin(p.fit)))
    best.record(p, evaluations)
    solved = best.solved_in(p)
    descent = _Descent(generator, y_pool, list(np.argsort(p.fit, kind="stable")), popsize, lr, residual_lr,
                       evaluator.target, rng, spec)
    t_solve = None if not solved else time.perf_counter() - t0
    # 2.-4. the descent
    timed_out = False
    while not solved and evaluations + step_cost * popsize <= max_evaluations:
        if deadline is not None and time.perf_counter() > deadline:
            timed_out = True
            break
        x, landing_t, loss = descent.forward(sim, evaluator.situation)
        p = _judge(generator, evaluator, spec, descent.y.detach().numpy().astype(np.float64), x.detach().numpy())
        evaluations += step_cost * popsize
        steps += 1
        if p.fit.min() < best.fit:
            best.keep(p, int(np.argmin(p.fit)))
        best.record(p, evaluations)
        if progress is not None:
            progress(_progress_line(steps, evaluations, p))
        if best.solved_in(p):
            solved, t_solve = True, time.perf_counter() - t0
            break
        descent.step(loss, landing_t, rule, max_step)
        descent.redraw_stalled(loss, patience)
    return best.result(solved, steps, evaluations, time.perf_counter() - t0, t_solve, timed_out)
