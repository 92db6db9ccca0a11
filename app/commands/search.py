"""``throwing search``: plan a throw for a situation and a target (:class:`search.requests.SearchRequest`,
the request ``POST /plan`` takes too, plus the command line's outputs).

Exit status: 0 solved (and clean on MuJoCo where judged), 1 budget spent without a solution or solved on
analytic only (the best motion is still written), 2 bad input (one line on stderr, nothing written).
"""

from __future__ import annotations

from dataclasses import dataclass

from search.requests import SearchRequest
from throwing.contract import out_param, param, quiet_param

_DESCRIPTION = ("Plan a throw for a situation and a target: by default the room planner (CMA-ES in the generator's "
                "latent space, z = tanh(y), motion = G(z, target), with a clearance from the solids and every "
                "solution judged on MuJoCo); --method cma is the paper's CMA-ES alone; --space action searches the "
                "33 numbers directly. The landing must lie in the situation's window (landing_tolerance, 3 cm by "
                "default; --target-role condition: the paper's literal objective). Exit 0 solved (and clean on "
                "MuJoCo where judged), 1 budget spent or solved on analytic only (best motion written), 2 bad input.")


@dataclass(frozen=True)
class SearchCommand(SearchRequest):
    """The search, and where the command line writes it."""

    out: str | None = out_param("write the found motion to this MOTION.npz (replay it with 'throwing render "
                                "MOTION.npz --out FILE.mp4'); default: print the result only", required=False)
    plot: str | None = out_param("also write the convergence curve to this PNG", required=False)
    archive: str | None = param(None, "the planner's archive (an SQLite file): its clean plans join the shipped "
                                      "seed throws the planner starts from, and this plan is recorded in it "
                                      "(default, or none: no archive; the seed throws only, so that the same seed "
                                      "gives the same plan)", "str", optional=True, metavar="PATH")
    quiet: bool = quiet_param("no per-update progress lines")

    def check(self):
        super().check()
        if self.plot is not None and not self.plot.lower().endswith(".png"):
            self.fail("plot", f"{self.plot} must end in .png (the convergence curve is a PNG)")

    def search_request(self) -> SearchRequest:
        return SearchRequest(**{name: getattr(self, name) for name in SearchRequest.params()})


def run(cmd: SearchCommand):
    import sys

    from search import requests
    from throwing import fileio
    from throwing import situation as situations
    from throwing.errors import UserError

    req = cmd.search_request()
    situation = requests.situation_of(req.situation)  # bad file -> exit 2 before any work
    from throwing.backends import get_backend

    try:
        get_backend(req.backend, req.robot)
    except ImportError as e:
        raise UserError(f"backend '{req.backend}' is not available ({e})") from None
    inputs = [situations.path_of(req.situation), req.checkpoint]
    if req.space == "latent":  # the files the generator's load reads (generator.pt, base.pt)
        from training.generators import checkpoint_files

        inputs += checkpoint_files(req.checkpoint)
    if cmd.out is not None:
        fileio.check_output(cmd.out, inputs=inputs, what="--out")
    if cmd.plot:
        fileio.check_output(cmd.plot, inputs=inputs + [cmd.out], what="--plot")
    target = requests.resolve_target(req, situation)
    gen = None
    if req.space == "latent":
        from training.generators import lazy_generator, load_generator

        # the planner may answer from its archive: its generator is loaded only where a latent attempt runs
        load = lazy_generator if req.method == "plan" else load_generator
        gen = load(req.checkpoint, device="cpu", refine_steps=req.refine_steps, temperature=req.temperature)
    progress = None if cmd.quiet else (lambda line: print(line, file=sys.stderr, flush=True))
    store = arch = None
    if cmd.archive is not None and cmd.archive.lower() != "none":  # "none": no archive, as for serve
        from search import archive as archive_mod
        from search.plan_store import PlanStore

        store = PlanStore(fileio.check_output(cmd.archive, inputs=inputs, what="--archive"))
        arch = archive_mod.default(store=store)
    res, summary = requests.run(req, situation, target, generator=gen, progress=progress, archive=arch)
    if store is not None:
        summary["archive_id"] = archive_mod.record(store, summary, situation, target,
                                                   fileio.flatten(res.theta_init, res.weights)[0], res.seconds)
        store.close()
    with fileio.outputs_together():  # the motion and the plot land together or not at all
        if cmd.out is not None:
            summary["out"] = str(cmd.out)
            requests.save_motion(cmd.out, res, situation, target, summary, req.space)
        if cmd.plot:
            from search import plots

            plots.convergence([res.history], [f"{req.space} seed {req.seed}"], cmd.plot,
                              title=f"{situation.name}, target {target} m")
            summary["plot"] = str(cmd.plot)
    result = {"summary": summary, "objective": res.objective, "landing_x": res.landing_x,
              "has_clutter": situation.has_clutter, "out": cmd.out}
    return result, 0 if res.solved and summary["clean_on_mujoco"] is not False else 1


def window_text(window: dict) -> str:
    """The landing window of an answer in words: ', window 0.970-1.030 m' (none: the paper's rule)."""
    if window["kind"] == "none":
        return "; no landing window: target_role condition"
    return f", window {window['lo']:.3f}-{window['hi']:.3f} m" + (" (the basket)" if window["kind"] == "basket" else "")


def show(result: dict, as_json: bool) -> str:
    from throwing.fileio import json_text

    s = result["summary"]
    if as_json:
        return json_text(s)
    state = s["verdict"] if s["solved"] else f"NOT solved ({s['stop_reason']})"
    lx = "no throw" if s["landing_x"] is None else f"{result['landing_x']:.3f} m"
    other_name, other_x = s["other_backend"], s["landing_x_other_backend"]
    ox = "n/a" if other_x is None else f"{other_x:.3f} m"
    c = s["contacts_mujoco"]
    touch = ("" if c is None or not result["has_clutter"] else
             f"; {c['arm_obstacle_contacts'] + int(c['ball_obstacle_contact'])} contacts on mujoco"
             + (f" (arm {c['arm_obstacle_contacts']} steps, ball {'yes' if c['ball_obstacle_contact'] else 'no'})"
                if c["arm_obstacle_contacts"] or c["ball_obstacle_contact"] else ""))
    return (f"{s['situation']} / {s['space']}: {state}; objective {result['objective']:.4g} after {s['updates']} "
            f"updates ({s['evaluations']} evaluations) in {s['seconds']:.3f} s; landing {lx} on "
            f"{s['backend']}, {ox} on {other_name} (target {s['target']} m{window_text(s['window'])}){touch}"
            + (f" -> {result['out']}" if result["out"] is not None else ""))


def register(sub):
    from . import add_request_parser

    add_request_parser(sub, "search", SearchCommand, run, show, description=_DESCRIPTION,
                       help="CMA-ES search for a motion that satisfies a situation", help_overrides={
                           "situation": "built-in name (see 'throwing situations') or TOML path",
                           "checkpoint": "generator: a shipped name (see 'throwing coverage') or a RUN_DIR "
                                         "(default: the default generator)"})
