"""``throwing robot``: the servo robot measured against the ideal one and the analytic rule on dataset
throws (:func:`throwing.robot.measure`): tracking error per joint, torque peaks against the limits,
the share of saturating throws, landing shift and speed. Writes OUT_DIR/robot.json, robot.png and
robot.npz.
"""

from __future__ import annotations

from dataclasses import dataclass

from throwing.contract import Request, param, seed_param

#: The files the command writes into its folder.
OUTPUTS = ("robot.npz", "robot.json", "robot.png")


@dataclass(frozen=True)
class RobotRequest(Request):
    """Simulate dataset throws on the ideal and the servo robot: tracking error per joint, torque
    peaks against the limits, the share of saturating throws, landing shift, speed (JSON, PNG)."""

    data: str = param(None, "DATA.npz (e.g. from 'throwing data --size 60000 --seed 0')", "str")
    n: int = param(2000, "throws sampled from --data", "int")
    seed: int = seed_param("seed of the sample")
    out_dir: str = param("out/robot", "output folder", "str")
    json: bool = param(False, "print the result as JSON", "bool")

    def check(self):
        if self.n <= 0:
            self.fail("n", f"must be positive, got {self.n}")


def run(req: RobotRequest) -> dict:
    """Measure, write the three files; returns {"measured", "out_dir"}."""
    import numpy as np

    from throwing import fileio
    from throwing.errors import UserError
    from throwing.robot import measure, plot
    from throwing.spec import DEFAULT_SPEC

    out_dir = fileio.check_output_dir(req.out_dir, inputs=[req.data], what="--out-dir", names=OUTPUTS)
    th, w, _ = fileio.load_motions(req.data)
    if len(th) == 0:
        raise UserError(f"motions file {req.data} holds no throws")
    n = min(req.n, len(th))
    sel = np.sort(np.random.default_rng(req.seed).choice(len(th), n, replace=False))
    m = measure(th[sel], w[sel], DEFAULT_SPEC, progress=not req.json)
    m["source"] = str(req.data)
    m["seed"] = req.seed
    out_dir.mkdir(parents=True, exist_ok=True)
    plot(m, out_dir / "robot.png")
    arrays = m.pop("_arrays")
    fileio.save_npz(out_dir / "robot.npz", meta={"seed": req.seed, "source": str(req.data)}, index=sel, **arrays)
    fileio.save_json(out_dir / "robot.json", m)
    return {"measured": m, "out_dir": str(out_dir)}


def show(result, as_json) -> str:
    import json

    from throwing.robot import summary_lines

    m = result["measured"]
    if as_json:
        return json.dumps(m, indent=2)
    return "\n".join(summary_lines(m)) + f"\n-> {result['out_dir']}/robot.json, robot.png, robot.npz"


def register(sub):
    from . import add_request_parser

    add_request_parser(sub, "robot", RobotRequest, run, show,
                       help="measure the servo robot against the ideal one and the analytic rule")
