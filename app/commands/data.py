"""``throwing data``: a levelled training dataset by the paper's self-supervised recipe
(:func:`training.dataset.generate`: resumable, deterministic in the seed alone)."""

from __future__ import annotations

from dataclasses import dataclass

from throwing.contract import Request, out_param, param, quiet_param, seed_param, workers_param
from throwing.errors import COUNT_MAX
from training.dataset import DEFAULT_SIZE, MAX_WORKERS, PAPER_SIZE, RECIPES


@dataclass(frozen=True)
class DataRequest(Request):
    """Generate valid throws by the paper's self-supervised recipe and level them over the target
    range. Resumes after an interruption."""

    size: int = param(DEFAULT_SIZE, f"number of motions (paper {PAPER_SIZE})", "int", lo=1, hi=COUNT_MAX)
    out: str = out_param("output DATA.npz")
    seed: int = seed_param()
    workers: int | None = workers_param(f"worker processes, 1 to {MAX_WORKERS} (default: all cores)", hi=MAX_WORKERS)
    recipe: str = param("uniform", "weight range: uniform = spec.weight_range, paper = [-2, 2)", "choice",
                        choices=tuple(sorted(RECIPES)))
    bins: int = param(24, "levelling bins", "int", lo=1, hi=COUNT_MAX)
    level_to_rarest: bool = param(False, "when the candidate budget (2e9) runs out before every bin is full, keep "
                                         "the rarest bin's count in every bin instead of giving up (the paper's "
                                         "weight range needs it)", "bool")
    quiet: bool = quiet_param()


def run(req: DataRequest) -> dict:
    from training.dataset import DataConfig, generate

    config = DataConfig(size=req.size, seed=req.seed, recipe=req.recipe, n_bins=req.bins,
                        level_to_rarest=req.level_to_rarest)
    meta = generate(config, req.out, workers=req.workers, progress=not req.quiet)
    summary = {k: meta[k] for k in ("size", "candidates", "valid_rate", "seconds", "candidates_per_s",
                                    "situation_shares", "diversity")}
    summary["out"] = str(req.out)
    return summary


def show(result, as_json) -> str:
    from throwing.fileio import json_text

    if as_json:
        return json_text(result)
    return (f"{result['size']} motions from {result['candidates']:,} candidates "
            f"(valid rate {result['valid_rate']:.2e}, {result['candidates_per_s']:,.0f} candidates/s, "
            f"{result['seconds']:.1f} s); l1/l2 shares {result['situation_shares']} -> {result['out']}")


def register(sub):
    from . import add_request_parser

    add_request_parser(sub, "data", DataRequest, run, show, help="generate a levelled training dataset")
