"""The room planner (``method = "plan"``, the default of ``throwing search``, ``/plan`` and the studio):
latent CMA-ES that keeps a clearance from the room's solids, and a MuJoCo judge before it answers.

The paper's latent CMA-ES (``method = "cma"``) stops at the first candidate whose analytic objective
is 0. Such a throw often grazes a solid by a millimetre or lands at the edge of the window, and
MuJoCo, whose release differs from the analytic rule by about 0.5 cm (``make compare``), then sees a
contact or a miss (docs/rooms.md, "The gap between the simulators"). The planner closes that gap:

1. **Margins.** For the first :attr:`PlannerSettings.margin_share` of the budget the search runs on
   the room with every solid grown by :attr:`PlannerSettings.margin` on each side, the ceiling
   lowered by it, a basket's walls thickened and raised by it and its inside narrowed by it, and the
   landing window narrowed by :attr:`PlannerSettings.window_margin` (:func:`margin_situation`).
   Every term of that room is at least the original's, so a throw that solves it solves the room.
   The rest of the budget searches the room itself, from the best point found (a room feasible by
   a millimetre has no throw with a centimetre to spare).
2. **The judge.** Whenever an update holds solved candidates, up to :attr:`PlannerSettings.verify`
   distinct ones (closest landing first) are simulated on MuJoCo with the room's solids as geoms
   (:func:`search.engine.mujoco_verdict`: a valid throw, no contact, the landing in the window).
   The first clean one is the answer. Candidates MuJoCo refuses rank below the rest (their MuJoCo
   objective is added to their fitness), and the search goes on.
3. **Polish.** Where every judged candidate fails narrowly, a short action-space CMA-ES on both
   simulators at once (the analytic objective plus MuJoCo's, each simulated motion counted) starts
   from the one MuJoCo likes best (:attr:`PlannerSettings.polish_budget`, at most
   :attr:`PlannerSettings.polishes` per search).

Every MuJoCo simulation of the judge and the polish counts in the budget of simulated motions, as
the search's own do. Where the budget ends with analytic solutions but none clean on MuJoCo, the
answer says so: ``solved`` (on the search backend) with ``clean_on_mujoco`` false, never the other
way round. Searched on MuJoCo itself (``backend = "mujoco"``) the search's own verdict is MuJoCo's
and no judge runs.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from throwing import fileio
from throwing.situation import Basket, Box, Situation
from throwing.spec import DEFAULT_SPEC, TaskSpec

from . import engine


@dataclass(frozen=True)
class PlannerSettings:
    """The planner's numbers (chosen on ``rooms-dev``: docs/rooms.md, "The planner")."""

    margin: float = 0.0
    """Clearance [m] kept from every solid and the ceiling in the first phase."""
    window_margin: float = 0.0
    """How much narrower [m] the landing window is on each side in the first phase."""
    min_tolerance: float = 0.005
    """The narrowed window's half-width is never below this [m]."""
    margin_share: float = 0.5
    """Share of the budget searched with the margins (the rest without)."""
    verify: int = 3
    """Distinct solved candidates of an update that the judge simulates on MuJoCo."""
    distinct: float = 0.02
    """Two motions closer than this (RMS over the 33 numbers) [rad] count as one candidate."""
    polish_budget: int = 256
    """Simulated motions of one polish (each candidate costs one analytic and one MuJoCo throw)."""
    polishes: int = 2
    """Most polishes per search."""
    polish_sigma: float = 0.01
    """The polish's step size, in units of each coordinate's range."""
    polish_popsize: int = 16
    sharpness: float = 0.0
    """In the first phase the contact margin must fall below minus this [m/s^2] within 3 samples of the
    release (:func:`release_sharpness`); 0 turns the term off."""
    warm_neighbours: int = 0
    """Screened throws nearest an action-space start whose spread sets its per-coordinate step sizes
    (:func:`warm_stds`; 0: one step size for every coordinate, the lookup baseline's)."""
    action_sigma: float = 0.05
    """Step size of an action-space attempt from an archived throw, in units of each coordinate's range
    (the lookup baseline's: the start is already a throw)."""
    restarts: int = 6
    """IPOP restarts (popsize doubled) allowed within a phase, so that a search pycma stops early
    goes on with the phase's budget."""

    def __post_init__(self):
        for name in ("margin", "window_margin", "min_tolerance", "distinct", "polish_sigma", "sharpness"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v >= 0):
                raise ValueError(f"PlannerSettings.{name} must be a finite number >= 0, got {v!r}")
        if not 0 <= self.margin_share <= 1:
            raise ValueError("PlannerSettings.margin_share must lie in [0, 1]")
        for name in ("verify", "polish_budget", "polishes", "polish_popsize", "restarts", "warm_neighbours"):
            if int(getattr(self, name)) < 0:
                raise ValueError(f"PlannerSettings.{name} must be >= 0")


SETTINGS = PlannerSettings()
#: The margins variant (``PlannerSettings(**MARGINS)``): 1 cm clearance, a window 1 cm narrower and the
#: release-sharpness term in the attempts marked with margins. Tuned against the default on rooms-dev
#: (docs/rooms.md, "Chosen on rooms-dev"): as clean on MuJoCo, 14 % more simulated motions.
MARGINS = {"margin": 0.01, "window_margin": 0.01, "sharpness": 0.5}


def fingerprint(settings: "PlannerSettings" = SETTINGS, schedule=None) -> str:
    """A short hash of the planner's settings, schedule and seed archive: part of a suite run's key,
    so a changed planner is run again instead of read from an earlier run file."""
    import hashlib
    import json

    from .archive import SEED_FILE

    body = {"settings": dataclasses.asdict(settings), "schedule": [dataclasses.asdict(a) for a in (schedule or SCHEDULE)],
            "seed_archive": hashlib.sha256(Path(SEED_FILE).read_bytes()).hexdigest()[:16]}
    return hashlib.sha256(json.dumps(body, sort_keys=True).encode()).hexdigest()[:16]


def _seed(seed: int, offset: int) -> int:
    """The seed of a planner's sub-search: `seed` moved by `offset`, inside the seeds CMA-ES takes."""
    from throwing.errors import SEED_MAX

    return (int(seed) + int(offset)) % (SEED_MAX + 1)


def margin_situation(situation: Situation, margin: float, window_margin: float, min_tolerance: float = 0.005,
                     spec: TaskSpec = DEFAULT_SPEC) -> Situation:
    """`situation` with a clearance: boxes grown by `margin` on every side, the ceiling lowered by it,
    a basket's walls thickened and raised by it (as boxes) and its inside narrowed by it, the landing
    window narrowed by `window_margin` (never below `min_tolerance`). Each term of the result is at
    least the original's for every motion, so a throw that solves it solves `situation`."""
    m = float(margin)
    boxes = [Box(b.x0 - m, b.x1 + m, b.z0 - m, b.z1 + m) for b in situation.box]
    kw = {}
    if situation.ceiling_z is not None:
        kw["ceiling_z"] = situation.ceiling_z - m
    if situation.basket is not None:
        bk, half = situation.basket, spec.basket_wall / 2
        room = bk.x1 - bk.x0 - spec.basket_wall - 2 * spec.ball_radius  # its inside's width
        shrink = min(m, max(room / 2 - 1e-3, 0.0))
        boxes += [Box(x - half - m, x + half + m, -m, bk.height + m) for x in (bk.x0, bk.x1)]
        kw["basket"] = Basket(bk.x0 + shrink, bk.x1 - shrink, bk.height + m)
    tol = situation.tolerance
    if tol is not None:
        kw["landing_tolerance"] = max(tol - float(window_margin), min(min_tolerance, tol))
    return dataclasses.replace(situation, box=tuple(boxes), **kw)


def release_sharpness(theta_init, weights, release_index, spec: TaskSpec = DEFAULT_SPEC, samples: int = 3):
    """How decisively the ball leaves the bowl: minus the largest contact margin n_e . (a_e - g) [m/s^2]
    over the `samples` sample times from the release on, (N,) (-inf where there is no release). A throw
    released while the margin barely crosses 0 is one MuJoCo's ball, which rolls and rubs, may keep a
    few milliseconds longer or leave earlier: its landing then differs by centimetres (docs/rooms.md,
    "The gap between the simulators")."""
    from throwing import kinematics, primitives

    phi, dphi, ddphi = primitives.basis(spec)
    k = np.asarray(release_index)
    out = np.full(len(k), -np.inf)
    rel = np.flatnonzero(k >= 0)
    if not len(rel):
        return out
    kk = np.minimum(k[rel, None] + np.arange(samples)[None, :], phi.shape[0] - 1)  # (M, S)
    th, w = theta_init[rel], weights[rel]
    q = th[:, :, None] + np.einsum("njk,nsk->njs", w, phi[kk])
    qd = np.einsum("njk,nsk->njs", w, dphi[kk])
    qdd = np.einsum("njk,nsk->njs", w, ddphi[kk])
    out[rel] = -kinematics.contact_margin(q, qd, qdd, spec).max(axis=1)
    return out


class SharpReleaseEvaluator(engine.Evaluator):
    """The first phase's objective: the room's terms (with margins) plus ``release``, a hinge on how
    decisively the ball leaves the bowl (:func:`release_sharpness` below `sharpness` m/s^2 costs the
    difference / 10), on the analytic backend."""

    def __init__(self, situation, target, backend="analytic", spec=DEFAULT_SPEC, robot="ideal", sharpness=0.5):
        super().__init__(situation, target, backend, spec, robot)
        self.sharpness = float(sharpness)

    def __call__(self, theta_init, weights):
        f, terms, landing, valid, vterm = super().__call__(theta_init, weights)
        s = release_sharpness(theta_init, weights, self.last_sim["release_index"], self.spec)
        term = np.where(np.isfinite(s), np.maximum(self.sharpness - s, 0.0) / 10.0, 0.0)
        return f + term, {**terms, "release": term}, landing, valid, vterm


class MujocoJudge:
    """The planner's judge (:class:`search.engine.Judgement`): MuJoCo's verdict on an update's
    solved candidates, and a polish where they fail."""

    def __init__(self, situation: Situation, target: float, settings: PlannerSettings = SETTINGS,
                 spec: TaskSpec = DEFAULT_SPEC, robot: str = "ideal", seed: int = 0):
        self.situation, self.target, self.s, self.spec, self.robot = situation, float(target), settings, spec, robot
        self.seed = int(seed)
        self.polished = 0
        self.verified = 0
        self.last: dict | None = None  # the verdicts of the last judged update

    def verdicts(self, th, w) -> dict:
        return engine.mujoco_verdict(th, w, self.situation, self.target, self.spec, self.robot)

    def _distinct(self, th, w, order):
        from throwing.fileio import flatten

        x = flatten(th[order], w[order])
        chosen, owner = [], np.zeros(len(order), dtype=np.int64)
        for k in range(len(order)):
            d = [np.sqrt(np.mean((x[k] - x[c]) ** 2)) for c in chosen]
            if d and min(d) < self.s.distinct:
                owner[k] = int(np.argmin(d))
                continue
            if len(chosen) < self.s.verify:
                owner[k] = len(chosen)
                chosen.append(k)
            else:
                owner[k] = -1
        return chosen, owner

    def __call__(self, th, w, landing, order, remaining=None):
        n = len(th)
        penalty = np.zeros(n)
        remaining = np.inf if remaining is None else int(remaining)
        chosen, owner = self._distinct(th, w, order)
        chosen = chosen[:max(int(min(len(chosen), remaining)), 0)]
        if not chosen:
            return engine.Judgement(None, penalty, 0, {"verified": 0})
        rows = order[chosen]
        v = self.verdicts(th[rows], w[rows])
        v = {k: np.atleast_1d(val) for k, val in v.items()}
        spent = len(rows)
        self.verified += len(rows)
        clean = np.flatnonzero(np.asarray(v["solved"], dtype=bool))
        if len(clean):
            j = int(rows[clean[0]])
            info = self._info(v, int(clean[0]), polished=False)
            return engine.Judgement({"th": th[j:j + 1].copy(), "w": w[j:j + 1].copy()}, penalty, spent, info)
        obj = np.where(np.isfinite(v["objective"]), v["objective"], 10.0)
        pen = obj + np.where(np.asarray(v["valid"], dtype=bool), 0.0, 1.0) + 0.01
        for k, i in enumerate(order):
            if owner[k] >= 0 and owner[k] < len(rows):
                penalty[i] = pen[owner[k]]
        self.last = {"verdicts": v, "rows": rows}
        best = int(np.argmin(pen))
        info = self._info(v, best, polished=False)
        left = remaining - spent
        if self.polished < self.s.polishes and left >= 2 * self.s.polish_popsize and self.s.polish_budget > 0:
            self.polished += 1
            j = int(rows[best])
            got, used = self.polish(th[j:j + 1], w[j:j + 1], int(min(self.s.polish_budget, left)))
            spent += used
            if got is not None:
                return engine.Judgement({"th": got[0], "w": got[1]}, penalty, spent, got[2])
        return engine.Judgement(None, penalty, spent, info)

    def _info(self, v, k, polished) -> dict:
        landing = v["landing_x"][k]
        return {"clean_on_mujoco": bool(v["solved"][k]), "polished": polished,
                "mujoco": {"landing_x": None if landing is None or not np.isfinite(float(landing)) else float(landing),
                           "valid": bool(v["valid"][k]), "arm_obstacle_contacts": int(v["arm_obstacle_contacts"][k]),
                           "ball_obstacle_contact": bool(v["ball_obstacle_contact"][k]),
                           "objective": float(v["objective"][k]) if np.isfinite(v["objective"][k]) else None,
                           "solved": bool(v["solved"][k])}}

    def polish(self, th, w, budget):
        """Action-space CMA-ES on both simulators from (th, w); ((th, w, info) or None, evaluations)."""
        ev = BothEvaluator(self.situation, self.target, self.spec, self.robot)
        sp = engine.ActionSpace(self.spec, sigma0=self.s.polish_sigma, start="centre")
        sp.evaluation_cost = 2
        res = engine.run_search(sp, ev, seed=_seed(self.seed, 17 * self.polished), max_evaluations=budget,
                                max_updates=budget, popsize=self.s.polish_popsize, x0=sp.encode(th, w)[0])
        if not res.solved:
            return None, res.evaluations
        v = {k: np.atleast_1d(val) for k, val in self.verdicts(res.theta_init, res.weights).items()}
        if not bool(v["solved"][0]):  # the polish's own MuJoCo throw and this one are the same; belt and braces
            return None, res.evaluations
        return (res.theta_init, res.weights, self._info(v, 0, polished=True)), res.evaluations


class BothEvaluator(engine.Evaluator):
    """The polish's objective: the room's on the analytic backend plus its on MuJoCo (contacts
    included), valid only where the throw is valid on both."""

    def __init__(self, situation, target, spec=DEFAULT_SPEC, robot="ideal"):
        super().__init__(situation, target, "analytic", spec)
        self.mujoco = engine.Evaluator(situation, target, "mujoco", spec, robot)

    def __call__(self, theta_init, weights):
        f, terms, landing, valid, vterm = super().__call__(theta_init, weights)
        fm, _, landing_m, valid_m, vterm_m = self.mujoco(theta_init, weights)
        terms = {**terms, "mujoco": np.where(np.isfinite(fm), fm, np.inf)}
        return f + fm, terms, landing, valid & valid_m, vterm + vterm_m


def latent_codes(generator, motions, target):
    """y (M, d) whose z = tanh(y) the generator maps (nearly) onto `motions` (M, 33) at `target`: the
    flow's forward transform, then z = erf(e / (T sqrt 2)); a generator on a flow (the surrogate and
    corrector families) through its base flow, whose throws its layers only move onto the target.
    None where the generator is no flow."""
    import math

    import torch

    flow_gen = generator
    while getattr(flow_gen, "family", None) != "flow" and getattr(flow_gen, "base", None) is not None:
        flow_gen = flow_gen.base
    model = getattr(flow_gen, "model", None)
    if getattr(flow_gen, "family", None) != "flow" or model is None:
        return None
    with torch.no_grad():
        x = torch.as_tensor(np.asarray(motions, dtype=np.float64), dtype=torch.float32)
        c = model.condition(torch.full((len(x),), float(target)))
        e = model.flow(c).transform((x - model.mean) / model.std)
        z = torch.erf(e / (flow_gen.temperature * math.sqrt(2.0))).double().numpy()
    return np.arctanh(np.clip(z, -1 + 1e-6, 1 - 1e-6))


@dataclass(frozen=True)
class Attempt:
    """One CMA-ES run of the planner's schedule: its space (``action`` or ``latent``, the generator's),
    which screened throw it starts from (0: the best distinct one, 1: the next; -1: no throw, the
    space's own start: the centre of the limits, or y = 0 as in the paper; a latent start from a throw
    is its latent code where the generator is a flow, else y = 0), whether the room has its margins,
    and its share of the budget (what an earlier attempt leaves is added to the next)."""

    space: str
    start: int = 0
    margins: bool = True
    share: float = 0.25


#: The default schedule (chosen on rooms-dev: docs/rooms.md, "The planner").
SCHEDULE = (Attempt("latent", -1, True, 0.3), Attempt("action", 0, True, 0.2), Attempt("latent", 0, False, 0.2),
            Attempt("action", 1, False, 0.15), Attempt("latent", -1, False, 0.15))


def warm_stds(space, motions, x0, settings: "PlannerSettings", spec: TaskSpec = DEFAULT_SPEC):
    """Per-coordinate factors of an action-space warm start's step size (WS-CMA-ES's moment matching,
    Nomura et al. 2021, on the diagonal: pycma takes per-coordinate initial stds): the spread of the
    :attr:`PlannerSettings.warm_neighbours` screened throws nearest the start `x0` (in the space's
    scaled coordinates), relative to the step size, between 1/4 and 4; None where off or too few."""
    k = int(settings.warm_neighbours)
    if k < 2 or len(motions) < k:
        return None
    th, w = fileio.unflatten(np.asarray(motions), spec)
    u = space.encode(np.ascontiguousarray(th), np.ascontiguousarray(w))
    near = u[np.argsort(((u - x0) ** 2).sum(1), kind="stable")[:k]]
    spread = np.sqrt(((near - x0) ** 2).mean(0) + settings.action_sigma ** 2)  # alpha^2 I + the neighbours' moments
    return np.clip(spread / settings.action_sigma, 0.25, 4.0)


def options_of(text: str):
    """(PlannerSettings, schedule) of a suite method's ``options`` JSON text (empty: the defaults)."""
    import json

    if not text:
        return SETTINGS, SCHEDULE
    d = json.loads(text)
    settings = PlannerSettings(**d.get("settings", {}))
    schedule = tuple(Attempt(*a) for a in d["schedule"]) if "schedule" in d else SCHEDULE
    return settings, schedule


def _distinct(motions, k, distinct):
    """Indices of up to k rows of `motions`, in order, each at least `distinct` (RMS) from the earlier ones."""
    out = []
    for i in range(len(motions)):
        if all(np.sqrt(np.mean((motions[i] - motions[j]) ** 2)) >= distinct for j in out):
            out.append(i)
            if len(out) == k:
                break
    return out


def plan(space, situation: Situation, target, backend="analytic", seed=0, budget=engine.MAX_UPDATES * engine.POPSIZE,
         popsize=engine.POPSIZE, settings: PlannerSettings = SETTINGS, spec: TaskSpec = DEFAULT_SPEC, robot="ideal",
         progress=None, deadline=None, restarts=0, archive=None, schedule=None):
    """The planner; returns a :class:`search.engine.SearchResult` whose ``judged`` holds
    ``clean_on_mujoco``, ``mujoco`` (the verdict of the returned motion), ``polished``, ``attempt``,
    ``margin`` and ``source``; its objective and terms are the room's own (without the margins).

    space: the :class:`search.engine.LatentSpace` of the generator, or an ActionSpace (then every
    attempt searches the action space). archive: a :class:`search.archive.Archive` (None: the seed
    throws, loaded once per process)."""
    from . import archive as archive_mod

    budget = int(budget)
    judge = MujocoJudge(situation, target, settings, spec, robot, seed) if backend == "analytic" else None
    true_ev = engine.Evaluator(situation, target, backend, spec, robot)
    arch = archive if archive is not None else archive_mod.default(spec)
    idx, f, vt = arch.screen(situation, target)
    room = _Room(space, situation, target, backend, robot, arch.motions[idx], f, settings, spec, judge, true_ev)
    # 1. Archived throws that already solve the room: MuJoCo judges the best few distinct ones.
    answer, spent = room.archive_answer(np.flatnonzero((f <= 0) & (vt <= 0)), budget)
    if answer is not None:
        return answer
    # 2. The schedule of warm-started CMA-ES runs.
    room.prepare_starts()
    used = []
    carry = 0
    schedule = SCHEDULE if schedule is None else schedule
    for k, att in enumerate(schedule):
        left = budget - spent
        share = left if k == len(schedule) - 1 else min(left, int(budget * att.share) + carry)
        sp, x0, stds = room.attempt_start(att)
        if share < int(getattr(sp, "evaluation_cost", 1)) * popsize:
            carry = share
            continue
        r = engine.run_search(sp, room.m_ev if att.margins else true_ev, seed=_seed(seed, 101 * k),
                              max_evaluations=share, max_updates=share, popsize=popsize, progress=progress,
                              deadline=deadline, judge=judge, x0=x0, stds=stds,
                              restarts=max(int(restarts), settings.restarts))
        used.append((k, att, r))
        spent += r.evaluations
        carry = share - r.evaluations
        if room.clean(r) or r.stop_reason == "time limit":
            break
    if not used:  # the budget holds not even one population: the best screened archived throw
        best = room.best_screened(spent)
        if best is not None:
            return best
        return engine.run_search(space, true_ev, seed=seed, max_evaluations=budget, popsize=popsize)
    return room.answer_of(used, spent)


class _Room:
    """What :func:`plan`'s steps share: the room's screened archive throws (motions (M, 33) and their
    objectives f), the starts drawn from them, the judge and the room's evaluators."""

    def __init__(self, space, situation: Situation, target, backend, robot, motions, f, settings: PlannerSettings,
                 spec: TaskSpec, judge, true_ev):
        self.space, self.situation, self.target, self.backend, self.robot = space, situation, target, backend, robot
        self.motions, self.f, self.settings, self.spec = motions, f, settings, spec
        self.judge, self.true_ev = judge, true_ev
        self.latent_ok = isinstance(space, engine.LatentSpace)
        self.starts, self.codes, self.m_ev = [], None, None  # :meth:`prepare_starts`

    def archive_answer(self, sol, budget):
        """(the answer or None, simulated motions spent) of the archived throws `sol` that solve the room:
        the judge's pick among them (none where searched on MuJoCo: the backend's verdict is the judge's)."""
        if not (len(sol) and budget >= 1):
            return None, 0
        th, w = fileio.unflatten(self.motions[sol], self.spec)
        th, w = np.ascontiguousarray(th), np.ascontiguousarray(w)
        landing = self.true_ev(th, w)[2]
        if self.judge is None:
            return None, 0
        order = np.argsort(np.abs(np.where(np.isfinite(landing), landing, np.inf) - self.target), kind="stable")
        verdict = self.judge(th, w, landing, order, budget)
        if verdict.accepted is None:
            return None, verdict.evaluations
        return _answer(verdict.accepted["th"], verdict.accepted["w"], self.true_ev, verdict.info, verdict.evaluations,
                       0, "archive", self.settings, self.judge, seconds=0.0, source="archive"), verdict.evaluations

    def best_screened(self, spent):
        """The answer of a budget below one population: the screened archived throw of the lowest
        objective, simulated once on the search backend (None where none was screened finite)."""
        finite = np.flatnonzero(np.isfinite(self.f))
        if not len(finite):
            return None
        th, w = fileio.unflatten(self.motions[finite[np.argmin(self.f[finite])]][None], self.spec)
        return _answer(np.ascontiguousarray(th), np.ascontiguousarray(w), self.true_ev, {}, spent + 1, 0, "archive",
                       self.settings, self.judge, seconds=0.0, source="archive")

    def prepare_starts(self):
        """The schedule's starts (distinct screened throws, and their latent codes where the space is a
        flow's) and the evaluator of the room with margins."""
        s, target, backend, spec, robot = self.settings, self.target, self.backend, self.spec, self.robot
        self.starts = _distinct(self.motions[np.isfinite(self.f)], 4, s.distinct)
        self.codes = (latent_codes(self.space.generator, self.motions[self.starts], target)
                      if self.latent_ok and self.starts else None)
        m_sit = margin_situation(self.situation, s.margin, s.window_margin, s.min_tolerance, spec)
        self.m_ev = (SharpReleaseEvaluator(m_sit, target, backend, spec, robot, s.sharpness)
                     if s.sharpness > 0 and backend == "analytic" else engine.Evaluator(m_sit, target, backend, spec, robot))

    def attempt_start(self, att: Attempt):
        """(space, x0, stds) of attempt `att`: the latent space from a throw's code (or y = 0), or the action
        space from a screened throw (its neighbours' spread the step sizes) or from the centre."""
        if att.space != "action" and self.latent_ok:
            x0 = self.codes[att.start] if self.codes is not None and 0 <= att.start < len(self.codes) else None
            return self.space, x0, None
        sp = engine.ActionSpace(self.spec, sigma0=self.settings.action_sigma, start="centre")
        if not (att.space == "action" and 0 <= att.start < len(self.starts)):  # no throw: the space's own start
            return engine.ActionSpace(self.spec, start="centre"), None, None
        i = self.starts[att.start]
        x0 = sp.encode(*fileio.unflatten(self.motions[i:i + 1], self.spec))[0]
        return sp, x0, warm_stds(sp, self.motions[np.isfinite(self.f)], x0, self.settings, self.spec)

    def clean(self, r) -> bool:
        """Whether run `r` solved the room, clean on MuJoCo where a judge runs."""
        return r.solved and (self.judge is None or (r.judged or {}).get("clean_on_mujoco"))

    def source(self, att: Attempt) -> str:
        """Where attempt `att` started, in words."""
        from_throw = att.start >= 0 and ((att.space == "action" and att.start < len(self.starts)) or (
            att.space == "latent" and self.codes is not None and att.start < len(self.codes)))
        return f"{att.space} from " + ("an archived throw" if from_throw else "its centre")

    def answer_of(self, used, spent):
        """The planner's answer after the attempts `used` ((k, attempt, result) each): the first clean
        one's motion, else the first solved one's, else the last one's."""
        clean = [u for u in used if self.clean(u[2])]
        k, att, r = clean[0] if clean else next((u for u in used if u[2].solved), used[-1])
        judged = dict(r.judged or {})
        if self.judge is not None and "mujoco" not in judged:  # never judged (not solved): the verdict, for the record
            v = {key: np.atleast_1d(val) for key, val in self.judge.verdicts(r.theta_init, r.weights).items()}
            judged = self.judge._info(v, 0, polished=False)
        if self.backend == "mujoco":
            judged = {"clean_on_mujoco": bool(r.solved), "polished": False}
        history = {key: np.concatenate([u[2].history.get(key, np.zeros(0)) for u in used]) for key in HISTORY_KEYS}
        return _answer(r.theta_init, r.weights, self.true_ev, judged, spent, sum(u[2].updates for u in used),
                       f"attempt {k}", self.settings, self.judge, seconds=sum(u[2].seconds for u in used),
                       source=self.source(att), margins=att.margins, base=r, history=history)


def _answer(th, w, true_ev, judged, spent, updates, attempt, settings, judge, seconds, source, margins=False, base=None,
            history=None):
    """The planner's SearchResult of motion (th, w): the room's own objective and terms."""
    f, terms, landing, valid, _ = true_ev(th, w)
    solved = bool(np.isfinite(f[0]) and f[0] <= 0 and valid[0])
    judged = dict(judged or {})
    judged.update(attempt=attempt, source=source, margin=settings.margin if margins else 0.0,
                  verified=judge.verified if judge else 0, polishes=judge.polished if judge else 0)
    kw = dict(solved=solved, objective=float(f[0]), terms={k: float(v[0]) for k, v in terms.items()},
              theta_init=th, weights=w, landing_x=float(landing[0]), valid=bool(valid[0]), evaluations=int(spent),
              updates=int(updates), seconds=float(seconds), judged=judged,
              history=history if history is not None else {k: np.zeros(0) for k in HISTORY_KEYS})
    if base is None:
        return engine.SearchResult(extra={}, seconds_to_solve=0.0 if solved else None, updates_to_solve=0 if solved
                                   else None, restarts=0, stop_reason="solved" if solved else "archive", **kw)
    return dataclasses.replace(base, **kw, seconds_to_solve=base.seconds_to_solve if solved else None,
                               updates_to_solve=updates if solved else None)


#: The per-update history of a search (:func:`search.engine.run_search`'s), concatenated over attempts.
HISTORY_KEYS = engine.HISTORY_KEYS
