"""``throwing evaluate``: the paper's accuracy evaluation of a generator (:func:`training.evaluation.evaluate`)."""

from __future__ import annotations

from dataclasses import dataclass

from throwing.contract import (Request, backend_param, checkpoint_param, device_param, param, refine_steps_param,
                               robot_param, seed_param, temperature_param)
from throwing.errors import COUNT_MAX


@dataclass(frozen=True)
class EvaluateRequest(Request):
    """Generate motions for targets uniform over the target range and simulate them: mean error,
    valid and drop fractions, diversity, a PNG."""

    checkpoint: str | None = checkpoint_param("RUN_DIR or generator.pt (default: the shipped generator)")
    n: int = param(1000, "number of motions (as in the paper)", "int", lo=1, hi=COUNT_MAX)
    backend: str = backend_param()
    seed: int = seed_param()
    out_dir: str | None = param(None, "write evaluation[_BACKEND][_ROBOT][_refineN].json and .png here", "str",
                                optional=True)
    robot: str = robot_param()
    temperature: float | None = temperature_param()
    refine_steps: int = refine_steps_param(doc="beyond the paper: Gauss-Newton landing refinement steps on each "
                                               "generated motion (0 = the paper)")
    device: str = device_param("torch device: cpu or cuda")


def run(req: EvaluateRequest) -> dict:
    from throwing.backends import check_robot_applies
    from training.evaluation import evaluate

    check_robot_applies(req.backend, req.robot)
    return evaluate(req.checkpoint, n=req.n, backend=req.backend, seed=req.seed, out_dir=req.out_dir,
                    device=req.device, refine_steps=req.refine_steps, temperature=req.temperature, robot=req.robot)


def show(r, as_json) -> str:
    from throwing.fileio import json_text

    if as_json:
        return json_text(r)
    d = r["diversity"]
    return (f"{r['n']} motions on {r['backend']}: mean error {r['mean_error_pct']:.2f} % "
            f"({r['mean_error_cm']:.2f} cm), valid {r['valid_fraction']:.1%}, drop {r['drop_fraction']:.1%}, "
            f"diversity std {d['std_mean']:.3f} (nn {d['nn_median']:.3f}) at {d['target']:.2f} m"
            + (f" -> {r['out']}" if "out" in r else ""))


def register(sub):
    from . import add_request_parser

    add_request_parser(sub, "evaluate", EvaluateRequest, run, show,
                       help="evaluate a generator (the paper's accuracy figure)")
