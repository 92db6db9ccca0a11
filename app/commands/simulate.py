"""``throwing simulate``: simulate the motions of an .npz file on a backend and write per-motion results;
with ``--trials K`` (MuJoCo), every motion K times under the spec's trial variation."""

from __future__ import annotations

from dataclasses import dataclass

from throwing.backends import SimulateRequest
from throwing.contract import out_param, param, seed_param
from throwing.errors import COUNT_MAX


@dataclass(frozen=True)
class SimulateCommand(SimulateRequest):
    """Simulate the motions in MOTIONS.npz (theta_init (N, 3), weights (N, 3, J), radians) and write
    per-motion results."""

    motions: str = param(None, "input MOTIONS.npz", "str", positional=True)
    out: str = out_param("output RESULT.npz")
    trajectories: bool = param(False, "also store the full trajectories", "bool")
    trials: int | None = param(None, "run every motion K times with randomised ball, friction, start offset and "
                                     "sensor noise (the spec's trial_* ranges); writes landing mean / std (MuJoCo "
                                     "only)", "int", lo=1, hi=COUNT_MAX, optional=True, metavar="K")
    seed: int = seed_param("seed of the trial variation")

    def check(self):
        super().check()
        if self.trials is not None and self.backend != "mujoco":
            self.fail("trials", "needs `backend` mujoco (the analytic backend has no variation)")


def _summary(result, backend) -> dict:
    import numpy as np

    n = len(result["valid"])
    x = np.asarray(result["landing_x"], dtype=float)
    landed = x[np.isfinite(x)]  # an extreme motion may release with no finite landing
    released = result["released"]
    return {
        "backend": backend,
        "n": n,
        "released": int(released.sum()),
        "valid": int(result["valid"].sum()),
        "valid_fraction": float(result["valid"].mean()) if n else 0.0,
        "landing_x_mean": float(landed.mean()) if landed.size else None,
        "landing_x_min": float(landed.min()) if landed.size else None,
        "landing_x_max": float(landed.max()) if landed.size else None,
    }


def run(req: SimulateCommand) -> dict:
    from throwing import fileio
    from throwing.backends import check_batch, get_backend
    from throwing.spec import DEFAULT_SPEC

    simulate = get_backend(req.backend, req.robot)
    fileio.check_output(req.out, inputs=[req.motions])
    th, w, _ = fileio.load_motions(req.motions)
    if req.trials is not None:
        return _trials(req, th, w)
    check_batch(len(th), req.trajectories)
    result = simulate(th, w, DEFAULT_SPEC, trajectories=req.trajectories)
    meta = {"backend": req.backend, "robot": req.robot, "spec": DEFAULT_SPEC.to_dict(), "source": str(req.motions)}
    fileio.save_npz(req.out, meta=meta, **result)
    summary = _summary(result, req.backend)
    summary["out"] = str(req.out)
    return summary


def _trials(req: SimulateCommand, th, w) -> dict:
    import numpy as np

    from throwing import fileio
    from throwing.backends import check_batch
    from throwing.robot import trials
    from throwing.spec import DEFAULT_SPEC

    check_batch(len(th) * req.trials, what="simulating the trials of")
    r = trials(th, w, req.trials, seed=req.seed, robot=req.robot, spec=DEFAULT_SPEC)
    meta = {"backend": req.backend, "robot": req.robot, "trials": req.trials, "seed": req.seed,
            "spec": DEFAULT_SPEC.to_dict(), "source": str(req.motions)}
    fileio.save_npz(req.out, meta=meta, **r)

    def num(v):
        return float(v) if np.isfinite(v) else None

    rows = [{"index": i, "landing_x_mean": num(r["landing_mean"][i]), "landing_x_std": num(r["landing_std"][i]),
             "released_trials": int(r["released"][i].sum())} for i in range(len(th))]
    return {"n": len(th), "trials": req.trials, "robot": req.robot, "seed": req.seed, "out": str(req.out),
            "motions": rows}


def show(result: dict, as_json: bool) -> str:
    from throwing.fileio import json_text

    if as_json:
        return json_text(result)
    if "trials" not in result:
        return (f"{result['n']} motions on {result['backend']}: {result['released']} released, "
                f"{result['valid']} valid -> {result['out']}")
    lines = []
    for row in result["motions"]:
        m, s = row["landing_x_mean"], row["landing_x_std"]
        txt = "no throw" if m is None else f"{100 * m:.1f} +- {100 * s:.1f} cm"
        lines.append(f"motion {row['index']}: {txt} ({row['released_trials']}/{result['trials']} trials released)")
    lines.append(f"-> {result['out']}")
    return "\n".join(lines)


def register(sub):
    from . import add_request_parser

    add_request_parser(sub, "simulate", SimulateCommand, run, show, help="simulate motions from an .npz file")
