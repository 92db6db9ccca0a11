"""`throwing situations` and `throwing search`.

Exit status of `search`: 0 solved, 1 budget spent without a solution (the best motion is
still written), 2 bad input (one line on stderr, nothing written).
"""

from __future__ import annotations

import dataclasses
import sys

import numpy as np

from throwing import fileio
from throwing.errors import (MAX_RESTARTS, COUNT_MAX, UserError, finite_float, integer, positive_float, positive_int,
                             refine_steps_arg, seed_arg)
from throwing.spec import DEFAULT_SPEC

from . import engine, situations


def cmd_situations(args):
    rows = []
    battery = situations.battery_names()
    clutter = situations.clutter_names()
    for name in situations.builtin_names() + battery + clutter:
        s = situations.load(name)
        keys = {k: v for k, v in s.to_dict().items() if k not in ("name", "description") and v is not None}
        rows.append({"name": name, "description": s.description, "keys": keys, "battery": name in battery,
                     "clutter": name in clutter,
                     "path": str(situations.BUILTIN_DIR / f"{name}.toml")})
    if args.json:
        print(fileio.json_text(rows))
        return
    for r in rows:
        tag = " [coverage battery]" if r["battery"] else (" [clutter battery]" if r["clutter"] else "")
        print(f"{r['name']}{tag}: {r['description']}")
        print("    " + ", ".join(f"{k} = {v}" for k, v in r["keys"].items()))
    print("Use --situation NAME or --situation PATH.toml (keys: "
          + ", ".join(f.name for f in dataclasses.fields(situations.Situation)) + ").")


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
        "target_role": ", ".join(filter(None, [
            "generator condition" if args_like["space"] == "latent" else None,
            "landing_tolerance term" if situation.landing_tolerance is not None else None])) or "none (reported only)",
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


def save_motion(path, res, situation, target, summary, space):
    h = {f"history_{k}": v for k, v in res.history.items()}
    extra = {k: v[None] for k, v in res.extra.items()}
    fileio.save_npz(path, meta={"situation": situation.to_dict(), "target": target, "summary": summary,
                                "spec": DEFAULT_SPEC.to_dict(), "space": space},
                    theta_init=res.theta_init, weights=res.weights, target=np.array([target]),
                    landing_x=np.array([res.landing_x]), objective=np.array([res.objective]),
                    solved=np.array([res.solved]), **extra, **h)


def cmd_search(args):
    situation = situations.load(args.situation)  # bad file -> exit 2 before any work
    if args.seed < 0:
        raise UserError(f"--seed must be >= 0, got {args.seed}")
    if args.space not in ("latent", "action"):
        raise UserError(f"unknown --space '{args.space}' (choose latent or action)")
    from throwing.backends import get_backend

    try:
        get_backend(args.backend, args.robot)
    except ImportError as e:
        raise UserError(f"backend '{args.backend}' is not available ({e})") from None
    inputs = [situations.path_of(args.situation), args.checkpoint]
    if args.out is not None:
        fileio.check_output(args.out, inputs=inputs, what="--out")
    if args.plot:
        if not str(args.plot).lower().endswith(".png"):
            raise UserError(f"--plot {args.plot} must end in .png (the convergence curve is a PNG)")
        fileio.check_output(args.plot, inputs=inputs + [args.out], what="--plot")
    engine.check_population(args.popsize, args.restarts, args.max_evaluations or args.max_updates * args.popsize)
    if args.target is None:
        if situation.default_target is None:
            raise UserError("--target is required (only a situation with a basket has a default: its centre)")
        args.target = situation.default_target
    if not np.isfinite(args.target):
        raise UserError(f"--target must be finite, got {args.target}")
    if args.method == "gradient" and args.space != "latent":
        raise UserError("--method gradient moves latent points: it needs --space latent")
    gen = None
    if args.space == "latent":
        from training.generators import load_generator

        gen = load_generator(args.checkpoint, device="cpu", refine_steps=args.refine_steps,
                             temperature=args.temperature)
    elif args.checkpoint is not None:
        raise UserError("--checkpoint applies to --space latent only")
    progress = None if args.quiet else (lambda line: print(line, file=sys.stderr, flush=True))
    res, _ = engine.search(situation, args.target, space=args.space, backend=args.backend, seed=args.seed,
                           max_updates=args.max_updates, popsize=args.popsize, generator=gen,
                           max_evaluations=args.max_evaluations, restarts=args.restarts,
                           require_valid=not args.no_require_valid, action_start=args.action_start,
                           action_sigma0=args.action_sigma, progress=progress, robot=args.robot,
                           method=args.method)
    other = (engine.other_backend_landing(res.theta_init, res.weights, args.backend, robot=args.robot,
                                          situation=situation, with_contacts=True)
             if not args.no_verify
             else ("mujoco" if args.backend == "analytic" else "analytic", None, None, "skipped (--no-verify)", None))
    if situation.has_clutter and args.backend == "mujoco" and not args.no_verify:
        # The search ran on MuJoCo: its contacts are the judge's (the other backend has none).
        try:
            v = engine.mujoco_verdict(res.theta_init, res.weights, situation, args.target, robot=args.robot)
            other = other[:4] + ({k: v[k] for k in ("arm_obstacle_contacts", "ball_obstacle_contact")},)
        except Exception:  # noqa: BLE001 -- verification must never lose a finished search
            pass
    summary = summary_of(res, situation, args.target, vars(args), other)
    if gen is not None:
        summary.update(generator=gen.name, family=gen.family, refine_steps=gen.refine_steps)
    if args.out is not None:
        summary["out"] = str(args.out)
        save_motion(args.out, res, situation, args.target, summary, args.space)
    if args.plot:
        from . import plots

        plots.convergence([res.history], [f"{args.space} seed {args.seed}"], args.plot,
                          title=f"{situation.name}, target {args.target} m")
        summary["plot"] = str(args.plot)
    if args.json:
        print(fileio.json_text(summary))
    else:
        state = "solved" if res.solved else f"NOT solved ({res.stop_reason})"
        lx = "no throw" if summary["landing_x"] is None else f"{res.landing_x:.3f} m"
        ox = "n/a" if other[1] is None else f"{other[1]:.3f} m"
        c = summary["contacts_mujoco"]
        touch = ("" if c is None or not situation.has_clutter else
                 f"; {c['arm_obstacle_contacts'] + int(c['ball_obstacle_contact'])} contacts on mujoco"
                 + (f" (arm {c['arm_obstacle_contacts']} steps, ball {'yes' if c['ball_obstacle_contact'] else 'no'})"
                    if c["arm_obstacle_contacts"] or c["ball_obstacle_contact"] else ""))
        print(f"{situation.name} / {args.space}: {state}; objective {res.objective:.4g} after {res.updates} "
              f"updates ({res.evaluations} evaluations) in {res.seconds:.3f} s; landing {lx} on "
              f"{args.backend}, {ox} on {other[0]} (target {args.target} m){touch}"
              + (f" -> {args.out}" if args.out is not None else ""))
    return 0 if res.solved else 1


def register(sub):
    p = sub.add_parser("situations", help="list the built-in situations",
                       description="List the built-in situations and the coverage battery's "
                                   "(battery/NAME; name, description, keys).")
    p.add_argument("--json", action="store_true", help="print as JSON")
    p.set_defaults(func=cmd_situations)

    p = sub.add_parser("search", help="CMA-ES search for a motion that satisfies a situation",
                       description="CMA-ES search in the generator's latent space (z = tanh(y), "
                                   "motion = G(z, target)) or directly in the 33-D action space. "
                                   "Exit 0 solved, 1 budget spent (best motion written), 2 bad input.")
    p.add_argument("--situation", required=True, help="built-in name (see 'throwing situations') or TOML path")
    p.add_argument("--target", type=finite_float, default=None,
                   help="landing target [m] (required, except for a situation with a basket: its centre)")
    p.add_argument("--space", default="latent", help="latent (default) or action")
    p.add_argument("--method", default="cma", choices=("cma", "gradient"),
                   help="cma: CMA-ES (the paper; default); gradient: gradient-guided latent search (beyond "
                        "the paper: a population of latent points moved by Adam through the generator, the "
                        "differentiable simulator and the situation's terms; 3 simulated motions per "
                        "candidate step; --space latent only)")
    p.add_argument("--backend", default="analytic", help="where throws are simulated: analytic or mujoco")
    from throwing.backends import add_robot_argument

    add_robot_argument(p)
    p.add_argument("--seed", type=seed_arg, default=0, help="CMA-ES seed (default 0)")
    p.add_argument("--max-updates", type=positive_int, default=engine.MAX_UPDATES,
                   help=f"budget in CMA-ES updates (default {engine.MAX_UPDATES})")
    p.add_argument("--max-evaluations", type=positive_int, default=None,
                   help="budget in evaluations (default max-updates x popsize)")
    p.add_argument("--popsize", type=integer(2, COUNT_MAX), default=engine.POPSIZE, help=f"candidates per update (default {engine.POPSIZE})")
    p.add_argument("--restarts", type=integer(0, MAX_RESTARTS), default=0,
                   help=f"IPOP restarts (popsize doubled) when CMA-ES stops early, 0 to {MAX_RESTARTS} (default 0)")
    p.add_argument("--action-start", default="centre",
                   help="action space only: 'centre' (centre of the limits, zero weights, coordinates "
                        "scaled by their ranges; default) or 'zero' (raw x0 = 0, sigma 0.4 rad)")
    p.add_argument("--action-sigma", type=positive_float, default=None,
                   help=f"action space only: initial sigma (default {engine.ACTION_SIGMA0} of each range; "
                        "0.4 rad with --action-start zero)")
    p.add_argument("--no-require-valid", action="store_true",
                   help="count objective 0 as solved even if the throw is not valid (the paper's literal rule)")
    p.add_argument("--no-verify", action="store_true",
                   help="do not re-simulate the found motion on the other backend")
    p.add_argument("--checkpoint", default=None,
                   help="generator: a shipped name (see 'throwing coverage') or a RUN_DIR (default: the default generator)")
    p.add_argument("--temperature", type=positive_float, default=None,
                   help="flow only: scale of the base sample instead of the checkpoint's own")
    p.add_argument("--refine-steps", type=refine_steps_arg, default=engine.DEFAULT_REFINE_STEPS,
                   help="beyond the paper: Gauss-Newton steps that move each generated motion onto its "
                        f"target landing through the analytic simulator (default {engine.DEFAULT_REFINE_STEPS}; "
                        "0 = the paper)")
    p.add_argument("--out", default=None, help="write the found motion to this MOTION.npz (replay it with "
                   "'throwing render --motion'); default: print the result only")
    p.add_argument("--plot", default=None, help="also write the convergence curve to this PNG")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.add_argument("--quiet", action="store_true", help="no per-update progress lines")
    p.set_defaults(func=cmd_search)
