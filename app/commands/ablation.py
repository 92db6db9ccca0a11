"""``throwing ablation``: the paper's cWGAN-GP losses alone, one open choice changed per variant
(:mod:`training.ablation`: each variant trained into OUT_DIR/NAME, resumably, then measured)."""

from __future__ import annotations

from dataclasses import dataclass

from throwing.contract import Request, device_param, out_param, param, quiet_param, seed_param
from throwing.errors import COUNT_MAX


@dataclass(frozen=True)
class AblationRequest(Request):
    """Each variant is a named config (throwing train --config abl-... trains one by hand): the quick
    budget with the paper's losses only, one open choice changed. Trains each into OUT_DIR/NAME
    (resuming an interrupted run, skipping a finished one), measures it (evaluate --n 1000, coverage
    --coverage-n against --heldout, how the landing follows the condition, what the trained critic
    tells apart) and writes OUT_DIR/ablation.json and the ranked OUT_DIR/ABLATION.md."""

    data: str = param(None, "training dataset (the quick budget's: out/data.npz)", "str")
    heldout: str = param(None, "held-out reference throws for the coverage battery", "str")
    wide_data: str | None = param(None, "dataset of the paper's weight range for abl-w2", "str", optional=True)
    out_dir: str = out_param("one run folder per variant, ablation.json, ABLATION.md")
    variants: list | None = param(None, "which (default all): the variants of training.cgan.ABLATION", "str",
                                  optional=True, nargs="+", metavar="NAME")
    seed: int = seed_param("seed of training and measurement")
    max_steps: int | None = param(None, "stop each run (resumably) after this many steps", "int", lo=1, hi=COUNT_MAX,
                                  optional=True)
    n: int = param(1000, "evaluated throws per variant", "int", lo=1, hi=COUNT_MAX)
    coverage_n: int = param(4000, "generated throws per coverage cell", "int", lo=1, hi=COUNT_MAX)
    device: str = device_param("torch device: cpu or cuda")
    quiet: bool = quiet_param("no progress bars")
    json: bool = param(False, "print the results as JSON", "bool")


def _variants_help() -> str:
    """--variants' help naming every variant (training.cgan, imported when the parser is built)."""
    from training import cgan

    return f"which (default all): {', '.join(cgan.ABLATION)}"


def run(req: AblationRequest) -> dict:
    from pathlib import Path

    from throwing import fileio
    from throwing.errors import UserError
    from training import ablation, cgan
    from training.coverage import load_reference
    from training.runs import set_threads

    names = req.variants or [n for n in cgan.ABLATION if n not in ablation.WIDE or req.wide_data]
    unknown = [n for n in names if n not in cgan.ABLATION]
    if unknown:
        raise UserError(f"unknown variant {unknown[0]} (choose from {', '.join(cgan.ABLATION)})")
    if any(n in ablation.WIDE for n in names) and req.wide_data is None:
        raise UserError(f"variant {', '.join(n for n in names if n in ablation.WIDE)} needs --wide-data "
                        "(a dataset from 'throwing data --recipe paper')")
    inputs = [req.data, req.heldout, req.wide_data]
    for path in inputs:
        if path is not None and not Path(path).is_file():
            raise UserError(f"dataset {path} does not exist")
    ablation.check_outputs(names, req.out_dir, inputs)  # every run folder and file, before any work
    ablation.load_results(req.out_dir)  # a damaged ablation.json: one line now, not after training
    load_reference(req.heldout)
    set_threads()
    with fileio.output_lock(Path(req.out_dir)):
        return ablation.run(names, req.data, req.heldout, req.out_dir, wide_data=req.wide_data, seed=req.seed,
                            max_steps=req.max_steps, n_eval=req.n, n_coverage=req.coverage_n,
                            progress=not (req.quiet or req.json), device=req.device)


def show(results, as_json) -> str:
    from throwing.fileio import json_text
    from training.ablation import table

    return json_text(results) if as_json else table(results)


def register(sub):
    from . import add_request_parser

    add_request_parser(sub, "ablation", AblationRequest, run, show,
                       help="the paper's cWGAN-GP losses alone, one open choice changed per variant",
                       help_overrides={"variants": _variants_help()})
