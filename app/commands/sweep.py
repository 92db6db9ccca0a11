"""``throwing sweep``: the geometry / weight-range measurement behind the spec's defaults
(:mod:`training.sweep`; ``make sweep``)."""

from __future__ import annotations

from dataclasses import dataclass

from throwing.contract import Request, param, seed_param
from throwing.errors import COUNT_MAX


@dataclass(frozen=True)
class SweepRequest(Request):
    """Measure how the free choices of the task (shoulder height, weight range) change the dataset
    recipe: valid rate, rate in the rarest bin, and the share of valid throws that satisfy the
    paper's situations l1 / l2. The evidence behind the spec's defaults."""

    n: int = param(1_000_000, "candidates per row", "int", lo=1, hi=COUNT_MAX)
    seed: int = seed_param(default=1)
    json: bool = param(False, "print the grid's rows as JSON (the studies print text)", "bool")
    dt: bool = param(False, "only the sampling-interval study", "bool")
    offset: bool = param(False, "only the bowl-normal comparison (+pi/2 vs -pi/2)", "bool")


def _grid_line(r) -> str:
    a = r["weight_range"][1]
    return (f"h={r['shoulder_height']:.1f} m  w=[-{a}, {a})  valid {r['valid_rate']:.2e}  last 5 cm "
            f"{r['rate_last_5cm']:.2e}  l1 {r['share_l1']:.3f}  l2 {r['share_l2']:.3f}")


def run(req: SweepRequest) -> dict:
    """The study asked for; the grid's rows are printed as they are measured (each takes seconds),
    unless --json."""
    from training import sweep

    if req.dt:
        return {"study": "dt", "rows": sweep.dt_study(req.n, req.seed)}
    if req.offset:
        return {"study": "offset", "rows": sweep.offset_study(req.n, req.seed)}
    each = None if req.json else (lambda r: print(_grid_line(r), flush=True))
    return {"study": "grid", "rows": sweep.grid(req.n, req.seed, each)}


def show(result, as_json) -> str:
    from throwing.fileio import json_text

    rows = result["rows"]
    if result["study"] == "dt":
        return "\n".join(f"dt={r['dt'] * 1000:g} ms  |landing - landing(1 ms)| median {r['median_cm']:.2f} cm  "
                         f"p90 {r['p90_cm']:.2f} cm" for r in rows)
    if result["study"] == "offset":
        return "\n".join(f"bowl_normal_offset={r['bowl_normal_offset']:+.4f}  valid {r['valid_rate']:.2e}  "
                         f"last 5 cm {r['rate_last_5cm']:.2e}  l1 {r['share_l1']:.3f}  l2 {r['share_l2']:.3f}"
                         for r in rows)
    return json_text(rows) if as_json else ""  # the grid's text rows were printed as they came


def register(sub):
    from . import add_request_parser

    add_request_parser(sub, "sweep", SweepRequest, run, show,
                       help="the geometry / weight-range measurement behind the spec's defaults")
