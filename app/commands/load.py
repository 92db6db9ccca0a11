"""``throwing load``: concurrent clients against a local planning service (:func:`app.load.run`);
a table of latency, errors and memory, ``--json`` everything, ``--out`` the JSON too. Exit 1 on any
error answer, a failed hostile phase or memory beyond its bound."""

from __future__ import annotations

from dataclasses import dataclass

from throwing.contract import Request, out_param, param


@dataclass(frozen=True)
class LoadRequest(Request):
    """Start 'throwing serve' on a free loopback port, then run two phases of CLIENTS concurrent
    clients x PLANS /plan requests each: situation l1 at 1.0 m (a new seed each), then the built-ins
    and the coverage battery at their targets. Prints p50 / p99 / max latency, throughput, errors and
    the server's memory (with its workers) before and after each phase. Then three hostile phases with
    the server's peak memory: 6 bodies of 100 MB (413 each), 600 stalled clients (closed within
    --client-timeout while plans go on), a flood of 1,024 plans from 256 clients (200 or 503 with
    Retry-After). Exit 1 on any error answer, a failed hostile phase or memory beyond its bound."""

    clients: int = param(8, "concurrent clients", "int", lo=1, hi=256)
    plans: int = param(200, "plans per client and phase", "int", lo=1, hi=100_000)
    workers: int = param(2, "the server's search workers", "int", lo=1, hi=64)
    max_seconds: float = param(300.0, "most seconds per phase", "float", lo=0, lo_open=True, hi=86_400)
    l1_only: bool = param(False, "only the warm l1 phase", "bool")
    no_hostile: bool = param(False, "leave out the hostile phases", "bool")
    # a shipped name only (no RUN_DIR)
    checkpoint: str | None = param(None, "the server's generator (a shipped name; default: the default)", "str",
                                   optional=True)
    threads: bool = param(False, "the server's searches in threads, not processes", "bool")
    out: str | None = out_param("also write the JSON here", required=False)
    json: bool = param(False, "print JSON instead of the table", "bool")


def run(req: LoadRequest):
    """The phases' results and the exit status (0: no error answer, every hostile phase passed)."""
    from app import load
    from throwing import fileio

    if req.out:
        fileio.check_output(req.out, what="--out")
    res = load.run(req.clients, req.plans, req.max_seconds, req.workers, mixed=not req.l1_only,
                   checkpoint=req.checkpoint, threads=req.threads,
                   hostile_phases=not (req.no_hostile or req.l1_only))
    if req.out:
        fileio.save_json(req.out, res)
    ok = res["warm_l1"]["errors"] == 0 and res.get("mixed", {}).get("errors", 0) == 0
    return res, 0 if ok and res.get("hostile", {}).get("ok", True) else 1


def show(result, as_json) -> str:
    from app.load import table
    from throwing.fileio import json_text

    return json_text(result) if as_json else table(result)


def register(sub):
    from . import add_request_parser

    add_request_parser(sub, "load", LoadRequest, run, show,
                       help="concurrent clients against a local planning service (latency, errors, memory)")
