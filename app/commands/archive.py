"""``throwing archive``: the planner's archive of plans (:mod:`search.plan_store`, one SQLite file).

Actions (each a typed request below):

- ``list``: the newest plans as a table (or JSON) and the archive's counts;
- ``export``: every plan to a JSON-lines or .npz file (atomically; never onto the archive itself);
- ``prune``: remove plans by count, age or MuJoCo's verdict, then compact the file.

None of them creates an archive: a path that does not exist is a one-line error (a typo should not
leave an empty archive behind, nor report "0 plans" as if that were the answer).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from throwing.contract import Request, param
from throwing.errors import COUNT_MAX

#: Where the planner keeps its archive unless told otherwise.
DEFAULT_ARCHIVE = "out/archive.sqlite"
#: The values of the --solved / --clean filters.
FILTERS = ("any", "yes", "no")
FORMATS = ("jsonl", "npz")  # search.plan_store.FORMATS (the tests hold them equal)
_SECONDS_PER_DAY = 86_400.0


def _archive_param():
    return param(DEFAULT_ARCHIVE, "the archive (an SQLite file the planner writes)", "str", metavar="PATH")


@dataclass(frozen=True)
class ListRequest(Request):
    """The archive's newest plans (id, time, room, target, solved, clean on MuJoCo, landing,
    evaluations, method) and how many it holds, solved and clean."""

    archive: str = _archive_param()
    limit: int = param(20, "plans shown, newest first (0: all)", "int", lo=0, hi=COUNT_MAX)
    solved: str = param("any", "only plans (not) solved on the search backend", "choice", choices=FILTERS)
    clean: str = param("any", "only plans (not) clean on MuJoCo (no: judged and refused)", "choice",
                       choices=FILTERS)


@dataclass(frozen=True)
class ExportRequest(Request):
    """Write every plan of the archive, oldest first, to one file: JSON lines (one object per plan)
    or .npz (motions (M, 33), targets, solved, clean and the rows as JSON in 'meta'). The file is
    written atomically; it may not be the archive itself."""

    archive: str = _archive_param()
    out: str | None = param(None, "the file to write", "str", metavar="FILE")
    format: str | None = param(None, "jsonl or npz (default: npz for a name ending in .npz, else jsonl)",
                               "choice", choices=FORMATS, optional=True)


@dataclass(frozen=True)
class PruneRequest(Request):
    """Remove plans from the archive: those beyond the newest --keep, those older than
    --older-than-days, those not clean on MuJoCo (--not-clean); a plan meeting any criterion goes.
    Then the file is compacted. Other processes may go on writing meanwhile."""

    archive: str = _archive_param()
    keep: int | None = param(None, "keep only the newest N plans (the last recorded)", "int", lo=0, hi=COUNT_MAX,
                             optional=True, metavar="N")
    older_than_days: float | None = param(None, "remove plans recorded more than D days ago", "float", lo=0,
                                          hi=1e6, optional=True, metavar="D")
    not_clean: bool = param(False, "remove plans not judged clean on MuJoCo (refused, or never judged)", "bool")

    def check(self):
        if self.keep is None and self.older_than_days is None and not self.not_clean:
            self.fail("keep", "or --older-than-days or --not-clean is needed (prune needs a criterion)")


# ---------------------------------------------------------------------------- calls
def _open(path):
    from search.plan_store import PlanStore

    return PlanStore(path, create=False)


def _flag(value: str):
    return None if value == "any" else value == "yes"


def list_plans(req: ListRequest):
    with _open(req.archive) as store:
        solved, clean = _flag(req.solved), _flag(req.clean)
        rows = store.rows(limit=req.limit or None, solved=solved, clean=clean)
        counts = {"plans": store.count(), "solved": store.count(solved=True), "clean": store.count(clean=True),
                  "matching": store.count(solved=solved, clean=clean)}
    return {"archive": req.archive, "filters": {"solved": req.solved, "clean": req.clean}, "counts": counts,
            "rows": rows}


def export(req: ExportRequest):
    from pathlib import Path

    from throwing.fileio import check_output

    fmt = req.format or ("npz" if req.out.endswith(".npz") else "jsonl")
    archive = Path(req.archive)
    with _open(archive) as store:
        # the archive is an input (and so are its -wal / -shm files): never written over
        out = check_output(req.out, inputs=[archive] + [Path(str(archive) + s) for s in ("-wal", "-shm", "-journal")],
                           what="--out")
        n = store.export(out, fmt)
    return {"archive": req.archive, "out": str(out), "format": fmt, "plans": n}


def prune(req: PruneRequest):
    older = None if req.older_than_days is None else req.older_than_days * _SECONDS_PER_DAY
    with _open(req.archive) as store:
        removed = store.prune(keep=req.keep, older_than_s=older, not_clean=req.not_clean)
        left = store.count()
    return {"archive": req.archive, "removed": removed, "left": left}


# ---------------------------------------------------------------------------- show
def _yes_no(v):
    return "-" if v is None else ("yes" if v else "no")


def _metres(v):
    return "-" if v is None else f"{v:.3f}"


def show_list(result, as_json):
    from throwing.fileio import json_text

    if as_json:
        return json_text(result)
    lines = [f"{'id':>7}  {'time':<16}  {'room':<28} {'target':>6}  {'solved':<6} {'clean':<5} "
             f"{'landing':>7} {'mujoco':>7} {'evals':>8}  method"]
    for r in result["rows"]:
        name = str(r["situation"].get("name", "-"))[:28]
        lines.append(f"{r['id']:>7}  {time.strftime('%Y-%m-%d %H:%M', time.localtime(r['created'])):<16}  "
                     f"{name:<28} {r['target']:6.3f}  {_yes_no(r['solved']):<6} {_yes_no(r['clean_on_mujoco']):<5} "
                     f"{_metres(r['landing_x']):>7} {_metres(r['landing_x_mujoco']):>7} {r['evaluations']:>8}  "
                     f"{r['method']}")
    c = result["counts"]
    filtered = result["filters"] != {"solved": "any", "clean": "any"}
    lines.append(f"{len(result['rows'])} shown" + (f" of {c['matching']} matching" if filtered else "")
                 + f"; {result['archive']} holds {c['plans']} plans, {c['solved']} solved, "
                 f"{c['clean']} clean on MuJoCo")
    return "\n".join(lines)


def show_export(result, as_json):
    from throwing.fileio import json_text

    if as_json:
        return json_text(result)
    return f"wrote {result['plans']} plans ({result['format']}) to {result['out']}"


def show_prune(result, as_json):
    from throwing.fileio import json_text

    if as_json:
        return json_text(result)
    return f"removed {result['removed']} plans from {result['archive']}; {result['left']} left"


@dataclass(frozen=True)
class SeedRequest(Request):
    """Write the planner's seed throws: --n stored throws of a dataset drawn at random (--seed), as
    float32 motions (a few MB; the shipped file is made from out/data_paper.npz with the defaults)."""

    data: str = param("out/data_paper.npz", "the dataset to draw from (make data-paper)", "str", metavar="NPZ")
    n: int = param(30_000, "throws", "int", lo=1, hi=10_000_000)
    seed: int = param(0, "seed of the draw", "int", lo=0, hi=2**32 - 1)
    out: str | None = param(None, "the seed file (default: the shipped one, search/archive_seed.npz)", "str",
                            optional=True, metavar="NPZ")


def seed(req: SeedRequest):
    from pathlib import Path

    from search import archive as archive_mod
    from throwing import fileio
    from throwing.errors import UserError

    data = Path(req.data)
    if not data.is_file():
        raise UserError(f"--data {data} does not exist or is not a file (make data-paper)")
    out = Path(req.out) if req.out else archive_mod.SEED_FILE
    fileio.check_output(out, inputs=[data], what="--out")
    return archive_mod.build_seed(data, out, req.n, req.seed)


def show_seed(result, as_json):
    from throwing.fileio import json_text

    return json_text(result) if as_json else (f"{result['n']:,} seed throws (seed {result['seed']}, sha256 "
                                              f"{result['sha256']}) -> {result['out']}")


def register(sub):
    from . import add_action_parsers

    add_action_parsers(sub, "archive", "the planner's archive of plans: list, export, prune, seed", __doc__, [
        ("list", ListRequest, list_plans, show_list, "the newest plans and the counts"),
        ("export", ExportRequest, export, show_export, "every plan to a JSON-lines or .npz file"),
        ("prune", PruneRequest, prune, show_prune, "remove plans by count, age or MuJoCo's verdict"),
        ("seed", SeedRequest, seed, show_seed, "write the planner's seed throws"),
    ])
