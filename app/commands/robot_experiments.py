"""``throwing robot-experiments``: the paper's real-robot Tables III and IV on the servo robot, and
a correction table beyond the paper (:func:`search.robot.run`) -> OUT_DIR and, with --report, a
Markdown report (``make robot-experiments`` runs ``throwing robot`` for the measurement first)."""

from __future__ import annotations

from dataclasses import dataclass

from throwing.contract import Request, checkpoint_param, param


@dataclass(frozen=True)
class RobotExperimentsRequest(Request):
    """The paper's real-robot Tables III and IV on the servo robot, and the correction table
    (reports/ROBOT.md)."""

    out_dir: str = param("out/robot", "output folder", "str")
    report: str | None = param(None, "also write this Markdown report (e.g. reports/ROBOT.md)", "str", optional=True)
    measure: str | None = param(None, "robot.json of 'throwing robot' to quote in the report", "str", optional=True)
    checkpoint: str | None = checkpoint_param()
    json: bool = param(False, "no --json: the tables go to the report and OUT_DIR", "bool", cli=False)


def run(req: RobotExperimentsRequest) -> dict:
    """The experiments' result (also written to OUT_DIR/robot_experiments.json); progress is printed."""
    from search import robot

    return robot.run(req.out_dir, req.report, req.measure, req.checkpoint)


def show(result, as_json) -> str:
    return ""  # the progress lines name what was written


def register(sub):
    from . import add_request_parser

    add_request_parser(sub, "robot-experiments", RobotExperimentsRequest, run, show,
                       help="the paper's real-robot Tables III and IV on the servo robot -> reports/ROBOT.md"
                       ).set_defaults(json=False)
