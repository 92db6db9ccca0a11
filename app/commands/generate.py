"""``throwing generate``: motions from a trained generator (:func:`training.evaluation.generate`)."""

from __future__ import annotations

from dataclasses import dataclass

from throwing.contract import Request, checkpoint_param, device_param, out_param, param, seed_param
from throwing.errors import COUNT_MAX


@dataclass(frozen=True)
class GenerateRequest(Request):
    """Generate N motions (theta_init, weights, target, z) for a target or a range of targets,
    z ~ U[-1, 1]^d."""

    checkpoint: str | None = checkpoint_param("RUN_DIR or generator.pt (default: the shipped generator)")
    n: int = param(None, "number of motions", "int", lo=1, hi=COUNT_MAX)
    target: float | None = param(None, "one target distance D [m]", "float", optional=True, group="target")
    target_range: tuple | None = param(None, "targets uniform in [A, B] [m]", "float", nargs=2, metavar=("A", "B"),
                                       optional=True, group="target")
    seed: int = seed_param()
    out: str = out_param("output MOTIONS.npz")
    allow_extrapolation: bool = param(False, "allow targets outside the range the generator was trained on", "bool")
    device: str = device_param("torch device: cpu or cuda")


def run(req: GenerateRequest) -> dict:
    from throwing.errors import UserError
    from training.evaluation import generate

    if (req.target is None) == (req.target_range is None):
        raise UserError("give exactly one of --target D or --target-range A B")
    out = generate(req.checkpoint, req.n, req.out, target=req.target, target_range=req.target_range,
                   seed=req.seed, allow_extrapolation=req.allow_extrapolation, device=req.device)
    return {"n": req.n, "out": str(out)}


def show(result, as_json) -> str:
    from throwing.fileio import json_text

    return json_text(result) if as_json else f"{result['n']} motions -> {result['out']}"


def register(sub):
    from . import add_request_parser

    add_request_parser(sub, "generate", GenerateRequest, run, show, help="generate motions with a trained generator")
