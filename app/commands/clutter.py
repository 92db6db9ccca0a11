"""``throwing clutter``: the clutter battery (``throwing/situations/clutter/``, :mod:`search.clutter`):
witness counts and certificates, and the pictures of its throws.

Actions (each a typed request below):

- ``table``: per cell, the stored throws that solve it and their share (``make clutter-table``);
- ``certify``: search a certificate (a throw that solves it) for cells without a witness, a few
  thousand evaluations each, and add them to the certificate file;
- ``render``: the certificates (and a suite's found throws) drawn on both backends, as PNGs.
"""

from __future__ import annotations

from dataclasses import dataclass

from throwing.contract import Request, param
from throwing.errors import COUNT_MAX


def _data_param():
    return param("out/data_paper.npz", "the stored throws", "str")


@dataclass(frozen=True)
class TableRequest(Request):
    """Per cell of the clutter battery: the stored throws that solve it (witnesses: valid on the
    analytic backend, objective exactly 0, landing window included) and their share."""

    data: str = _data_param()
    json: bool = param(False, "print JSON", "bool")


@dataclass(frozen=True)
class CertifyRequest(Request):
    """Search a certificate for each cell (action-space CMA-ES from the stored throws nearest to
    solving it) and add those found to the certificate file,
    throwing/situations/clutter/certificates.json."""

    cells: tuple = param((), "the cells (default: every cell without a witness)", "str", nargs="*",
                         positional=True)
    data: str = _data_param()
    budget: int = param(4000, "evaluations per start", "int", lo=1, hi=COUNT_MAX)
    starts: int = param(8, "stored throws to start from", "int", lo=1, hi=COUNT_MAX)
    sigma: float = param(0.05, "CMA-ES step size, of each range", "float", lo=0, lo_open=True)
    via: list | None = param(None, "solve at these targets first, each started from the last solution", "float",
                             optional=True, nargs="+", metavar="D")
    json: bool = param(False, "no --json: each cell's line is printed as it is searched", "bool", cli=False)


@dataclass(frozen=True)
class RenderRequest(Request):
    """Draw the certificate of every cell without a witness on both backends (MuJoCo with the solids
    as geoms), and with --runs the first solved seed of each of --methods on those cells."""

    out_dir: str = param("reports/figures/clutter", "the PNG folder", "str")
    runs: str | None = param(None, "a suite's runs/ folder (also draw its found throws)", "str", optional=True)
    methods: tuple = param((), "the suite methods whose throws to draw", "str", nargs="*")
    json: bool = param(False, "no --json: each picture's line is printed as it is drawn", "bool", cli=False)


# ---------------------------------------------------------------------------- calls
def table(req: TableRequest) -> list[dict]:
    import sys
    import time

    from search import clutter
    from training.dataset import load_dataset

    th, w, x, _ = load_dataset(req.data)
    t0 = time.perf_counter()
    rows = clutter.witness_counts(clutter.clutter_cells(), (th, w, x))
    print(f"{len(rows)} cells, {sum(r['witnesses'] == 0 for r in rows)} without a witness, "
          f"{time.perf_counter() - t0:.0f} s", file=sys.stderr)
    return rows


def certify(req: CertifyRequest) -> dict:
    """{cell: certificate or None} of the cells searched; the certificates found are saved. Progress
    (one line per cell, and per failed start on stderr) is printed as it goes."""
    import time

    from search import clutter
    from training.dataset import load_dataset

    th, w, x, _ = load_dataset(req.data)
    cells = clutter.clutter_cells()
    chosen = clutter.clutter_cells(cells=list(req.cells)) if req.cells else cells  # an unknown cell: an error
    if not req.cells:
        zero = {r["cell"] for r in clutter.witness_counts(chosen, (th, w, x)) if r["witnesses"] == 0}
        chosen = [c for c in chosen if c[0] in zero]
    certs = clutter.load_certificates() if clutter.CERTIFICATES.exists() else {}
    found = {}
    for cid, sit, target in chosen:
        t1 = time.perf_counter()
        cert = clutter.certify_chain(sit, target, (th, w, x), via=req.via or (), starts=req.starts, budget=req.budget,
                                     sigma0=req.sigma)
        print(f"{cid}: {'found, ' + str(cert['evaluations']) + ' evaluations' if cert else 'NOT FOUND'} "
              f"({time.perf_counter() - t1:.0f} s)", flush=True)
        found[cid] = cert
        if cert is not None:
            certs[cid] = cert
    clutter.save_certificates(certs)
    return found


def render(req: RenderRequest) -> list[str]:
    """The PNG paths (each printed as it is drawn)."""
    from search import clutter

    return clutter.render_figures(req.out_dir, req.runs, list(req.methods))


# ---------------------------------------------------------------------------- show
def show_table(rows, as_json) -> str:
    from search.clutter import format_table
    from throwing.fileio import json_text

    return json_text(rows) if as_json else format_table(rows)


def show_printed(result, as_json) -> str:
    return ""  # certify and render print a line per cell or picture as they go


def register(sub):
    from . import add_request_parser

    p = sub.add_parser("clutter", help="the clutter battery: witness counts, certificates, pictures",
                       description="The clutter battery (throwing/situations/clutter): witness counts of its cells "
                                   "on the stored throws, certificates for the cells without a witness, pictures of "
                                   "its throws. Actions: table, certify, render.")
    actions = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    add_request_parser(actions, "table", TableRequest, table, show_table,
                       help="per cell, the stored throws that solve it and their share")
    for name, cls, call, text in (("certify", CertifyRequest, certify, "search certificates for cells without a witness"),
                                  ("render", RenderRequest, render,
                                   "the certificates (and a suite's throws) drawn on both backends")):
        add_request_parser(actions, name, cls, call, show_printed, help=text).set_defaults(json=False)
