"""``throwing serve``: the planning service (HTTP JSON API) and the studio in the browser
(:func:`app.service.serve`). It prints its address and serves until stopped."""

from __future__ import annotations

import argparse
from dataclasses import dataclass

from throwing.contract import Request, param

from .archive import DEFAULT_ARCHIVE

#: app.service.TIME_LIMIT and CLIENT_TIMEOUT [s], kept here without importing the service
#: (tests/test_service.py holds them equal).
TIME_LIMIT = 10.0
CLIENT_TIMEOUT = 10.0


@dataclass(frozen=True)
class ServeRequest(Request):
    """Serve POST /plan, POST /simulate, GET /situations, /spec, /health and the studio at / (draw a
    room, press Plan, watch the throw). Binds to 127.0.0.1 unless --host says otherwise, and answers
    only requests for its own host names (--allow-host adds one)."""

    host: str = param("127.0.0.1", "address to bind (the default: this machine only)", "str")
    port: int = param(8000, "port", "int", lo=0, hi=65535)
    allow_host: list | None = param(None, "also answer requests whose Host is NAME (repeatable; '*': any). By default "
                                          "only 127.0.0.1, localhost, [::1] and --host: a web page that points its "
                                          "own DNS name at this machine cannot reach the service", "str",
                                    optional=True, nargs="append", metavar="NAME")
    # a shipped name only (no RUN_DIR)
    checkpoint: str | None = param(None, "a shipped generator (default: the default generator)", "str",
                                   optional=True)
    workers: int = param(2, "searches run at once", "int", lo=1, hi=64)
    queue: int = param(16, "searches that may wait; beyond them the service answers 503", "int", lo=0, hi=10_000)
    threads: bool = param(False, "run the searches in threads of the server process instead of --workers processes "
                                 "(less memory, less parallel: the searches hold the GIL)", "bool")
    archive: str = param(DEFAULT_ARCHIVE, "the plans' archive (an SQLite file, made where missing, its folder too "
                                          "for the default): every plan is recorded there, and its clean plans join "
                                          "the seed throws the planner starts from; 'none': keep none", "str",
                         metavar="PATH")
    time_limit: float = param(TIME_LIMIT, "seconds one /plan may search", "float", lo=0, lo_open=True, hi=3600)
    client_timeout: float = param(CLIENT_TIMEOUT, "seconds a client may take to send a request's headers, and again "
                                                  "its body; slower connections are closed", "float", lo=0,
                                  lo_open=True, hi=3600, metavar="SECONDS")
    parent_pid: int | None = param(None, "a process the server dies with ('throwing load' passes its own; not "
                                         "shown in --help)", "int", lo=1, hi=2**31, optional=True)
    json: bool = param(False, "unused: the server prints its address and serves", "bool", cli=False)


def run(req: ServeRequest) -> None:
    from app.service import serve

    serve(req.host, req.port, req.allow_host or (), req.checkpoint, req.workers, req.queue, req.threads, req.archive,
          req.time_limit, req.client_timeout, req.parent_pid)


def show(result, as_json) -> str:
    return ""  # the server printed its address while it served


def register(sub):
    from . import add_request_parser

    p = add_request_parser(sub, "serve", ServeRequest, run, show,
                           help="the planning service (HTTP JSON API) and the studio in the browser",
                           help_overrides={"parent_pid": argparse.SUPPRESS})
    p.set_defaults(json=False)  # no --json: a server has no result to print
