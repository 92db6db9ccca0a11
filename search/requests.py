"""The search as one typed request: :class:`SearchRequest` (``throwing search`` and the planning
service's ``POST /plan`` both come from it; see :mod:`throwing.contract`).

:func:`run` executes a checked request: the search, the check on the other backend, the summary.
The command line prints and saves what it returns; the service answers with it. Same request,
same seed: the same motion, whichever way it came.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from throwing.contract import Request, backend_param, param, robot_param
from throwing.errors import COUNT_MAX, MAX_REFINE_STEPS, MAX_RESTARTS, MAX_TEMPERATURE, SEED_MAX
from throwing.situation import TARGET_ROLES

from . import engine

SPACES = ("latent", "action")
METHODS = ("plan", "cma", "gradient")


@dataclass(frozen=True)
class SearchRequest(Request):
    """One search for a motion that satisfies a situation and lands on a target."""

    situation: object = param(None, "the situation: a built-in or battery name, a TOML path (command line "
                                    "only), a dict of the TOML keys, or a Situation", "any",
                              metavar="NAME|PATH.toml")
    target: float | None = param(None, "landing target [m] (required, except for a situation with a basket: "
                                       "its centre)", "float", optional=True)
    space: str = param("latent", "where CMA-ES searches: latent (the generator's z, the paper) or action "
                                 "(the 33 numbers of a motion)", "choice", choices=SPACES)
    method: str = param("plan", "plan: the room planner (CMA-ES with a clearance from the solids, every "
                                "solution judged on MuJoCo before it is answered, a short polish on both simulators "
                                "where MuJoCo refuses; docs/rooms.md); cma: the paper's CMA-ES alone; gradient: "
                                "gradient-guided latent search (beyond the paper: latent points moved by Adam "
                                "through the generator, the differentiable simulator and the situation's terms; "
                                "latent space only)", "choice", choices=METHODS)
    target_role: str | None = param(None, "window: the landing must lie within the situation's landing_tolerance "
                                          "(3 cm by default) of the target, or inside its basket; condition: the "
                                          "paper's literal objective, the target only conditions the generator "
                                          "(default: the situation's own target_role)", "choice",
                                    choices=TARGET_ROLES, optional=True)
    backend: str = backend_param(doc="where throws are simulated")
    robot: str = robot_param()
    seed: int = param(0, "seed of the search", "int", lo=0, hi=SEED_MAX)
    max_updates: int = param(engine.MAX_UPDATES, "budget in CMA-ES updates", "int", lo=1, hi=COUNT_MAX)
    budget: int | None = param(None, "budget in simulated motions (default max_updates x popsize)", "int",
                               lo=1, hi=COUNT_MAX, optional=True, flag="--max-evaluations",
                               metavar="N")
    popsize: int = param(engine.POPSIZE, "candidates per update", "int", lo=engine.MIN_POPSIZE, hi=COUNT_MAX)
    restarts: int = param(0, "IPOP restarts (popsize doubled) when CMA-ES stops early", "int", lo=0,
                          hi=MAX_RESTARTS)
    action_start: str = param("centre", "method cma in the action space only: centre (centre of the limits, zero weights, "
                                        "coordinates scaled by their ranges) or zero (raw x0 = 0, sigma 0.4 rad)",
                              "choice", choices=("centre", "zero"))
    action_sigma: float | None = param(None, f"method cma in the action space only: initial sigma, "
                                             f"{engine.MIN_ACTION_SIGMA:g}-{engine.MAX_ACTION_SIGMA:g} "
                                             f"(default {engine.ACTION_SIGMA0} of each range; 0.4 rad with "
                                             "action_start zero)", "float", lo=engine.MIN_ACTION_SIGMA,
                                       hi=engine.MAX_ACTION_SIGMA, optional=True)
    require_valid: bool = param(True, "count objective 0 as solved only for a valid throw (off: the paper's "
                                      "literal rule)", "bool")
    verify: bool = param(True, "re-simulate the found motion on the other backend (and, in clutter, count "
                               "MuJoCo's contacts)", "bool")
    checkpoint: str | None = param(None, "generator: a shipped name or (command line only) a RUN_DIR; "
                                         "default: the default generator", "str", optional=True)
    temperature: float | None = param(None, "flow only: scale of the base sample instead of the checkpoint's own",
                                      "float", lo=0, lo_open=True, hi=MAX_TEMPERATURE, optional=True)
    refine_steps: int = param(engine.DEFAULT_REFINE_STEPS, "beyond the paper: Gauss-Newton steps that move each "
                                                           "generated motion onto its target landing (0 = the paper)",
                              "int", lo=0, hi=MAX_REFINE_STEPS)

    def check(self):
        if self.situation is None:
            self.fail("situation", "is required")
        if self.method == "gradient" and self.space != "latent":
            self.fail("method", "gradient moves latent points: it needs space latent")
        if self.method != "cma" and self.action_sigma is not None:
            self.fail("action_sigma", "applies to method cma (the planner sets its own steps)")
        if self.method != "cma" and self.action_start != "centre":
            self.fail("action_start", "applies to method cma (the planner chooses its own starts)")
        if self.space != "action":
            for name, unset in (("action_sigma", None), ("action_start", "centre")):
                if getattr(self, name) != unset:
                    self.fail(name, "applies to the action space only (`space` action)")
        if self.space != "latent":
            for name in ("checkpoint", "temperature"):
                if getattr(self, name) is not None:
                    self.fail(name, "applies to the latent space only")
        # its largest population fits in memory: before any work (the generator's load included)
        engine.check_population(self.popsize, self.restarts, self.budget or self.max_updates * self.popsize)


def summary_of(res, situation, target, args_like, other):
    """The JSON summary of one search. `other`: :func:`search.engine.other_backend_landing`'s
    (name, landing_x, valid, error[, contacts]); with the contacts (MuJoCo's, of a situation with
    clutter) they are in ``contacts_mujoco`` (None where not simulated)."""
    other_name, other_x, other_valid, other_error = other[:4]
    contacts = other[4] if len(other) > 4 else None
    err = None if not np.isfinite(res.landing_x) else abs(res.landing_x - target)
    out = {
        "solved": res.solved,
        "objective": res.objective if np.isfinite(res.objective) else None,
        "terms": res.terms,
        "updates": res.updates,
        "evaluations": res.evaluations,
        "seconds": res.seconds,
        "seconds_to_solve": res.seconds_to_solve,
        "updates_to_solve": res.updates_to_solve,
        "stop_reason": res.stop_reason,
        "restarts": res.restarts,
        "space": args_like["space"],
        "backend": args_like["backend"],
        "robot": args_like.get("robot", "ideal"),
        "situation": situation.name,
        "target": target,
        "target_role": situation.target_role,
        "window": situation.window_dict(target),
        "seed": args_like["seed"],
        "popsize": args_like["popsize"],
        "max_updates": args_like["max_updates"],
        "landing_x": res.landing_x if np.isfinite(res.landing_x) else None,
        "landing_error": err,
        "landing_error_rel": None if err is None else err / target,
        "valid": res.valid,
        "landing_x_first_solved": res.landing_x_first_solved,
        "other_backend": other_name,
        "landing_x_other_backend": other_x,
        "valid_other_backend": other_valid,
        "other_backend_error": other_error,
        "contacts_mujoco": contacts,
        "landing_x_" + args_like["backend"]: res.landing_x if np.isfinite(res.landing_x) else None,
    }
    if other_name is not None:
        out["landing_x_" + other_name] = other_x
    return out


def situation_of(value):
    """A Situation of a request's ``situation`` (a name, a TOML path, a dict of its keys or a
    Situation); FieldError naming ``situation`` where it is bad."""
    from throwing.contract import FieldError
    from throwing.errors import UserError
    from throwing.situation import Situation, load

    try:
        return load(value) if isinstance(value, str) else Situation.of(value)
    except FieldError:
        raise
    except UserError as e:
        raise FieldError("situation", str(e)) from None


def resolve_target(req: SearchRequest, situation) -> float:
    if req.target is not None:
        return float(req.target)
    if situation.default_target is None:
        req.fail("target", "is required (only a situation with a basket has a default: its centre)")
    return float(situation.default_target)


def run(req: SearchRequest, situation, target: float, generator=None, progress=None, deadline=None, archive=None):
    """Search, then verify; returns (SearchResult, summary dict). `generator`: the loaded generator of
    a latent search (the caller loads it once; the service keeps it).

    The summary's ``clean_on_mujoco`` is MuJoCo's verdict on the returned motion with the room's
    solids as geoms (a valid throw, no contact, the landing in the window): the planner's judge
    gives it; for the other methods it is simulated here where ``verify`` is on (None where not
    judged)."""
    from .engine import with_target_role

    situation = with_target_role(situation, req.target_role)
    res, _ = engine.search(situation, target, space=req.space, backend=req.backend, seed=req.seed,
                           max_updates=req.max_updates, popsize=req.popsize, generator=generator,
                           max_evaluations=req.budget, restarts=req.restarts, require_valid=req.require_valid,
                           action_start=req.action_start, action_sigma0=req.action_sigma, progress=progress,
                           robot=req.robot, method=req.method, deadline=deadline, archive=archive)
    judged = res.judged if req.method == "plan" else None
    verdict = (judged or {}).get("mujoco")
    if req.backend == "analytic" and verdict is None and req.verify:
        try:
            v = engine.mujoco_verdict(res.theta_init, res.weights, situation, target, robot=req.robot)
            verdict = {k: (None if isinstance(x, float) and not np.isfinite(x) else x) for k, x in v.items()}
        except Exception as e:  # noqa: BLE001 -- verification must never lose a finished search
            verdict = {"error": f"{e.__class__.__name__}: {e}"}
    if req.backend == "analytic":
        other = ("mujoco", None, None, "skipped (verify off)", None) if verdict is None else (
            "mujoco", verdict.get("landing_x"), verdict.get("valid"), verdict.get("error"),
            None if "error" in verdict else {k: verdict[k] for k in ("arm_obstacle_contacts", "ball_obstacle_contact")})
    elif req.verify:
        other = engine.other_backend_landing(res.theta_init, res.weights, req.backend, robot=req.robot,
                                             situation=situation, with_contacts=True)
        if situation.has_clutter:  # the search ran on MuJoCo: its contacts are the judge's
            try:
                v = engine.mujoco_verdict(res.theta_init, res.weights, situation, target, robot=req.robot)
                other = other[:4] + ({k: v[k] for k in ("arm_obstacle_contacts", "ball_obstacle_contact")},)
            except Exception:  # noqa: BLE001 -- verification must never lose a finished search
                pass
    else:
        other = ("analytic", None, None, "skipped (verify off)", None)
    like = {"space": req.space, "backend": req.backend, "robot": req.robot, "seed": req.seed,
            "popsize": req.popsize, "max_updates": req.max_updates}
    summary = summary_of(res, situation, target, like, other)
    summary["method"] = req.method
    if req.backend == "mujoco":
        clean = bool(res.solved)
    elif verdict is None or "error" in verdict:
        clean = None
    else:
        clean = bool(verdict.get("solved"))
    summary["clean_on_mujoco"] = clean
    summary["mujoco"] = verdict if req.backend == "analytic" else None
    summary["verdict"] = verdict_text(res.solved, clean, req.backend)
    if judged is not None:
        summary["planner"] = {k: judged.get(k) for k in ("attempt", "source", "margin", "polished", "verified",
                                                         "polishes")}
    if generator is not None:
        summary.update(generator=generator.name, family=generator.family, refine_steps=generator.refine_steps)
    return res, summary


def verdict_text(solved: bool, clean, backend="analytic") -> str:
    """The answer in words: never "solved" for a plan MuJoCo refuses without saying so."""
    if not solved:
        return "not solved"
    if backend == "mujoco":
        return "solved on MuJoCo"
    if clean is None:
        return "solved on analytic (not judged on MuJoCo)"
    return "solved, clean on MuJoCo" if clean else "solved on analytic, not clean on MuJoCo"


def save_motion(path, res, situation, target, summary, space):
    """Write a search's found motion, its history and summary to one .npz (atomically)."""
    from throwing import fileio
    from throwing.spec import DEFAULT_SPEC

    h = {f"history_{k}": v for k, v in res.history.items()}
    extra = {k: v[None] for k, v in res.extra.items()}
    fileio.save_npz(path, meta={"situation": situation.to_dict(), "target": target, "summary": summary,
                                "spec": DEFAULT_SPEC.to_dict(), "space": space},
                    theta_init=res.theta_init, weights=res.weights, target=np.array([target]),
                    landing_x=np.array([res.landing_x]), objective=np.array([res.objective]),
                    solved=np.array([res.solved]), **extra, **h)
