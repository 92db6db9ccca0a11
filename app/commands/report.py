"""``throwing report`` and ``throwing diversity-sheet`` (:mod:`app.report`): the reproduction report
assembled from the stage outputs, and several latent samples for one target rendered side by side.
"""

from __future__ import annotations

from dataclasses import dataclass

from throwing.contract import Request, checkpoint_param, out_param, param, seed_param


@dataclass(frozen=True)
class ReportRequest(Request):
    """Assemble the reproduction report from the files the stage commands wrote (see 'make report')."""

    inputs: str = param("out/report", "folder with the stage outputs", "str")
    out: str = param("reports/REPORT.md", "report path", "str")
    data: str = param("out/data.npz", "default dataset (for its metadata)", "str")
    data_paper: str | None = param(None, "paper-scale dataset, if built", "str", optional=True)
    note: str | None = param(None, "a sentence added to the report's introduction", "str", optional=True)
    figures: str = param("figures", "figure folder name, beside the report", "str")


@dataclass(frozen=True)
class DiversityRequest(Request):
    """Render N generated throws for the same target (different z) into one PNG."""

    out: str = out_param("output PNG")
    target: float = param(1.1, "target [m]", "float")
    n: int = param(6, "number of samples, even", "int", lo=2, hi=1000)
    seed: int = seed_param("seed of the latent samples")
    checkpoint: str | None = checkpoint_param()
    allow_extrapolation: bool = param(False, "allow a target outside the range the generator was trained on",
                                      "bool")

    def check(self):
        if self.n % 2:
            self.fail("n", "must be an even number >= 2")


def report(req: ReportRequest) -> dict:
    from app.report import build_checked

    return {"out": str(build_checked(req.inputs, req.out, data=req.data, data_paper=req.data_paper,
                                     title_note=req.note or "", figures=req.figures))}


def diversity(req: DiversityRequest) -> dict:
    from app.report import diversity_sheet

    return {"out": str(diversity_sheet(req.out, req.target, req.n, req.seed, req.checkpoint,
                                       req.allow_extrapolation))}


def show(result, as_json) -> str:
    from throwing.fileio import json_text

    return json_text(result) if as_json else f"wrote {result['out']}"


def register(sub):
    from . import add_request_parser

    add_request_parser(sub, "report", ReportRequest, report, show,
                       help="assemble reports/REPORT.md from the stage outputs")
    add_request_parser(sub, "diversity-sheet", DiversityRequest, diversity, show,
                       help="render several latent samples for one target")
