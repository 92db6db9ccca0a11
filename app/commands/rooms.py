"""``throwing rooms``: random rooms, their certification and the shipped splits ``rooms-dev`` / ``rooms-test``.

Actions (each a typed request below):

- ``draw``: rooms from the documented distribution (:data:`throwing.rooms.DISTRIBUTION`), printed or
  written as situation TOML files;
- ``certify``: the offline solver on every room of a split (resumable, local processes or Ray), then
  the split's folder (its rooms, certificates, witness shares, MuJoCo share);
- ``list``: a shipped split's rooms with their witnesses and certificates;
- ``gap``: the gap between the analytic backend and MuJoCo on rooms, term by term;
- ``tune``: the planner's variants on rooms-dev, as suite methods, tabulated;
- ``improve``: self-improvement over rounds (training rooms planned, clean plans kept, measured on rooms-dev).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from throwing.contract import Request, param
from throwing.errors import COUNT_MAX, SEED_MAX, UserError
from throwing.rooms import MAX_DRAW

SPLIT_NAMES = ("rooms-dev", "rooms-test")
EXECUTORS = ("local", "ray")  # search.executors.EXECUTORS (tests hold them equal)


@dataclass(frozen=True)
class DrawRequest(Request):
    """Draw random rooms from the documented distribution (docs/rooms.md) and print them; with
    --out-dir, write each as a situation TOML file (a folder every --situations option reads)."""

    n: int = param(10, "rooms to draw", "int", lo=1, hi=MAX_DRAW)
    seed: int = param(0, "seed of the draw (room i depends only on the seed and i)", "int", lo=0, hi=SEED_MAX)
    start: int = param(0, "index of the first room", "int", lo=0, hi=COUNT_MAX)
    prefix: str = param("room", "name prefix of the rooms (letters and digits)", "str")
    out_dir: str | None = param(None, "write the rooms here as NAME.toml (default: print only)", "str",
                                optional=True, metavar="DIR")
    distribution: bool = param(False, "print the distribution's parameters instead", "bool")

    def check(self):
        from throwing.rooms import check_prefix

        check_prefix(self.prefix)


@dataclass(frozen=True)
class CertifyRequest(Request):
    """Certify a split's rooms (the offline solver: stored witnesses, else action-space CMA-ES from the
    nearest stored throws and latent CMA-ES with restarts; then MuJoCo). Resumable: a rerun with the
    same --out-dir certifies only what is missing. Writes OUT_DIR/certs/ROOM.json per room and the
    split's folder OUT_DIR/SPLIT/ (the certified rooms as TOML files and certificates.json)."""

    split: str = param("rooms-dev", "the split: rooms-dev or rooms-test (their seeds and sizes), or a name of "
                                    "your own with --seed and --n", "str", metavar="SPLIT")
    n: int | None = param(None, "rooms to draw (default: the split's)", "int", lo=1, hi=100_000, optional=True)
    seed: int | None = param(None, "seed of the draw (default: the split's)", "int", lo=0, hi=SEED_MAX,
                             optional=True)
    data: str = param("out/data_paper.npz", "the stored throws (witnesses and starts; make data-paper)", "str",
                      metavar="NPZ")
    out_dir: str = param("out/rooms", "results, resumable (OUT_DIR/certs) and the split's folder (OUT_DIR/SPLIT)",
                         "str", metavar="DIR")
    budget: int = param(60_000, "simulated motions the search may spend on a room without a witness", "int",
                        lo=1_000, hi=10_000_000)
    executor: str = param("local", "local processes, or Ray tasks on RAY_ADDRESS", "choice", choices=EXECUTORS)
    workers: int | None = param(None, "processes (default: the core count)", "int", lo=1, hi=256, optional=True)
    install: bool = param(False, "also copy the split's folder into throwing/situations/SPLIT (the shipped one)",
                          "bool")
    quiet: bool = param(False, "no progress bar", "bool")

    def check(self):
        from throwing.situation import NAME_CHARS

        if not (1 <= len(self.split) <= 32 and set(self.split) <= NAME_CHARS and not self.split.startswith(".")):
            self.fail("split", f"must be 1-32 letters, digits and _-.+, got {self.split[:40]!r}")
        if self.split not in SPLIT_NAMES and (self.n is None or self.seed is None):
            self.fail("split", f"'{self.split}' is not a shipped split ({', '.join(SPLIT_NAMES)}): give --seed and --n")
        if self.install and self.split not in SPLIT_NAMES:
            self.fail("install", f"installs a shipped split ({', '.join(SPLIT_NAMES)}) only")


@dataclass(frozen=True)
class ListRequest(Request):
    """A shipped split's rooms: kinds, target, witnesses among the stored throws, how each was
    certified, and whether a throw is clean on MuJoCo."""

    split: str = param("rooms-test", "the split", "choice", choices=SPLIT_NAMES)


@dataclass(frozen=True)
class GapRequest(Request):
    """The gap between the analytic backend and MuJoCo on throws in rooms, term by term: the release
    (time, position, velocity), the landing, and the clutter verdict (the analytic clearance against
    MuJoCo's contacts), over rooms of a split and the stored throws that land near their targets."""

    split: str = param("rooms-dev", "the rooms", "choice", choices=SPLIT_NAMES)
    rooms: int = param(40, "rooms (the split's first)", "int", lo=1, hi=10_000)
    per_room: int = param(50, "stored throws per room (landing within 5 cm of its target)", "int", lo=1,
                          hi=10_000)
    data: str = param("out/data_paper.npz", "the stored throws", "str", metavar="NPZ")
    seed: int = param(0, "seed of the throws' choice", "int", lo=0, hi=SEED_MAX)


@dataclass(frozen=True)
class ImproveRequest(Request):
    """Self-improvement over rounds: each round plans a fresh batch of training rooms (their own draw,
    never a split's) and keeps the clean plans in the archive, then measures the planner on the first
    rooms of rooms-dev. Writes OUT_DIR/improve.json, OUT_DIR/improve.png and the archive after each
    round (OUT_DIR/archive-round-R.sqlite); a rerun resumes after the last finished round."""

    rounds: int = param(3, "rounds after round 0 (the seed throws alone)", "int", lo=1, hi=100)
    rooms_per_round: int = param(60, "training rooms planned per round", "int", lo=1, hi=10_000)
    dev_rooms: int = param(60, "rooms of rooms-dev measured per round", "int", lo=1, hi=10_000)
    seeds: int = param(1, "seeds per rooms-dev room", "int", lo=1, hi=100)
    budget: int = param(6400, "simulated motions per plan", "int", lo=64, hi=25_600)
    out_dir: str = param("out/improve", "the rounds' results and archives", "str", metavar="DIR")
    quiet: bool = param(False, "no progress bar", "bool")


@dataclass(frozen=True)
class TuneRequest(Request):
    """Tune the room planner on rooms-dev (never on rooms-test): its variants
    (:data:`search.tune.VARIANTS`) and any suite baselines, run as suite methods on the same rooms and
    seeds (resumable run files), tabulated by solved share, share clean on MuJoCo and ERT (witnessed
    rooms, rooms without a witness, all rooms)."""

    rooms: int | None = param(None, "the first N rooms of rooms-dev (default all)", "int", lo=1, hi=100_000,
                              optional=True)
    seeds: int = param(3, "seeds per room", "int", lo=1, hi=100)
    variants: str = param("all", "comma-separated planner variants (default all; see search/tune.py)", "str")
    baselines: str = param("", "comma-separated suite methods to run beside them (e.g. dataset-cma)", "str")
    budget: int = param(6400, "simulated motions per run (at most 25,600)", "int", lo=64, hi=25_600)
    workers: int | None = param(None, "processes (default: the core count)", "int", lo=1, hi=256, optional=True)
    out_dir: str = param("out/tune", "the runs (resumable)", "str", metavar="DIR")

    def check(self):
        from search.tune import VARIANTS

        bad = [v for v in self.variant_names() if v not in VARIANTS]
        if bad:
            self.fail("variants", f"unknown variant {bad[0][:40]!r}; known: {', '.join(VARIANTS)}")

    def variant_names(self) -> list[str]:
        from search.tune import VARIANTS

        return list(VARIANTS) if self.variants == "all" else [v for v in self.variants.split(",") if v]


# ---------------------------------------------------------------------------- calls
def tune(req: TuneRequest):
    from search import tune as tune_mod

    out = Path(req.out_dir)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out-dir {out} exists and is not a directory")
    baselines = [b for b in req.baselines.split(",") if b]
    return tune_mod.run(req.rooms, req.seeds, req.variant_names(), baselines, req.budget, req.workers, str(out))


def show_tune(result, as_json):
    from search import tune as tune_mod
    from throwing.fileio import json_text

    if as_json:
        return json_text(result)
    return tune_mod.format_rows(result["rows"]) + f"\n{result['rooms']} rooms of rooms-dev x {result['seeds']} seeds, " \
        f"budget {result['budget']}"


def draw(req: DrawRequest):
    from throwing import fileio, rooms

    if req.distribution:
        return {"distribution": rooms.DISTRIBUTION.to_dict()}
    got = rooms.draw(req.n, req.seed, req.prefix, start=req.start)
    if req.out_dir is not None:
        fileio.check_parent_folder(req.out_dir, "--out-dir")  # f/sub with f a file: one line, not NotADirectoryError
        out = fileio.check_output_dir(req.out_dir, what="--out-dir", names=[f"{r.name}.toml" for r in got])
        with fileio.outputs_in(out):  # every room file, or none (a full disk leaves no part of the set)
            for r in got:
                fileio.save_text(out / f"{r.name}.toml", r.situation.to_toml())
    return {"rooms": [{"name": r.name, "target": r.target, "kinds": list(r.kinds) + (["flat"] if r.flat else []),
                       "description": r.situation.description, "situation": r.situation.to_toml_dict()} for r in got],
            "out_dir": req.out_dir}


def certify(req: CertifyRequest):
    import shutil

    from search import rooms as certification
    from throwing import rooms
    from throwing.situation import BUILTIN_DIR

    base = certification.SPLITS.get(req.split, {"prefix": "room"})
    seed = base["seed"] if req.seed is None else req.seed
    n = base["n"] if req.n is None else req.n
    out = Path(req.out_dir)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out-dir {out} exists and is not a directory")
    data = Path(req.data)
    if not data.is_file():
        raise UserError(f"--data {data} does not exist or is not a file (make data-paper)")
    drawn = rooms.draw(n, seed, base["prefix"])
    cfg = certification.Certifier(budget=req.budget)
    from throwing import fileio

    out.mkdir(parents=True, exist_ok=True)
    with fileio.output_lock(out):  # two certifications of one OUT_DIR would both redo every room
        results, resumed = certification.certify_rooms(drawn, data, out, cfg, req.executor, req.workers,
                                                       progress=not req.quiet)
    meta = {"split": req.split, "seed": seed, "n": n, "certifier": cfg.to_dict(),
            "data": certification.data_identity(data)}
    folder = out / req.split
    keep = certification.select(results, base.get("witnessed"), base.get("no_witness"))
    meta["quotas"] = {"witnessed": base.get("witnessed"), "no_witness": base.get("no_witness")}
    summary = certification.write_split(drawn, results, folder, meta, keep)
    installed = None
    if req.install:
        target = BUILTIN_DIR / req.split
        if target.exists():
            shutil.rmtree(target)
        shutil.copytree(folder, target)
        installed = str(target)
    return {"split": req.split, "seed": seed, "n": n, "resumed": resumed, "folder": str(folder),
            "installed": installed, "drawn_summary": certification.summary(results), **summary}


def list_split(req: ListRequest):
    from search import rooms as certification
    from throwing.situation import BUILTIN_DIR

    folder = BUILTIN_DIR / req.split
    if not (folder / certification.CERTIFICATE_FILE).is_file():
        raise UserError(f"{req.split} is not shipped in this checkout ({folder} has no certificates; make rooms)")
    body = json.loads((folder / certification.CERTIFICATE_FILE).read_text())
    return {"split": req.split, "summary": body["summary"], "drawn": body.get("drawn"),
            "rooms": [r for r in body["rooms"] if r.get("in_split", r["certified"])]}


def improve(req: ImproveRequest):
    from search import improve as improve_mod

    out = Path(req.out_dir)
    if out.exists() and not out.is_dir():
        raise UserError(f"--out-dir {out} exists and is not a directory")
    return improve_mod.run(out, req.rounds, req.rooms_per_round, req.dev_rooms, req.seeds, req.budget,
                           progress=not req.quiet)


def show_improve(result, as_json):
    from throwing.fileio import json_text

    if as_json:
        return json_text(result)
    lines = ["| round | training rooms | archive plans (clean) | solved | clean on MuJoCo | ERT | median s |",
             "|---|---|---|---|---|---|---|"]
    for r in result["rounds"]:
        ert = "-" if r["ert"] is None else f"{r['ert']:,.0f}"
        lines.append(f"| {r['round']} | {r['training_rooms']} | {r['archive_plans']} ({r['archive_clean']}) | "
                     f"{r['solved']}/{r['runs']} | {r['clean']}/{r['solved']} | {ert} | {r['seconds_median']:.2f} |")
    return "\n".join(lines)


def gap(req: GapRequest):
    from search import gap as gap_mod

    return gap_mod.measure(req.split, req.rooms, req.per_room, req.data, req.seed)


# ---------------------------------------------------------------------------- show
def show_draw(result, as_json):
    from throwing.fileio import json_text

    if as_json or "distribution" in result:
        return json_text(result)
    lines = [f"{r['name']:<40} {r['target']:.3f} m  {r['description']}" for r in result["rooms"]]
    if result["out_dir"]:
        lines.append(f"wrote {len(result['rooms'])} rooms to {result['out_dir']}")
    return "\n".join(lines)


def show_certify(result, as_json):
    from throwing.fileio import json_text

    if as_json:
        return json_text(result)
    d = result["drawn_summary"]
    return (f"{result['split']}: {d['drawn']} rooms drawn (seed {result['seed']}), {d['certified']} certified, "
            f"{d['left_out']} left out ({d['no_witness']} certified without a stored witness); the split keeps "
            f"{result['certified']}: {result['no_witness']} without a witness "
            f"({100 * (result['no_witness_share'] or 0):.1f} %), {result['certified_mujoco']} certified on MuJoCo "
            f"({100 * (result['certified_mujoco_share'] or 0):.1f} %); {result['resumed']} resumed -> "
            f"{result['folder']}" + (f" (installed in {result['installed']})" if result["installed"] else ""))


def show_list(result, as_json):
    from throwing.fileio import json_text

    if as_json:
        return json_text(result)
    lines = [f"{'room':<44} {'target':>6} {'witnesses':>9} {'share':>8}  mujoco  certificate"]
    for r in result["rooms"]:
        share = "-" if r["share"] is None else f"{100 * r['share']:.2f}%"
        lines.append(f"{r['name']:<44} {r['target']:6.3f} {r['witnesses']:9d} {share:>8}  "
                     f"{'clean' if r['mujoco']['clean'] else 'no':<6}  {r['certificate']['how'][:60]}")
    s, d = result["summary"], result.get("drawn") or result["summary"]
    lines.append(f"{s['certified']} rooms, {s['no_witness']} without a stored witness, {s['certified_mujoco']} "
                 f"certified on MuJoCo; of the {d['drawn']} drawn, {d['left_out']} had no certificate")
    return "\n".join(lines)


def show_gap(result, as_json):
    from search import gap as gap_mod
    from throwing.fileio import json_text

    return json_text(result) if as_json else gap_mod.format_table(result)


def register(sub):
    from . import add_action_parsers

    add_action_parsers(sub, "rooms", "random rooms: draw, certify, list the splits, the simulators' gap", __doc__, [
        ("draw", DrawRequest, draw, show_draw, "draw random rooms"),
        ("certify", CertifyRequest, certify, show_certify, "certify a split's rooms (resumable) and write its folder"),
        ("list", ListRequest, list_split, show_list, "a shipped split's rooms"),
        ("gap", GapRequest, gap, show_gap, "analytic vs MuJoCo on throws in rooms, term by term"),
        ("tune", TuneRequest, tune, show_tune,
         "the planner's variants on rooms-dev (never rooms-test), beside suite baselines"),
        ("improve", ImproveRequest, improve, show_improve,
         "self-improvement over rounds: plan training rooms, keep the clean plans, measure on rooms-dev"),
    ])
