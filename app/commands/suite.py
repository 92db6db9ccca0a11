"""``throwing suite``: every search method on every cell, counted in simulated motions
(:func:`search.suite.run_suite`, then :mod:`search.suite_report`); ``--list`` the methods."""

from __future__ import annotations

from dataclasses import dataclass

from search.executors import EXECUTORS
from throwing.contract import (Request, backend_param, cells_param, param, quiet_param, seed_param, situations_param,
                               targets_param, workers_param)
from throwing.errors import SEED_MAX

#: search.suite.BUDGET, MAX_SEEDS, MAX_WORKERS and sorted(PRESETS), kept here without importing the
#: search engine (tests/test_suite.py holds them equal).
BUDGET = 6_400
MAX_SEEDS = 10_000
MAX_WORKERS = 256
PRESET_NAMES = ("paper",)


@dataclass(frozen=True)
class SuiteRequest(Request):
    """Every search method on every (situation, target) cell for --seeds seeds under one budget of
    simulated motions."""

    situations: str | None = situations_param()
    targets: list | None = targets_param("targets [m] for every situation instead of each file's own")
    cells: list | None = cells_param("only these cells: ids NAME@D or situation names")
    preset: str | None = param(None, "paper: the paper's comparison (l1, l2, compare at 1.0 m; its methods)",
                               "choice", choices=PRESET_NAMES, optional=True)
    methods: list | None = param(None, "methods by name (default all; see --list)", "str", optional=True, nargs="+")
    generators: list | None = param(None, "generators of the latent methods: shipped names or RUN_DIRs (default: "
                                          "every shipped one)", "str", optional=True, nargs="+", metavar="CHECKPOINT")
    list: bool = param(False, "list the methods and exit", "bool")
    seeds: int = param(20, f"runs per method and cell, 1 to {MAX_SEEDS:,}", "int", lo=1, hi=MAX_SEEDS)
    seed: int = seed_param("first seed (runs use seed .. seed + seeds - 1)")
    backend: str = backend_param(doc="simulator of the search's objective and of 'solved'")
    budget: int = param(BUDGET, "simulated motions per run", "int", metavar="EVALS")
    data: str | None = param(None, "dataset for witnesses, lookup and distances (default out/data_paper.npz if "
                                   "present, else out/data.npz)", "str", optional=True)
    out_dir: str = param("out/suite", "runs, suite.json and figures", "str")
    report: str | None = param(None, "markdown report path (default OUT_DIR/SUITE.md); figures go beside it into "
                                     "FIGURES", "str", optional=True)
    figures: str | None = param(None, "figure folder, relative to the report (default figures/suite-BACKEND)", "str",
                                optional=True)
    executor: str = param("local", "local process pool, or Ray tasks on RAY_ADDRESS (a local instance when unset)",
                          "choice", choices=EXECUTORS)
    workers: int | None = workers_param(hi=MAX_WORKERS)
    no_verify: bool = param(False, "skip the re-simulation on the other backend", "bool")
    json: bool = param(False, "print the summary as JSON", "bool")
    quiet: bool = quiet_param()


def _description() -> str:
    from throwing.cells import WINDOW

    return (f"Run every search method on every (situation, target) cell for --seeds seeds under one budget "
            f"of simulated motions (default {BUDGET:,} = 100 updates x 64; a landing-refinement step costs "
            "2 per motion). A run solves a cell when its motion satisfies the situation, is a valid throw "
            f"and lands within the situation's landing tolerance (else {WINDOW * 100:g} cm) of the target. "
            "Writes OUT_DIR/runs/METHOD/CELL/SEED.json per run (a rerun skips finished runs), "
            "OUT_DIR/suite.json and the markdown report with its figures.")


# ---------------------------------------------------------------------------- call
def run(req: SuiteRequest):
    """{"methods": [(name, description)]} for --list; else the suite's summary (search.suite_report.summarise),
    after the runs, suite.json and the report are written."""
    from pathlib import Path

    from search import suite
    from throwing import fileio
    from throwing.errors import UserError

    if req.list:
        return {"methods": [(m.name, m.description) for m in suite.methods(req.generators).values()]}
    if req.preset:
        if req.situations or req.targets or req.cells:
            raise UserError("--preset sets the cells; leave out --situations, --targets and --cells")
        cells = suite.preset_cells(req.preset)
        method_list = suite.resolve_methods(req.methods or suite.PRESETS[req.preset]["methods"], req.generators)
    else:
        cells = suite.resolve_cells(req.situations, req.targets, req.cells)
        method_list = suite.resolve_methods(req.methods, req.generators)
    data = Path(req.data) if req.data else suite.default_data()
    from throwing.cells import situation_files
    from training.generators import checkpoint_files

    # every file the suite reads: outputs are checked against these before any work
    inputs = [data, *situation_files(req.situations if not req.preset else None)]
    for g in req.generators or ():
        inputs += [g, *checkpoint_files(g)]
    if req.seed + req.seeds - 1 > SEED_MAX:  # the runs use seed .. seed + seeds - 1: refuse before any work
        raise UserError(f"--seed {req.seed} with --seeds {req.seeds} reaches seed {req.seed + req.seeds - 1}, "
                        f"above the largest seed {SEED_MAX}")
    out_dir = Path(req.out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise UserError(f"--out-dir {out_dir} exists and is not a directory")
    made = [p for p in [out_dir, *out_dir.parents] if not p.exists()]
    try:
        out_dir.mkdir(parents=True, exist_ok=True)  # as before: OUT_DIR and its parents are made
    except OSError as e:
        raise UserError(f"--out-dir {out_dir} cannot be made: {e.strerror}") from None
    try:
        fileio.check_output_dir(out_dir, inputs=[*inputs, req.report], what="--out-dir", names=suite.OUT_FILES)
        report = Path(req.report) if req.report else out_dir / suite.REPORT_FILE
        from search import suite_report

        suite_report.check_report_outputs(report, req.figures, req.backend, inputs)
        with fileio.output_lock(out_dir):  # two suites on one OUT_DIR would both redo everything
            return _suite_and_report(req, cells, method_list, data, inputs)
    except BaseException:
        for folder in made:  # an error before any result: no empty folders left behind
            try:
                folder.rmdir()  # only where empty
            except OSError:
                break
        raise


def _suite_and_report(req: SuiteRequest, cells, method_list, data, inputs=()):
    import sys
    import time
    from pathlib import Path

    from search import suite, suite_report
    from throwing import fileio

    t0 = time.perf_counter()
    runs = suite.run_suite(cells, method_list, seeds=req.seeds, backend=req.backend, budget=req.budget,
                           out_dir=req.out_dir, data=data, executor=req.executor, workers=req.workers, seed=req.seed,
                           progress=not (req.quiet or req.json), inputs=inputs, require_data=True)
    result = suite_report.summarise(runs, cells, method_list, data=data, backend=req.backend, budget=req.budget,
                                    seeds=req.seeds, seed=req.seed, verify=not req.no_verify)
    result["seconds"] = time.perf_counter() - t0
    result["runs_resumed"] = runs.resumed
    result["search_seconds_total"] = float(sum(r["seconds"] for r in runs))
    result["command"] = "throwing suite " + " ".join(sys.argv[2:]) if sys.argv[1:2] == ["suite"] else None
    out_dir = Path(req.out_dir)
    fileio.save_json(out_dir / suite.RESULT_FILE, result)
    report = Path(req.report) if req.report else out_dir / suite.REPORT_FILE
    suite_report.write_markdown(result, runs, cells, report, figures=req.figures)
    return result


# ---------------------------------------------------------------------------- show
def show(result, as_json) -> str:
    import json

    if "methods" in result and len(result) == 1:  # --list: the table, whatever --json says
        return "\n".join(f"{name:<24} {description}" for name, description in result["methods"])
    from search import suite_report

    return json.dumps(result, indent=2) if as_json else suite_report.format_table(result)


def register(sub):
    from . import add_request_parser

    add_request_parser(sub, "suite", SuiteRequest, run, show, description=_description(),
                       help="every search method on every battery cell, counted in simulated motions")
