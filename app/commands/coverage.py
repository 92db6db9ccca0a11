"""``throwing coverage``: the coverage battery, generators against the data situation by situation
(:func:`training.coverage.coverage`); a table, ``--json`` everything, ``--out-dir`` its JSON and figure."""

from __future__ import annotations

from dataclasses import dataclass

from throwing.cells import WINDOW
from throwing.contract import (Request, cells_param, param, quiet_param, seed_param, situations_param, targets_param,
                               temperature_param)
from throwing.errors import COUNT_MAX, MAX_REFINE_STEPS
from training.coverage import DEFAULT_DATA, N_SAMPLES


@dataclass(frozen=True)
class CoverageRequest(Request):
    """Per cell of the battery (situation, target; 'throwing situations'): the share of reference
    throws within {window} cm of the target that satisfy the situation, the share of generated
    motions that do (valid, on target, objective 0) and their ratio; per generator precision /
    recall / density / coverage per target bin."""

    checkpoint: list | None = param(None, "a generator (repeatable; default: every shipped generator present)",
                                    "str", optional=True, nargs="append", metavar="NAME|RUN_DIR")
    refine_steps: tuple = param((0,), "landing-refinement steps; several values evaluate each generator with each",
                                "int", lo=0, hi=MAX_REFINE_STEPS, nargs="+", metavar="N")
    temperature: float | None = temperature_param("flow only: scale of the base sample instead of each "
                                                  "checkpoint's own")
    data: str = param(str(DEFAULT_DATA), "reference (held-out) dataset (from 'make data-heldout')", "str")
    n: int = param(N_SAMPLES, "generated motions per cell", "int", lo=1, hi=COUNT_MAX)
    seed: int = seed_param()
    situations: str | None = situations_param()
    targets: list | None = targets_param()
    cells: list | None = cells_param("only these cells (NAME@D, e.g. l2@0.90) or situations (all their targets)",
                                     metavar="CELL")
    out_dir: str | None = param(None, "write coverage.json and coverage.png here", "str", optional=True)
    quiet: bool = quiet_param()
    json: bool = param(False, "print the full result as JSON", "bool")


CoverageRequest.__doc__ = CoverageRequest.__doc__.format(window=f"{WINDOW * 100:g}")


def run(req: CoverageRequest) -> dict:
    import time
    from pathlib import Path

    from throwing import fileio
    from throwing.backends import check_batch
    from throwing.cells import resolve_cells, situation_files
    from throwing.errors import UserError
    from training.coverage import coverage, load_reference, plot
    from training.generators import checkpoint_files, load_generator, shipped_names
    from training.runs import set_threads

    check_batch(req.n, trajectories=True, what="generating and judging")  # per cell, before any work
    out_dir = None if req.out_dir is None else Path(req.out_dir)
    if out_dir is not None:
        # every file it reads: the dataset, the situation files, each checkpoint and its base
        inputs = [req.data, *situation_files(req.situations)]
        for c in req.checkpoint or shipped_names():
            inputs += [c, *checkpoint_files(c)]
        fileio.check_output_dir(out_dir, inputs=inputs, what="--out-dir", names=("coverage.json", "coverage.png"))
    set_threads()
    # bad names or files -> exit 2 before any work
    cells = [(s, t, None) for _, s, t in resolve_cells(req.situations, req.targets, req.cells)]
    load_reference(req.data)  # likewise a missing or bad dataset (it is read again below)
    checkpoints = req.checkpoint or shipped_names()
    if not checkpoints:
        raise UserError("no shipped generator is present; pass --checkpoint RUN_DIR")
    gens = [load_generator(c, refine_steps=r, temperature=req.temperature) for c in checkpoints
            for r in req.refine_steps]
    fresh = out_dir is not None and not out_dir.exists()
    if out_dir is not None:
        out_dir.mkdir(exist_ok=True)
        fileio.check_writable(out_dir / "coverage.json")
    t0 = time.perf_counter()
    try:
        result = coverage(gens, req.data, cells, n=req.n, seed=req.seed, progress=not (req.quiet or req.json))
    except BaseException:
        if fresh:  # interrupted or failed before writing: no empty folder left behind
            try:
                out_dir.rmdir()
            except OSError:
                pass
        raise
    if out_dir is not None:
        plot(result, out_dir / "coverage.png")
        fileio.save_json(out_dir / "coverage.json", result)
    return {"coverage": result, "seconds": time.perf_counter() - t0, "out_dir": None if out_dir is None else str(out_dir)}


def show(result, as_json) -> str:
    from throwing.fileio import json_text
    from training.coverage import table

    if as_json:
        return json_text(result["coverage"])
    out_dir = result["out_dir"]
    return (table(result["coverage"]) + "\n" + f"{result['seconds']:.0f} s"
            + (f" -> {out_dir}/coverage.json, coverage.png" if out_dir else ""))


def register(sub):
    from . import add_request_parser

    add_request_parser(sub, "coverage", CoverageRequest, run, show,
                       help="the coverage battery: generators vs the data, situation by situation")
