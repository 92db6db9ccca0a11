"""``throwing sensitivity``: how precise a generator must be (stored throws moved by noise) and how
closely a generator's landings follow its target condition (:func:`training.ablation.sensitivity`,
:func:`training.ablation.conditioning`; the evidence in reports/GENERATORS.md)."""

from __future__ import annotations

from dataclasses import dataclass

from throwing.contract import Request, param, seed_param
from throwing.errors import COUNT_MAX


@dataclass(frozen=True)
class SensitivityRequest(Request):
    """How precise a generator must be: the stored throws of each DATA.npz moved by Gaussian noise of
    0.1-10 % of each dimension's range, simulated on the analytic backend (median landing shift,
    mean error, share still valid). How closely a generator follows its condition: the correlation
    and slope of landing on target over generated throws (1 and 1: it lands on its condition)."""

    data: tuple = param((), "datasets whose stored throws to move by noise", "str", nargs="*", positional=True,
                        metavar="DATA.npz")
    checkpoint: list | None = param(None, "a generator whose conditioning to measure (a shipped name or a RUN_DIR; "
                                          "repeat for several)", "str", optional=True, nargs="append",
                                    metavar="NAME|RUN_DIR")
    n: int = param(None, "throws per measurement (default: 2,000 stored throws per dataset, 1,000 generated per "
                         "generator)", "int", lo=1, hi=COUNT_MAX, optional=True)
    seed: int = seed_param()

    def check(self):
        if not self.data and not self.checkpoint:
            self.fail("data", "or `checkpoint`: give at least one")


def run(req: SensitivityRequest) -> dict:
    from training.ablation import conditioning, sensitivity
    from training.generators import load_generator

    out = {"sensitivity": [], "conditioning": []}
    for path in req.data:
        kw = {} if req.n is None else {"n": req.n}
        out["sensitivity"].append({"data": str(path), "rows": sensitivity(path, seed=req.seed, **kw)})
    for name in req.checkpoint or ():
        kw = {} if req.n is None else {"n": req.n}
        out["conditioning"].append({"checkpoint": str(name), **conditioning(load_generator(name), seed=req.seed, **kw)})
    return out


def show(result: dict, as_json: bool) -> str:
    from throwing.fileio import json_text

    if as_json:
        return json_text(result)
    lines = [f"{d['data']}: noise {r['noise_fraction_of_range'] * 100:g} % of range -> median shift "
             f"{r['median_shift_cm']:.1f} cm, mean error {r['mean_error_pct']:.1f} %, valid {r['valid_pct']:.0f} %"
             for d in result["sensitivity"] for r in d["rows"]]
    num = lambda v: "n/a" if v is None else f"{v:.3f}"  # noqa: E731 (None: too few throws released)
    lines += [f"{c['checkpoint']}: landing vs target over the generated throws: corr {num(c['condition_corr'])}, "
              f"slope {num(c['condition_slope'])}" for c in result["conditioning"]]
    return "\n".join(lines)


def register(sub):
    from . import add_request_parser

    add_request_parser(sub, "sensitivity", SensitivityRequest, run, show,
                       help="how precise a generator must be, and how closely one follows its target")
