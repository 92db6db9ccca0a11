"""``throwing demo``: the main job end to end on the shipped generator (:func:`app.demo.run`): the
paper's latent search for l1 and l2, MuJoCo verification, snapshot sheets and videos, a small backend
comparison and a summary table. ``--dry-run`` prints the commands instead of running them.
"""

from __future__ import annotations

from dataclasses import dataclass

from throwing.contract import Request, param, robot_param, seed_param
from throwing.errors import COUNT_MAX


@dataclass(frozen=True)
class DemoRequest(Request):
    """The paper's latent search for its situations l1 and l2 with the default generator, verified on
    MuJoCo, rendered, beside a small backend comparison: each step the public command a user would run
    (--dry-run prints them)."""

    out_dir: str = param("out/demo", "output folder", "str")
    target: float = param(1.0, "target distance [m] (the paper's is 1.0)", "float")
    seed: int = seed_param("search seed")
    n_compare: int = param(200, "throws in the backend comparison", "int", lo=1, hi=COUNT_MAX)
    no_video: bool = param(False, "snapshot sheets only", "bool")
    dry_run: bool = param(False, "print the commands without running them", "bool")
    robot: str = robot_param()
    json: bool = param(False, "print the summary as JSON", "bool")


def run(req: DemoRequest) -> dict:
    """{"summary": the demo's summary, "dry_run"}; a dry run with --json prints nothing itself."""
    from app import demo

    kw = dict(target=req.target, seed=req.seed, n_compare=req.n_compare, video=not req.no_video, robot=req.robot)
    if req.dry_run and req.json:  # the commands as JSON, nothing else on stdout
        summary = demo.run_quietly(req.out_dir, **kw)
    else:
        summary = demo.run(req.out_dir, dry_run=req.dry_run, **kw)
    return {"summary": summary, "dry_run": req.dry_run}


def show(result, as_json) -> str:
    from app.demo import format_summary
    from throwing.fileio import json_text

    s = result["summary"]
    if result["dry_run"]:  # the commands were printed as they were made
        return json_text({"commands": s["commands"]}) if as_json else ""
    return json_text(s) if as_json else "\n" + format_summary(s)


def register(sub):
    from . import add_request_parser

    add_request_parser(sub, "demo", DemoRequest, run, show, help="run the main job end to end on the shipped generator")
