"""CMA-ES search for a motion that satisfies a situation, in the latent space or the action space.

Latent space (the paper): CMA-ES over y in R^d, z = tanh(y) in (-1, 1)^d, the candidate
motion is G(z, target); popsize 64, mean 0, sigma 0.4.

Action space (the paper's baseline): CMA-ES directly over the 33 numbers (theta_init, w),
normalised per coordinate by its range: x = centre + range * u, with u the CMA variable.
The start is the centre of the joint limits with zero weights (u = 0); sigma0 (in units of
each coordinate's range) is :data:`ACTION_SIGMA0`. The target enters only through the
situation's ``landing_tolerance`` term.

Every population is evaluated in one batched call: kinematic penalties from the closed-form
trajectory, landing from the chosen backend. A candidate whose objective is NaN counts as
+inf. The loop stops when a candidate is *solved* (objective 0 and, by default, a valid
throw on the search backend: released, landing in the target range, contact at t = 0 and
within Table I), when the evaluation budget is spent, or (without restarts) when pycma's own
termination criteria fire. With ``restarts`` > 0 the search restarts IPOP-style (popsize
doubled, a new seed, the same start) whenever pycma stops, until the budget is spent.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from throwing.contract import FieldError
from throwing.contract import as_field as _as_field
from throwing.errors import MAX_RESTARTS, UserError, check_integer, check_number, check_seed
from throwing.objective import validity_term
from throwing.spec import DEFAULT_SPEC, TaskSpec

from throwing import objective as objective_mod
from throwing.situation import Situation

LATENT_SIGMA0 = 0.4
"""Initial step size in y (the paper's 0.4)."""
ACTION_SIGMA0 = 0.2
"""Initial step size of the action-space search, in units of each coordinate's range
(theta: the Table I range; w: the dataset's weight range). Chosen by a small sweep
(docs/search.md, "Latent search")."""
MAX_ACTION_SIGMA = 2.0
#: Smallest action-space sigma0: pycma cannot start from a subnormal step (5e-324 fails its assertions).
MIN_ACTION_SIGMA = 1e-6
"""Largest initial step size of the action-space search (``action_sigma``), in the same units: twice
each coordinate's range with the centre start (2 rad with the zero start). Wider, nearly every
candidate lies far outside the joint limits (the coordinates span [-0.5, 0.5] of their range), and a
huge sigma overflows CMA-ES's own arithmetic."""
POPSIZE = 64
"""Candidates per CMA-ES update (the paper's 64)."""
MIN_POPSIZE = 2
"""Smallest population CMA-ES takes (the bound of SearchRequest and of the engine, stated here once)."""
MAX_UPDATES = 100
"""Default budget in CMA-ES updates (budget in evaluations = updates x popsize)."""
DEFAULT_REFINE_STEPS = 0
"""Landing-refinement steps applied to every generated candidate by default (``--refine-steps``;
0 = the paper's method). Chosen by the battery (docs/generators.md, "One default")."""


def tanh_map(y):
    """The paper's bound: z = tanh(y) maps R^d onto (-1, 1)^d."""
    return np.tanh(np.asarray(y, dtype=np.float64))


class torch_threads:
    """Temporarily set torch's intra-op threads (a no-op where torch is not imported)."""

    def __init__(self, n):
        self.n, self.old = n, None

    def __enter__(self):
        import sys

        torch = sys.modules.get("torch")
        if torch is not None and torch.get_num_threads() != self.n:  # (threads already at n: nothing to undo)
            self.torch, self.old = torch, torch.get_num_threads()
            torch.set_num_threads(self.n)

    def __exit__(self, *exc):
        if self.old is not None:
            self.torch.set_num_threads(self.old)


# ---------------------------------------------------------------------------- search spaces
class LatentSpace:
    """y in R^d -> z = tanh(y) -> G(z, target)."""

    name = "latent"

    def __init__(self, generator, target):
        from training.generators import REFINE_STEP_EVALUATIONS

        self.generator = generator
        self.target = float(target)
        self.dim = int(generator.latent_dim)
        self.x0 = np.zeros(self.dim)
        self.sigma0 = LATENT_SIGMA0
        #: Simulated motions one candidate costs: its own evaluation plus its refinement steps.
        self.evaluation_cost = 1 + REFINE_STEP_EVALUATIONS * int(getattr(generator, "refine_steps", 0) or 0)

    def decode(self, y):
        y = np.asarray(y, dtype=np.float64)
        z = tanh_map(y)
        with torch_threads(1):  # a 64-row forward pass: threads only add overhead
            th, w = self.generator.generate(z, np.full(len(z), self.target))
        return np.asarray(th, dtype=np.float64), np.asarray(w, dtype=np.float64), {"y": y, "z": z}


class ActionSpace:
    """u in R^33 -> x = centre + range * u -> (theta_init, w)."""

    name = "action"

    def __init__(self, spec: TaskSpec = DEFAULT_SPEC, sigma0=None, start="centre"):
        """start: 'centre' (the default: centre of the limits, per-coordinate range scaling,
        sigma0 ACTION_SIGMA0) or 'zero' (a literal reading of the paper's settings in the raw
        33 numbers: x0 = 0 rad, sigma0 0.4 rad, no scaling)."""
        lo, hi = spec.array("joint_min"), spec.array("joint_max")
        wlo, whi = spec.weight_range
        nw = spec.n_joints * spec.n_primitives
        self.spec = spec
        if start == "centre":
            self.centre = np.concatenate([(lo + hi) / 2, np.full(nw, (wlo + whi) / 2)])
            self.scale = np.concatenate([hi - lo, np.full(nw, whi - wlo)])
            sigma0 = ACTION_SIGMA0 if sigma0 is None else sigma0
        elif start == "zero":
            self.centre, self.scale = np.zeros(spec.motion_dim), np.ones(spec.motion_dim)
            sigma0 = LATENT_SIGMA0 if sigma0 is None else sigma0
        else:
            raise FieldError("action_start", f"must be centre or zero, got '{start}'")
        self.start = start
        self.evaluation_cost = 1
        sigma0 = check_action_sigma(sigma0)
        self.dim = spec.motion_dim
        self.x0 = np.zeros(self.dim)
        self.sigma0 = float(sigma0)

    def encode(self, theta_init, weights):
        from throwing.fileio import flatten

        return (flatten(theta_init, weights) - self.centre) / self.scale

    def decode(self, u):
        from throwing.fileio import unflatten

        u = np.asarray(u, dtype=np.float64)
        th, w = unflatten(self.centre + self.scale * u, self.spec)
        return np.ascontiguousarray(th), np.ascontiguousarray(w), {"u": u}


def check_action_sigma(value) -> float:
    """An action-space sigma0: a number in [MIN_ACTION_SIGMA, MAX_ACTION_SIGMA]; FieldError naming ``action_sigma``."""
    return _as_field("action_sigma", check_number, value, MIN_ACTION_SIGMA, MAX_ACTION_SIGMA)


# ---------------------------------------------------------------------------- evaluation
class Evaluator:
    """Objective of a batch of motions: kinematic terms closed-form, landing on `backend`."""

    def __init__(self, situation: Situation, target, backend="analytic", spec: TaskSpec = DEFAULT_SPEC,
                 robot="ideal"):
        from throwing.backends import get_backend

        self.situation, self.target, self.spec = situation, float(target), spec
        self.backend, self.robot = backend, robot
        self.simulate = get_backend(backend, robot, situation=situation)

    def __call__(self, theta_init, weights):
        """Returns (objective (N,), terms, landing_x (N,), valid (N,), validity (N,))."""
        finite = np.isfinite(theta_init).all(axis=1) & np.isfinite(weights).all(axis=(1, 2))
        th = np.where(finite[:, None], theta_init, 0.0)
        w = np.where(finite[:, None, None], weights, 0.0)
        sim = self.simulate(th, w, self.spec)
        self.last_sim = sim  # the backend's result of the last batch (the planner's release terms read it)
        landing = np.where(finite, sim["landing_x"], np.nan)
        with np.errstate(invalid="ignore", over="ignore"):
            total, terms = objective_mod.evaluate(th, w, self.situation, self.spec,
                                                  landing_x=landing, target=self.target, sim=sim)
        contacts = objective_mod.contact_term(sim)  # MuJoCo with the situation's solids as geoms
        if contacts is not None:
            terms["contacts"] = contacts
            total = total + contacts
        total = np.where(finite & ~np.isnan(total), total, np.inf)
        valid = np.asarray(sim["valid"], dtype=bool) & finite
        return total, terms, landing, valid, validity_term(sim, landing, self.spec)


# ---------------------------------------------------------------------------- the loop
@dataclass
class SearchResult:
    solved: bool
    objective: float
    terms: dict
    theta_init: np.ndarray  # (1, 3)
    weights: np.ndarray  # (1, 3, J)
    extra: dict  # y, z (latent) or u (action) of the chosen candidate
    landing_x: float
    valid: bool
    updates: int
    evaluations: int
    seconds: float
    seconds_to_solve: float | None
    updates_to_solve: int | None
    restarts: int
    stop_reason: str
    history: dict = field(default_factory=dict)
    landing_x_first_solved: float | None = None
    judged: dict | None = None
    """What the search's judge said of the returned motion (the planner: its MuJoCo verdict), or None."""
    judge_evaluations: int = 0
    """Simulated motions the judge spent (part of ``evaluations``)."""


def _fmt(v):
    return f"{v:.4g}" if np.isfinite(v) else "inf"


#: Bytes one candidate of a population needs (decoding, both simulators' screens, the objective's
#: trajectories; 73 KB measured with tracemalloc for the action space), rounded up.
BYTES_PER_CANDIDATE = 96 * 1024


def import_cma():
    """pycma, imported without the two heavy modules it only needs for features this project does
    not use: ``scipy.stats`` (its surrogate models' Kendall tau, which it replaces by a pure-Python
    one) and ``matplotlib.pyplot`` (its plots). Saves about 1 s of a cold command (issue 21;
    ``throwing bench`` row "cold search"). Where either is already imported nothing is blocked."""
    import sys
    import warnings

    if "cma" in sys.modules:
        return sys.modules["cma"]
    blocked = [m for m in ("scipy.stats", "matplotlib", "matplotlib.pyplot") if m not in sys.modules]
    for m in blocked:
        sys.modules[m] = None  # "import m" raises ImportError: pycma falls back
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            import cma
    finally:
        for m in blocked:
            if sys.modules.get(m, 0) is None:
                del sys.modules[m]
    return cma


def check_population(popsize, restarts=0, budget=None):
    """UserError (before any work) when the largest population the search can ask for would not fit in
    memory: popsize doubled per restart, but never beyond the evaluation budget (a restart happens only
    where its doubled population fits in what is left of the budget)."""
    from throwing import fileio

    largest = int(popsize)
    for _ in range(int(restarts)):  # a restart doubles it, and runs only where it fits the budget
        if budget is not None and 2 * largest > max(int(popsize), int(budget)):
            break
        largest *= 2
    fileio.check_memory(largest * BYTES_PER_CANDIDATE, f"a CMA-ES population of {largest:,} candidates")


def run_search(space, evaluator: Evaluator, **kw) -> SearchResult:
    """CMA-ES over `space`; see :func:`_run_search`. BLAS runs single-threaded: on these small
    matrices (pycma's 33 x 33 eigendecomposition) its threads only add overhead."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1, user_api="blas"):
        return _run_search(space, evaluator, **kw)


@dataclass
class Judgement:
    """What a search's judge (:func:`_run_search`'s ``judge``) says of a population's solved candidates.

    accepted: the motion to return -- one of the population's or a new one (a polish) -- as a dict of
    f, terms, th (1, 3), w (1, 3, J), extra, landing, valid (its values on the search backend), or None
    to go on searching; penalty: (N,) added
    to the population's fitness before CMA-ES sees it (candidates the judge refused rank below the
    rest); evaluations: simulated motions the judge spent (counted in the budget)."""

    accepted: tuple | None
    penalty: np.ndarray
    evaluations: int = 0
    info: dict = field(default_factory=dict)


#: The per-update history of a CMA-ES search (:attr:`SearchResult.history`'s keys).
HISTORY_KEYS = ("best", "best_fitness", "median", "sigma", "best_so_far", "evaluations", "popsize", "restart")


@dataclass
class Population:
    """One evaluated population: its motions (th (N, 3), w (N, 3, J)), the space's coordinates of each
    (extra: name -> (N, ...)), their objective f (NaN counted +inf), terms, landings, validity, the
    fitness a search ranks them by, and which of them solve the search (ok)."""

    th: np.ndarray
    w: np.ndarray
    extra: dict
    f: np.ndarray
    terms: dict
    landing: np.ndarray
    valid: np.ndarray
    fit: np.ndarray
    ok: np.ndarray

    def row(self, i) -> dict:
        """Candidate i as a search's best motion: f, terms, th (1, 3), w (1, 3, J), extra, landing, valid
        (copies, so the population's arrays may go)."""
        return dict(f=float(self.f[i]), terms={k: float(v[i]) for k, v in self.terms.items()},
                    th=self.th[i:i + 1].copy(), w=self.w[i:i + 1].copy(),
                    extra={k: v[i].copy() for k, v in self.extra.items()},
                    landing=float(self.landing[i]), valid=bool(self.valid[i]))

    def solved_order(self, target) -> np.ndarray:
        """Indices of the solved candidates, the landing closest to `target` first (ties: in order)."""
        idx = np.flatnonzero(self.ok)
        err = np.abs(np.where(np.isfinite(self.landing[idx]), self.landing[idx], np.inf) - target)
        return idx[np.argsort(err, kind="stable")]

    def first_solved_landing(self) -> float:
        """The landing of the first solved candidate (in population order)."""
        return float(self.landing[np.flatnonzero(self.ok)[0]])


def _evaluate(space, evaluator: Evaluator, X, require_valid) -> Population:
    """The population of CMA-ES points X decoded by `space` and scored by `evaluator`."""
    th, w, extra = space.decode(X)
    f, terms, landing, valid, vterm = evaluator(th, w)
    f = np.where(np.isnan(f), np.inf, f)
    # The ranking CMA-ES sees: the situation's objective, plus (by default) the
    # validity term, so that objective-0 candidates that are no valid throw rank
    # below valid ones instead of flattening the fitness landscape.
    fit = f + np.where(np.isfinite(f), vterm, 0.0) if require_valid else f
    fit = np.where(np.isnan(fit), np.inf, fit)
    ok = (f <= 0) & (valid if require_valid else True)
    return Population(th, w, extra, f, terms, landing, valid, fit, ok)


def _check_run(space, seed, max_updates, popsize, max_evaluations, restarts):
    """(budget in simulated motions, cost of one candidate, seed) of a CMA-ES run; FieldErrors naming
    the field that is out of bounds, or a UserError where its largest population would not fit in memory."""
    if popsize < MIN_POPSIZE:
        raise FieldError("popsize", f"must be at least {MIN_POPSIZE}, got {popsize}")
    if max_updates < 1:
        raise FieldError("max_updates", f"must be at least 1, got {max_updates}")
    if max_evaluations is not None and max_evaluations < 1:
        raise FieldError("budget", f"must be at least 1, got {max_evaluations}")
    budget = _budget_of(max_evaluations, max_updates, popsize)
    cost = int(getattr(space, "evaluation_cost", 1))
    if cost * int(popsize) > budget:
        raise FieldError("budget", f"of {budget} evaluations is less than one population "
                                   f"({popsize} candidates x {cost} simulated motions each)")
    seed = _as_field("seed", check_seed, seed)
    _as_field("restarts", check_integer, restarts, 0, MAX_RESTARTS)
    check_population(popsize, restarts, budget)
    return budget, cost, seed


def _strategy(cma, space, x0, stds, seed, restart, pop):
    """pycma's strategy of restart `restart` (`pop` candidates per update) from x0 (None: ``space.x0``)."""
    # Seeds of restarts are derived from the seed (pycma needs a positive seed).
    # pycma draws from numpy's global RNG, seeded by its "seed" option; this search's own
    # RandomState with that seed gives the same stream without the global state, so that
    # searches in parallel threads (the planning service) stay reproducible.
    rng = np.random.RandomState(seed * 1000 + restart + 1)
    opts = {"popsize": pop, "randn": rng.randn, "verbose": -9,
            "verb_log": 0, "verb_disp": 0, "maxiter": np.inf}
    if stds is not None:
        opts["CMA_stds"] = np.asarray(stds, dtype=np.float64)
    return cma.CMAEvolutionStrategy(space.x0 if x0 is None else x0, space.sigma0, opts)


class _CmaRun:
    """The state of one :func:`_run_search` across its restarts: the counts spent, the best motion so far
    (a :meth:`Population.row`), the solved motion a judge refused (the fallback), the history."""

    def __init__(self, space, evaluator: Evaluator, budget, cost, max_updates, restarts, require_valid,
                 progress, deadline, judge):
        self.space, self.evaluator, self.budget, self.cost = space, evaluator, budget, cost
        self.max_updates, self.restarts, self.require_valid = max_updates, restarts, require_valid
        self.progress, self.deadline, self.judge = progress, deadline, judge
        self.hist = {k: [] for k in HISTORY_KEYS}
        self.best, self.best_fit = {"f": np.inf}, np.inf
        self.first = self.judged_info = self.fallback = self.solved_at = self.last = None
        self.t0 = time.perf_counter()
        self.updates = self.evaluations = self.restart = self.judged = 0
        self.stop_reason = "budget"

    def out_of_updates(self, pop) -> bool:
        """No further population of `pop` fits the budget (or, without restarts, max_updates are done)."""
        return self.evaluations + self.cost * pop > self.budget or (self.restarts == 0 and
                                                                     self.updates >= self.max_updates)

    def run_strategy(self, es, pop):
        """Updates of one strategy until the search is solved, out of budget or time, or pycma stops."""
        while not self.out_of_updates(pop):
            if self.deadline is not None and self.updates and time.perf_counter() > self.deadline:
                self.stop_reason = "time limit"
                return
            if self.update(es, pop):
                return
            if es.stop():
                self.stop_reason = "cma: " + ", ".join(sorted(es.stop()))
                return

    def update(self, es, pop) -> bool:
        """One update: ask, evaluate, judge, tell, record; True where it solved the search."""
        X = np.asarray(es.ask())
        p = self.last = _evaluate(self.space, self.evaluator, X, self.require_valid)
        order = p.solved_order(self.evaluator.target)
        verdict = None
        if self.judge is not None and len(order):
            verdict = self.judge(p.th, p.w, p.landing, order, self.budget - self.evaluations - self.cost * len(X))
            p.fit = p.fit + verdict.penalty
            self.judged += verdict.evaluations
        es.tell(list(X), [float(v) for v in p.fit])
        self.updates += 1
        self.evaluations += self.cost * len(X) + (verdict.evaluations if verdict is not None else 0)
        i = int(np.argmin(p.fit))
        if p.fit[i] < self.best_fit:
            self.best, self.best_fit = p.row(i), float(p.fit[i])
        self.record(p, i, es.sigma, pop)
        return len(order) > 0 and self.conclude(p, order, verdict)

    def record(self, p: Population, i, sigma, pop):
        """The update's row of the history (its best candidate i), and its progress line."""
        med = float(np.median(p.f))
        row = {"best": float(p.f[i]), "best_fitness": float(p.fit[i]), "median": med, "sigma": float(sigma),
               "best_so_far": self.best["f"], "evaluations": self.evaluations, "popsize": pop,
               "restart": self.restart}
        for k, v in row.items():
            self.hist[k].append(v)
        if self.progress is not None:
            self.progress(f"update {self.updates:4d}  evals {self.evaluations:6d}  best {_fmt(p.f[i]):>9}  "
                          f"median {_fmt(med):>9}  sigma {sigma:.3g}"
                          + (f"  restart {self.restart}" if self.restart else ""))

    def conclude(self, p: Population, order, verdict) -> bool:
        """An update with solved candidates (`order`: closest landing first): solved with the closest one
        (its motion the judge's pick where one judged), or, the judge refusing them all, the first such
        update's closest kept as the fallback. True where solved."""
        at = (self.updates, time.perf_counter() - self.t0)
        if verdict is not None and verdict.accepted is None:
            if self.fallback is None:  # returned where the judge accepts none
                self.fallback = (p.row(int(order[0])), p.first_solved_landing(), at, verdict.info)
            return False
        self.best = p.row(int(order[0]))
        if verdict is not None:
            self.best.update(verdict.accepted)
            self.judged_info = verdict.info
        self.first, self.solved_at, self.stop_reason = p.first_solved_landing(), at, "solved"
        return True

    def result(self, pop) -> SearchResult:
        """The search's result after its last strategy (`pop`: that strategy's population)."""
        if self.solved_at is None and self.stop_reason != "time limit" and self.out_of_updates(pop):
            self.stop_reason = "budget"
        if self.solved_at is None and self.fallback is not None:  # solved, but the judge accepted none
            self.best, self.first, self.solved_at, self.judged_info = self.fallback
            self.stop_reason = f"solved; the judge accepted none ({self.stop_reason})"
        seconds = time.perf_counter() - self.t0
        if "th" not in self.best:  # every candidate was inf: return the last population's first one
            self.best = {**self.last.row(0), "f": np.inf}
        b, at = self.best, self.solved_at
        return SearchResult(
            solved=at is not None, objective=float(b["f"]), terms=b["terms"], theta_init=b["th"], weights=b["w"],
            extra=b["extra"], landing_x=b["landing"], valid=b["valid"], updates=self.updates,
            evaluations=self.evaluations, seconds=seconds, seconds_to_solve=None if at is None else at[1],
            updates_to_solve=None if at is None else at[0], restarts=self.restart, stop_reason=self.stop_reason,
            history={k: np.asarray(v) for k, v in self.hist.items()}, landing_x_first_solved=self.first,
            judged=self.judged_info, judge_evaluations=self.judged)


def _run_search(space, evaluator: Evaluator, seed=0, max_updates=MAX_UPDATES, popsize=POPSIZE,
                max_evaluations=None, restarts=0, require_valid=True, progress=None, deadline=None,
                judge=None, x0=None, stds=None) -> SearchResult:
    """CMA-ES (pycma, plain ask/tell) over `space` until solved or out of budget.

    max_evaluations: the budget in simulated motions (default max_updates * popsize); a
    candidate costs ``space.evaluation_cost`` of them (1, plus what its landing refinement
    simulates), and a population that would overrun the budget is not asked for. The search
    also stops after max_updates updates when restarts == 0.
    restarts: IPOP restarts allowed (popsize doubles each time) when pycma stops early.
    progress: callable(str) for one line per update (None: silent).
    deadline: a time.perf_counter() value after which no further update is started (the best
    motion so far is returned, stop_reason "time limit"; the planning service's per-request limit).
    Among the solved candidates of the solving update the one landing closest to the
    target is returned (all have objective 0); ``landing_x_first_solved`` is the first.
    judge: callable(th, w, landing, order, remaining) -> :class:`Judgement`, asked about every update
    holding solved candidates (`order`: their indices, closest landing first; `remaining`: simulated
    motions the budget has left for it) before CMA-ES is told; the
    search ends when it accepts one, and goes on otherwise (the planner's MuJoCo verification,
    :mod:`search.planner`). Where it never accepts, the first solved candidate is returned.
    x0: the start of the CMA-ES mean (default ``space.x0``). stds: per-coordinate factors of the
    initial step size (pycma's ``CMA_stds``; a warm start's spread, :mod:`search.planner`).
    """
    cma = import_cma()
    budget, cost, seed = _check_run(space, seed, max_updates, popsize, max_evaluations, restarts)
    run = _CmaRun(space, evaluator, budget, cost, max_updates, restarts, require_valid, progress, deadline, judge)
    pop = int(popsize)
    while True:
        run.run_strategy(_strategy(cma, space, x0, stds, seed, run.restart, pop), pop)
        if (run.solved_at or run.restart >= restarts or run.evaluations + cost * 2 * pop > budget
                or run.stop_reason == "time limit"):
            break
        run.restart += 1
        pop *= 2
    return run.result(pop)


def check_target(target, space_name, generator=None, spec: TaskSpec = DEFAULT_SPEC):
    """The target must be finite and inside the generator's range (latent) or the task's (action)."""
    t = float(target)
    if not np.isfinite(t):
        raise FieldError("target", f"must be finite, got {target}")
    lo, hi = generator.target_range if (space_name == "latent" and generator is not None) else spec.target_range
    what = "the range the generator was trained on" if space_name == "latent" else "the task's target range"
    if not lo - 1e-12 <= t <= hi + 1e-12:
        raise FieldError("target", f"{t} m is outside {what} [{lo}, {hi}] m")
    return t


#: The search methods of :func:`search` (the first is the default).
METHODS = ("plan", "cma", "gradient")


def with_target_role(situation: Situation, role=None) -> Situation:
    """`situation` with its ``target_role`` set to `role` (None: as it is). ``"condition"`` drops the
    default landing window (the paper's literal objective has no landing term); a basket refuses it
    (its walls are a window), and so does a ``landing_tolerance`` the situation states, as a situation
    file refuses both together."""
    import dataclasses

    from throwing.situation import TARGET_ROLES

    if role is None or role == situation.target_role:
        return situation
    if role not in TARGET_ROLES:
        raise FieldError("target_role", f"must be one of {', '.join(TARGET_ROLES)}, got {str(role)[:60]!r}")
    if role == "condition" and situation.basket is not None:
        raise FieldError("target_role", "condition has no landing window, but a basket is one: leave the basket "
                                        "out or keep `target_role` window")
    if role == "condition" and situation.landing_tolerance is not None:
        raise FieldError("target_role", f"condition has no landing window, but the situation asks for one "
                                        f"(landing_tolerance {situation.landing_tolerance:g} m): leave it out or "
                                        "keep `target_role` window")
    return dataclasses.replace(situation, target_role=role,
                               landing_tolerance=None if role == "condition" else situation.landing_tolerance)


def check_room(situation: Situation, target, spec: TaskSpec = DEFAULT_SPEC):
    """FieldError naming ``target`` where the room is malformed at that target (a landing window
    wholly under solids: :func:`throwing.situation.room_problem`)."""
    from throwing.situation import room_problem

    why = room_problem(situation, target, spec)
    if why is not None:
        raise FieldError("target", why.removeprefix("the target "))


def search(situation: Situation, target, space="latent", backend="analytic", seed=0,
           max_updates=MAX_UPDATES, popsize=POPSIZE, generator=None, checkpoint=None,
           max_evaluations=None, restarts=0, require_valid=True, action_sigma0=None,
           action_start="centre", progress=None, spec: TaskSpec = DEFAULT_SPEC, robot="ideal", method="plan",
           deadline=None, target_role=None, planner_settings=None, archive=None):
    """One search; returns (SearchResult, space object). Loads the generator if needed.
    robot: the MuJoCo robot ('ideal' or 'servo') where backend is 'mujoco'. method: 'plan' (the room
    planner, :mod:`search.planner`: CMA-ES with clearance margins and a MuJoCo judge; the result's
    ``judged`` says whether it is clean on MuJoCo), 'cma' (CMA-ES alone, the paper) or 'gradient'
    (gradient-guided latent search, :mod:`search.gradient`; latent space only, its budget
    max_evaluations or max_updates x popsize). target_role: 'window' or 'condition' overrides the
    situation's own (:func:`with_target_role`). archive: the planner's :class:`search.archive.Archive`
    (None: the shipped seed throws)."""
    deadline, action_sigma0 = _checked_options(method, space, spec, progress, deadline, action_sigma0, generator)
    situation = Situation.of(situation)
    if situation is None:
        raise UserError("situation is required (a name, a TOML path, a dict or a Situation)")
    situation = with_target_role(situation, target_role)
    seed = _as_field("seed", check_seed, seed)  # every method's (the planner may answer before any CMA-ES run)
    for name, value in (("max_updates", max_updates), ("popsize", popsize), ("budget", max_evaluations)):
        if value is not None:
            _as_field(name, check_integer, value)
    # one number (a 0-d array is one); its range is check_target's
    target = _as_field("target", check_number, target[()] if isinstance(target, np.ndarray) and target.ndim == 0
                       else target)
    if method == "gradient" and space != "latent":
        raise FieldError("method", "gradient moves latent points: it needs space latent")
    check_room(situation, target, spec)
    sp, target = _space(space, method, target, generator, checkpoint, spec, action_sigma0, action_start)
    ev = Evaluator(situation, target, backend, spec, robot)
    if method == "gradient":
        from .gradient import gradient_search

        budget = _budget_of(max_evaluations, max_updates, popsize)
        return gradient_search(sp.generator, ev, seed=seed, max_evaluations=budget, progress=progress, spec=spec,
                               deadline=deadline), sp
    if method == "plan":
        from . import planner

        budget = _budget_of(max_evaluations, max_updates, popsize)
        check_population(popsize, max(int(restarts), 6), budget)
        return planner.plan(sp, situation, target, backend, seed=seed, budget=budget, popsize=popsize, spec=spec,
                            robot=robot, progress=progress, deadline=deadline, restarts=restarts,
                            settings=planner_settings or planner.SETTINGS, archive=archive), sp
    res = run_search(sp, ev, seed=seed, max_updates=max_updates, popsize=popsize,
                     max_evaluations=max_evaluations, restarts=restarts, require_valid=require_valid,
                     progress=progress, deadline=deadline)
    return res, sp


def _checked_options(method, space, spec, progress, deadline, action_sigma0, generator):
    """(deadline, action_sigma0) of :func:`search`, checked with its method, space, spec, progress and
    generator: UserErrors (FieldErrors for method, space and action_sigma) where one is of the wrong kind."""
    if not isinstance(method, str) or method not in METHODS:
        raise FieldError("method", f"must be {', '.join(METHODS[:-1])} or {METHODS[-1]}, got {str(method)[:60]!r}")
    if not isinstance(space, str) or space not in ("latent", "action"):
        raise FieldError("space", f"must be latent or action, got {str(space)[:60]!r}")
    if not isinstance(spec, TaskSpec):
        raise UserError(f"spec must be a TaskSpec, got {type(spec).__name__}")
    if progress is not None and not callable(progress):
        raise UserError(f"progress must be a callable taking one line (or None), got {type(progress).__name__}")
    if deadline is not None:
        deadline = check_number(deadline, "deadline (a time.perf_counter() value)")
    if action_sigma0 is not None:
        action_sigma0 = check_action_sigma(action_sigma0)
    if generator is not None and not (all(hasattr(generator, a) for a in ("latent_dim", "target_range"))
                                      and callable(getattr(generator, "generate", None))):
        raise UserError(f"generator must be a loaded generator (training.generators.load_generator: latent_dim, "
                        f"target_range, generate) or None, got {type(generator).__name__}")
    return deadline, action_sigma0


def _space(space, method, target, generator, checkpoint, spec, action_sigma0, action_start):
    """(search space, target) of :func:`search`: the generator's latent space (loaded from `checkpoint`
    where `generator` is None; the planner's lazily) or the action space; FieldError where the target is
    outside the generator's range or the task's."""
    if space == "action":
        target = check_target(target, space, None, spec)
        return ActionSpace(spec, sigma0=action_sigma0, start=action_start), target
    if generator is None:
        from training.generators import lazy_generator, load_generator

        generator = (lazy_generator if method == "plan" else load_generator)(checkpoint, device="cpu")
    target = check_target(target, space, generator, spec)
    return LatentSpace(generator, target), target


def _budget_of(max_evaluations, max_updates, popsize) -> int:
    """A search's budget in simulated motions: max_evaluations, else max_updates x popsize."""
    return int(max_evaluations) if max_evaluations is not None else int(max_updates) * int(popsize)


def other_backend_landing(theta_init, weights, backend, spec: TaskSpec = DEFAULT_SPEC, robot="ideal",
                          situation=None, with_contacts=False):
    """(name, landing_x, valid, error) of the motion(s) on the other backend.

    landing_x / valid are floats / bools for one motion, arrays for several; None with an
    error message where that backend is unavailable (not installed, model out of date).
    situation: where it has clutter and the other backend is MuJoCo, its solids are in the scene
    (the ball bounces off them; :func:`throwing.backends.get_backend`). with_contacts: return a
    5th element, MuJoCo's contacts {arm_obstacle_contacts, ball_obstacle_contact} (int / bool for
    one motion, arrays for several; 0 / False without clutter), None where the other backend is
    the analytic one or failed.
    """
    from throwing.backends import get_backend

    other = "mujoco" if backend == "analytic" else "analytic"
    try:
        r = get_backend(other, robot, situation=situation)(theta_init, weights, spec)
    except Exception as e:  # noqa: BLE001 -- verification must never lose a finished search
        out = (other, None, None, f"{e.__class__.__name__}: {e}")
        return out + (None,) if with_contacts else out
    x = np.asarray(r["landing_x"], dtype=float)
    v = np.asarray(r["valid"], dtype=bool)
    contacts = None
    if other == "mujoco":
        contacts = {"arm_obstacle_contacts": np.asarray(r["arm_obstacle_contacts"], dtype=np.int64),
                    "ball_obstacle_contact": np.asarray(r["ball_obstacle_contact"], dtype=bool)}
    if len(x) == 1:
        if contacts is not None:
            contacts = {"arm_obstacle_contacts": int(contacts["arm_obstacle_contacts"][0]),
                        "ball_obstacle_contact": bool(contacts["ball_obstacle_contact"][0])}
        out = (other, (float(x[0]) if np.isfinite(x[0]) else None), bool(v[0]), None)
    else:
        out = (other, x, v, None)
    return out + (contacts,) if with_contacts else out


def mujoco_verdict(theta_init, weights, situation: Situation, target, spec: TaskSpec = DEFAULT_SPEC,
                   robot="ideal") -> dict:
    """The physical judge: the motion(s) simulated in MuJoCo with the situation's solids as geoms.

    Returns {landing_x, valid, arm_obstacle_contacts, ball_obstacle_contact, objective, solved}
    (floats / bools / ints for one motion, arrays for several; landing_x None / NaN for no throw):
    objective is the situation's on MuJoCo's throw (its landing and release state) plus the
    contacts (:class:`Evaluator`'s ``contacts`` term: steps the arm touches a solid, plus 1 where the
    ball touches one before it lands); solved = objective 0 and a valid throw on MuJoCo -- the
    search's own rule, so with the situation's landing window (``landing_tolerance``, or the
    basket) the landing must lie in it. Raises what the backend raises (MuJoCo missing, ...).
    """
    from throwing.backends import get_backend

    th = np.ascontiguousarray(np.asarray(theta_init, dtype=np.float64).reshape(-1, spec.n_joints))
    w = np.ascontiguousarray(np.asarray(weights, dtype=np.float64).reshape(len(th), spec.n_joints, -1))
    sim = get_backend("mujoco", robot, situation=situation)(th, w, spec)
    landing = np.asarray(sim["landing_x"], dtype=float)
    with np.errstate(invalid="ignore", over="ignore"):
        total, _ = objective_mod.evaluate(th, w, situation, spec, landing_x=landing, target=float(target), sim=sim)
    arm = np.asarray(sim["arm_obstacle_contacts"], dtype=np.int64)
    ball = np.asarray(sim["ball_obstacle_contact"], dtype=bool)
    total = np.where(np.isnan(total), np.inf, total + objective_mod.contact_term(sim))
    valid = np.asarray(sim["valid"], dtype=bool)
    solved = (total <= 0) & valid
    if len(th) == 1:
        return {"landing_x": float(landing[0]) if np.isfinite(landing[0]) else None, "valid": bool(valid[0]),
                "arm_obstacle_contacts": int(arm[0]), "ball_obstacle_contact": bool(ball[0]),
                "objective": float(total[0]), "solved": bool(solved[0])}
    return {"landing_x": landing, "valid": valid, "arm_obstacle_contacts": arm, "ball_obstacle_contact": ball,
            "objective": total, "solved": solved}
