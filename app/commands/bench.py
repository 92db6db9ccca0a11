"""``throwing bench``: each stage's throughput beside a baseline measured in the same run
(:func:`app.bench.run`); a table, ``--json`` everything, ``--out`` the JSON too."""

from __future__ import annotations

from dataclasses import dataclass

from app.bench import GROUPS
from throwing.contract import Request, out_param, param


@dataclass(frozen=True)
class BenchRequest(Request):
    """Measure each stage's throughput beside a baseline measured in the same run (naive per-motion
    loop, per-step MuJoCo loop, ...)."""

    quick: bool = param(False, "small sizes (a smoke run, not for quoting)", "bool")
    only: str | None = param(None, f"run only these row groups ({', '.join(GROUPS)}; default all)", "str",
                             optional=True, metavar="GROUP,...")
    json: bool = param(False, "print JSON instead of the table", "bool")
    out: str | None = out_param("also write the JSON to this file", required=False)

    def groups(self) -> list | None:
        """The row groups of --only (None: all)."""
        return None if self.only is None else [g.strip() for g in self.only.split(",") if g.strip()]

    def check(self):
        only = self.groups()
        if only is not None and (not only or any(g not in GROUPS for g in only)):
            self.fail("only", f"{self.only!r}: name row groups among {', '.join(GROUPS)}")


def run(req: BenchRequest) -> dict:
    from app import bench
    from throwing import fileio

    if req.out:
        fileio.check_output(req.out, what="--out")
    result = bench.run(quick=req.quick, only=req.groups())
    if req.out:
        fileio.save_json(req.out, result)
    return result


def show(result, as_json) -> str:
    from app.bench import format_table
    from throwing.fileio import json_text

    return json_text(result) if as_json else format_table(result)


def register(sub):
    from . import add_request_parser

    add_request_parser(sub, "bench", BenchRequest, run, show, help="measure throughput of each stage against baselines")
