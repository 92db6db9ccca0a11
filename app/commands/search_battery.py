"""``throwing search-battery``: the default latent search on every battery cell, many seeds
(:func:`search.battery.run`); a table per cell, ``--json`` everything, ``--out`` the JSON too.
Exit 0 when every run solved, 1 otherwise."""

from __future__ import annotations

from dataclasses import dataclass

from throwing.contract import (Request, cells_param, checkpoint_param, out_param, param, quiet_param, refine_steps_param,
                               situations_param, targets_param,
                               temperature_param)
from throwing.errors import SEED_MAX

#: search.engine.METHODS and search.engine.DEFAULT_REFINE_STEPS, kept here without importing the
#: engine (tests/test_battery.py holds them equal).
METHODS = ("plan", "cma", "gradient")
DEFAULT_REFINE_STEPS = 0


@dataclass(frozen=True)
class SearchBatteryRequest(Request):
    """Run 'throwing search --situation FILE --target D --seed S' (no other flag) on every cell of the
    coverage battery (throwing/situations/battery), or of your own situation files (--situations DIR),
    for --seeds seeds: solved share, seconds and evaluations per cell. Exit 0 when every run solved,
    1 otherwise."""

    checkpoint: str | None = checkpoint_param()
    refine_steps: int = refine_steps_param(DEFAULT_REFINE_STEPS, "landing refinement steps, as in the search")
    temperature: float | None = temperature_param()
    seeds: int = param(20, "seeds 0..N-1 per cell", "int", lo=1, hi=SEED_MAX + 1)
    method: str = param(METHODS[0], "plan: the default planner (as 'throwing search'); cma: the paper's latent "
                                    "CMA-ES on the generator alone; gradient: gradient-guided latent search",
                        "choice", choices=METHODS)
    situations: str | None = situations_param()
    targets: list | None = targets_param()
    cells: list | None = cells_param()
    out: str | None = out_param("also write the result as JSON here", required=False)
    json: bool = param(False, "print JSON", "bool")
    quiet: bool = quiet_param()


def run(req: SearchBatteryRequest):
    """The battery's result and the exit status (0: every run solved, 1: not)."""
    from search import battery
    from throwing import cells, fileio

    if req.out is not None:
        from training.generators import checkpoint_files

        inputs = [req.checkpoint, *checkpoint_files(req.checkpoint)]
        inputs += cells.situation_files(req.situations)  # every situation file it reads
        fileio.check_output(req.out, inputs=inputs, what="--out")
    result = battery.run(req.checkpoint, req.refine_steps, req.seeds, req.cells, progress=not (req.quiet or req.json),
                         situations_dir=req.situations, targets=req.targets, temperature=req.temperature,
                         method=req.method)
    if req.out is not None:
        fileio.save_json(req.out, result)
    return result, 0 if result["all_solved"] else 1


def show(result, as_json) -> str:
    from search.battery import format_table
    from throwing.fileio import json_text

    return json_text(result) if as_json else format_table(result)


def register(sub):
    from . import add_request_parser

    add_request_parser(sub, "search-battery", SearchBatteryRequest, run, show,
                       help="the default latent search on every battery cell, many seeds")
