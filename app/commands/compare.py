"""``throwing compare``: the analytic backend cross-validated against MuJoCo (:mod:`throwing.compare`).

The same motions (a subset of a motions file, or fresh valid ones) run on both backends; the
agreement is printed as a table (or JSON) and written to OUT_DIR/compare.json, compare.png (the
scatter) and compare.npz (per-motion results), atomically.
"""

from __future__ import annotations

from dataclasses import dataclass

from throwing.contract import Request, param, quiet_param, robot_param, seed_param
from throwing.errors import COUNT_MAX

#: The files the command writes into its folder.
OUTPUTS = ("compare.json", "compare.png", "compare.npz")


@dataclass(frozen=True)
class CompareRequest(Request):
    """Run the same motions on the analytic and MuJoCo backends and report their agreement (table or
    JSON, scatter PNG)."""

    data: str | None = param(None, "MOTIONS/DATA.npz to take motions from", "str", optional=True)
    n: int | None = param(None, "number of motions (from --data: a random subset; default: all of it; without "
                                "--data: fresh valid motions, default 1000)", "int", lo=1, hi=COUNT_MAX,
                          optional=True)
    seed: int = seed_param("seed of the subset / fresh motions")
    out_dir: str = param("out/compare", "output folder", "str")
    robot: str = robot_param()
    json: bool = param(False, "print the summary as JSON", "bool")
    quiet: bool = quiet_param()


def _motions(req):
    """(theta_init, weights, target or None, source): the motions to compare."""
    import numpy as np

    from throwing import fileio
    from throwing.errors import UserError

    if not req.data:
        from throwing.samplers import sample_valid
        from throwing.spec import DEFAULT_SPEC

        th, w = sample_valid(req.n or 1000, req.seed, DEFAULT_SPEC)
        return th, w, None, f"{len(th)} fresh valid motions (seed {req.seed})"
    th, w, data = fileio.load_motions(req.data)
    n = len(th) if req.n is None else min(req.n, len(th))
    if n == 0:
        raise UserError(f"motions file {req.data} holds no motions")
    sel = np.sort(np.random.default_rng(req.seed).choice(len(th), n, replace=False))
    target = None
    for key in ("target", "landing_x"):
        if key in data and np.asarray(data[key]).shape[:1] == (len(data["theta_init"]),):
            target = np.asarray(data[key], dtype=float).reshape(len(data["theta_init"]), -1)[sel, 0]
            break
    return th[sel], w[sel], target, str(req.data)


def run(req: CompareRequest) -> dict:
    """Compare, write the three files; returns {"summary", "out_dir"}."""
    from throwing import fileio
    from throwing.compare import compare, plot
    from throwing.spec import DEFAULT_SPEC

    out_dir = fileio.check_output_dir(req.out_dir, inputs=[req.data], what="--out-dir", names=OUTPUTS)
    if req.n is not None:
        from throwing.backends import check_batch

        check_batch(req.n if req.data else 70 * req.n, trajectories=False, what="comparing")
    th, w, target, source = _motions(req)
    summary, arrays = compare(th, w, target, DEFAULT_SPEC, progress=not (req.json or req.quiet), robot=req.robot)
    summary["source"] = source
    summary["seed"] = req.seed
    with fileio.outputs_in(out_dir):  # the three files, or none (and no folder left)
        plot(arrays, out_dir / "compare.png")
        fileio.save_npz(out_dir / "compare.npz", meta={"summary": summary, "spec": DEFAULT_SPEC.to_dict()}, **arrays)
        fileio.save_json(out_dir / "compare.json", summary)
    return {"summary": summary, "out_dir": str(out_dir)}


def show(result, as_json) -> str:
    from throwing.compare import table
    from throwing.fileio import json_text

    s = result["summary"]
    if as_json:
        return json_text(s)
    return (f"analytic vs MuJoCo ({s['robot']} robot) on {s['source']}\n{table(s)}\n"
            f"-> {result['out_dir']}/compare.json, compare.png, compare.npz")


def register(sub):
    from . import add_request_parser

    add_request_parser(sub, "compare", CompareRequest, run, show,
                       help="cross-validate the analytic backend against MuJoCo")
