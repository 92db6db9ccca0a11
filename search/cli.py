"""`throwing situations` and `throwing search`.

Exit status of `search`: 0 solved, 1 budget spent without a solution (the best motion is
still written), 2 bad input (one line on stderr, nothing written).
"""

from __future__ import annotations

import dataclasses
import sys

import numpy as np

from throwing import fileio
from throwing.errors import UserError
from throwing.spec import DEFAULT_SPEC

from throwing import situation as situations
from throwing.contract import add_arguments

from . import engine, requests
from .requests import SearchRequest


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


def save_motion(path, res, situation, target, summary, space):
    h = {f"history_{k}": v for k, v in res.history.items()}
    extra = {k: v[None] for k, v in res.extra.items()}
    fileio.save_npz(path, meta={"situation": situation.to_dict(), "target": target, "summary": summary,
                                "spec": DEFAULT_SPEC.to_dict(), "space": space},
                    theta_init=res.theta_init, weights=res.weights, target=np.array([target]),
                    landing_x=np.array([res.landing_x]), objective=np.array([res.objective]),
                    solved=np.array([res.solved]), **extra, **h)


def cmd_search(args):
    req = SearchRequest.from_args(args).validated()
    situation = requests.situation_of(req.situation)  # bad file -> exit 2 before any work
    from throwing.backends import get_backend

    try:
        get_backend(req.backend, req.robot)
    except ImportError as e:
        raise UserError(f"backend '{req.backend}' is not available ({e})") from None
    inputs = [situations.path_of(args.situation), req.checkpoint]
    if req.space == "latent":  # the files the generator's load reads (generator.pt, base.pt)
        from training.generators import checkpoint_files

        inputs += checkpoint_files(req.checkpoint)
    if args.out is not None:
        fileio.check_output(args.out, inputs=inputs, what="--out")
    if args.plot:
        if not str(args.plot).lower().endswith(".png"):
            raise UserError(f"--plot {args.plot} must end in .png (the convergence curve is a PNG)")
        fileio.check_output(args.plot, inputs=inputs + [args.out], what="--plot")
    engine.check_population(req.popsize, req.restarts, req.budget or req.max_updates * req.popsize)
    target = requests.resolve_target(req, situation)
    gen = None
    if req.space == "latent":
        from training.generators import lazy_generator, load_generator

        # the planner may answer from its archive: its generator is loaded only where a latent attempt runs
        load = lazy_generator if req.method == "plan" else load_generator
        gen = load(req.checkpoint, device="cpu", refine_steps=req.refine_steps, temperature=req.temperature)
    progress = None if args.quiet else (lambda line: print(line, file=sys.stderr, flush=True))
    store = arch = None
    if args.archive is not None:
        from . import archive as archive_mod
        from .plan_store import PlanStore

        store = PlanStore(fileio.check_output(args.archive, inputs=inputs, what="--archive"))
        arch = archive_mod.default(store=store)
    res, summary = requests.run(req, situation, target, generator=gen, progress=progress, archive=arch)
    if store is not None:
        from . import archive as archive_mod

        summary["archive_id"] = archive_mod.record(store, summary, situation, target,
                                                   fileio.flatten(res.theta_init, res.weights)[0], res.seconds)
        store.close()
    other = (summary["other_backend"], summary["landing_x_other_backend"])
    with fileio.outputs_together():  # the motion and the plot land together or not at all
        if args.out is not None:
            summary["out"] = str(args.out)
            save_motion(args.out, res, situation, target, summary, req.space)
        if args.plot:
            from . import plots

            plots.convergence([res.history], [f"{req.space} seed {req.seed}"], args.plot,
                              title=f"{situation.name}, target {target} m")
            summary["plot"] = str(args.plot)
    if args.json:
        print(fileio.json_text(summary))
    else:
        state = summary["verdict"] if res.solved else f"NOT solved ({res.stop_reason})"
        lx = "no throw" if summary["landing_x"] is None else f"{res.landing_x:.3f} m"
        ox = "n/a" if other[1] is None else f"{other[1]:.3f} m"
        c = summary["contacts_mujoco"]
        touch = ("" if c is None or not situation.has_clutter else
                 f"; {c['arm_obstacle_contacts'] + int(c['ball_obstacle_contact'])} contacts on mujoco"
                 + (f" (arm {c['arm_obstacle_contacts']} steps, ball {'yes' if c['ball_obstacle_contact'] else 'no'})"
                    if c["arm_obstacle_contacts"] or c["ball_obstacle_contact"] else ""))
        print(f"{situation.name} / {req.space}: {state}; objective {res.objective:.4g} after {res.updates} "
              f"updates ({res.evaluations} evaluations) in {res.seconds:.3f} s; landing {lx} on "
              f"{req.backend}, {ox} on {other[0]} (target {target} m{window_text(summary['window'])}){touch}"
              + (f" -> {args.out}" if args.out is not None else ""))
    return 0 if res.solved and summary["clean_on_mujoco"] is not False else 1


def window_text(window: dict) -> str:
    """The landing window of an answer in words: ', window 0.970-1.030 m' (none: the paper's rule)."""
    if window["kind"] == "none":
        return "; no landing window: target_role condition"
    return f", window {window['lo']:.3f}-{window['hi']:.3f} m" + (" (the basket)" if window["kind"] == "basket" else "")


def register(sub):
    p = sub.add_parser("situations", help="list the built-in situations",
                       description="List the built-in situations and the coverage battery's "
                                   "(battery/NAME; name, description, keys).")
    p.add_argument("--json", action="store_true", help="print as JSON")
    p.set_defaults(func=cmd_situations)

    p = sub.add_parser("search", help="CMA-ES search for a motion that satisfies a situation",
                       description="Plan a throw for a situation and a target: by default the room planner "
                                   "(CMA-ES in the generator's latent space, z = tanh(y), motion = G(z, target), with "
                                   "a clearance from the solids and every solution judged on MuJoCo); --method cma "
                                   "is the paper's CMA-ES alone; --space action searches the 33 numbers directly. "
                                   "The landing must lie in the situation's window (landing_tolerance, 3 cm by "
                                   "default; --target-role condition: the paper's literal objective). Exit 0 solved "
                                   "(and clean on MuJoCo where judged), 1 budget spent or solved on analytic only "
                                   "(best motion written), 2 bad input.")
    add_arguments(p, SearchRequest, help_overrides={
        "situation": "built-in name (see 'throwing situations') or TOML path",
        "checkpoint": "generator: a shipped name (see 'throwing coverage') or a RUN_DIR (default: the default "
                      "generator)"}, required=("situation",))
    p.add_argument("--out", default=None, help="write the found motion to this MOTION.npz (replay it with "
                   "'throwing render MOTION.npz --out FILE.mp4'); default: print the result only")
    p.add_argument("--plot", default=None, help="also write the convergence curve to this PNG")
    p.add_argument("--archive", default=None, metavar="PATH",
                   help="the planner's archive (an SQLite file): its clean plans join the shipped seed throws the "
                        "planner starts from, and this plan is recorded in it (default: none; the seed throws "
                        "only, so that the same seed gives the same plan)")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.add_argument("--quiet", action="store_true", help="no per-update progress lines")
    p.set_defaults(func=cmd_search)
