"""Certified random rooms: the benchmark splits ``rooms-dev`` and ``rooms-test`` (``throwing rooms``).

Rooms are drawn from :data:`throwing.rooms.DISTRIBUTION`. Each is *certified* by an offline solver
with a large budget, :func:`certify_room`, asked what a suite cell asks (:func:`throwing.cells.
cell_situation`: objective 0 for the room, a valid throw, a landing inside the room's window):

1. **Witnesses.** The stored throws (``out/data_paper.npz``) that solve the room on the analytic
   backend, counted over the stored throws landing within 3 cm of the target (the suite's and the
   coverage battery's definition, :func:`training.coverage.dataset_share`). A room with a witness
   is certified by it.
2. **Search**, for a room without one: action-space CMA-ES (range-scaled, sigma 0.05 of each range)
   from each of the stored throws nearest to solving the room (:func:`search.clutter.
   nearest_starts`), then latent CMA-ES with IPOP restarts on the default generator, seed after
   seed, until one solves it or :attr:`Certifier.budget` simulated motions are spent.
3. **MuJoCo.** The certificate, and where it is not clean there up to :attr:`Certifier.mujoco_checks`
   other solutions (witnesses, or the search's further solutions), are re-simulated on MuJoCo with
   the room's solids as geoms (:func:`search.engine.mujoco_verdict`: valid, no contact, landing in
   the window). Where none is clean, a short action-space CMA-ES *on MuJoCo* from the best of them
   (:attr:`Certifier.polish_budget`). A room is *certified on MuJoCo* when some throw is clean there.

A room the solver does not certify is counted and left out of the split. Each room's result is
one JSON file, written atomically as it arrives, so an interrupted certification resumes where it
stopped; rooms run on the suite's executors (:mod:`search.executors`: local processes or Ray).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from throwing import fileio
from throwing.errors import UserError
from throwing.contract import FieldError
from throwing.spec import DEFAULT_SPEC

#: Version of the per-room result files; another version is certified again.
CERT_FORMAT = 1
#: The shipped splits: their draw seeds, the rooms drawn, and the quotas of certified rooms they keep
#: in draw order: the first ``witnessed`` rooms that stored throws solve and the first ``no_witness``
#: rooms that none does (the distribution alone gives about an eighth to a fifth of those, so rooms-test draws more rooms; a split is stratified
#: so that a quarter of it has no witness, and every measure is also reported per stratum).
SPLITS = {"rooms-dev": {"seed": 1, "prefix": "dev", "n": 321, "witnessed": 160, "no_witness": 60},
          "rooms-test": {"seed": 2, "prefix": "test", "n": 500, "witnessed": 160, "no_witness": 60}}
#: The file of a split's certificates, beside its room TOML files.
CERTIFICATE_FILE = "certificates.json"


@dataclass(frozen=True)
class Certifier:
    """The offline solver's settings (every number of the certification; part of each result's key)."""

    budget: int = 60_000
    """Most simulated motions the analytic search may spend on one room without a witness."""
    starts: int = 8
    """Stored throws nearest to solving the room that action-space CMA-ES starts from."""
    start_budget: int = 4_000
    """Simulated motions per action-space start."""
    sigma0: float = 0.05
    """Action-space step size, in units of each coordinate's range."""
    latent_budget: int = 6_400
    """Simulated motions per latent CMA-ES run (IPOP restarts inside it)."""
    mujoco_checks: int = 48
    """Most throws (witnesses or solutions) re-simulated on MuJoCo in search of a clean one."""
    polish_budget: int = 768
    """MuJoCo simulations of the polish (action-space CMA-ES on MuJoCo) where no throw is clean."""
    generator: str | None = None
    """The latent search's generator (None: the default)."""

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


CERTIFIER = Certifier()


# ---------------------------------------------------------------------------- worker side
_CACHE: dict = {}
#: Solutions the search collects (over its action-space starts and latent runs) before it stops.
SOLUTIONS_SOUGHT = 4
#: The MuJoCo polish's step size (in units of each coordinate's range) and population.
POLISH_SIGMA, POLISH_POPSIZE = 0.02, 32


def _dataset(path):
    from .worker_cache import load_throws, once

    return once(_CACHE, ("data", str(path)), lambda: load_throws(path))


def _generator(name):
    from training.generators import load_generator

    from .worker_cache import once

    return once(_CACHE, ("gen", name), lambda: load_generator(name, device="cpu"))


def witnesses(data, situation, target, spec=DEFAULT_SPEC):
    """(near (K,) indices of the stored throws landing within 3 cm of the target, ok (K,) bool: which
    of them solve the room's cell situation): :func:`training.coverage.dataset_share`'s count."""
    from throwing.cells import WINDOW, cell_situation
    from training.coverage import satisfies

    th, w, x = data
    near = np.flatnonzero(np.abs(x - target) <= WINDOW)
    ok = satisfies(th[near], w[near], cell_situation(situation), x[near], target, spec)
    return near, ok


def _verdicts(th, w, csit, target):
    from .engine import mujoco_verdict

    v = mujoco_verdict(th, w, csit, target)
    if len(th) == 1:
        v = {k: np.asarray([val]) for k, val in v.items()}
    return v


def _first_clean(th, w, csit, target):
    """(index of the first throw clean on MuJoCo or None, MuJoCo's landings, objectives)."""
    v = _verdicts(th, w, csit, target)
    hit = np.flatnonzero(np.asarray(v["solved"], dtype=bool))
    landing = np.asarray([np.nan if x is None else x for x in np.atleast_1d(v["landing_x"])], dtype=float)
    return (int(hit[0]) if len(hit) else None), landing, np.asarray(v["objective"], dtype=float)


def _motion(th, w, i):
    return fileio.flatten(th[i:i + 1], w[i:i + 1])[0].tolist()


def _action_space_at(sigma0, th, w):
    """The range-scaled action space with step `sigma0`, its start the motion (th (1, 3), w (1, 3, J))."""
    from . import engine

    sp = engine.ActionSpace(sigma0=sigma0, start="centre")
    sp.x0 = sp.encode(th, w)[0]
    return sp


def certify_room(task: dict) -> dict:
    """Certify one room (`task`: JSON-able, :func:`room_tasks`); returns its result (JSON-able)."""
    import torch

    from throwing import situation as situation_mod
    from throwing.cells import WINDOW, cell_situation
    from .clutter import objective_of

    torch.set_num_threads(1)
    t0 = time.perf_counter()
    cfg = Certifier(**task["certifier"])
    room = situation_mod.from_dict(task["situation"])
    target = float(task["target"])
    csit = cell_situation(room)
    data = _dataset(task["data"])
    th_all, w_all, x_all = data
    # One pass over the stored throws that can matter: those landing within 3 cm of the target (the
    # witnesses are counted over them) or inside the room's window (where the search starts from).
    lo, hi = csit.window(target)
    pool = np.flatnonzero(((x_all >= lo - 1e-9) & (x_all <= hi + 1e-9)) | (np.abs(x_all - target) <= WINDOW))
    f = objective_of(th_all[pool], w_all[pool], room, target)  # the cell's objective + validity
    near = np.abs(x_all[pool] - target) <= WINDOW
    ok = near & (f <= 0)
    out = {"format": CERT_FORMAT, "key": task["key"], "name": room.name, "target": target, "kinds": task["kinds"],
           "near": int(near.sum()), "witnesses": int(ok.sum()), "share": float(ok.sum() / near.sum()) if near.any() else None,
           "certified": False, "certificate": None, "mujoco": {"clean": False, "checked": 0}, "evaluations": 0}
    if ok.any():
        solutions = _witness_solutions(data, pool[ok], cfg)
    else:
        solutions, spent = _search_solutions(data, pool, f, csit, target, cfg)
        out["evaluations"] = int(spent)
    if solutions:
        _certify(out, solutions, csit, target, cfg)
    out["seconds"] = time.perf_counter() - t0
    return out


def _witness_solutions(data, idx, cfg: Certifier):
    """Up to ``cfg.mujoco_checks`` of the witnesses `idx` (a fixed random pick) as (th, w, how) solutions."""
    th_all, w_all, _ = data
    pick = idx[np.random.default_rng(0).permutation(len(idx))[:cfg.mujoco_checks]]
    th, w = th_all[pick], w_all[pick]
    return [(th[i:i + 1], w[i:i + 1], f"stored throw {int(pick[i])} (a witness)") for i in range(len(pick))]


def _search_solutions(data, pool, f, csit, target, cfg: Certifier):
    """(solutions (th, w, how), simulated motions spent) of the search for a room without a witness:
    action-space CMA-ES from the stored throws in the window nearest to solving it, then latent CMA-ES
    with IPOP restarts, seed after seed, until :data:`SOLUTIONS_SOUGHT` or the budget."""
    from . import engine

    th_all, w_all, x_all = data
    ev = engine.Evaluator(csit, target, "analytic")
    solutions, spent = [], 0
    lo, hi = csit.window(target)
    inside = (x_all[pool] >= lo - 1e-9) & (x_all[pool] <= hi + 1e-9)
    order = np.flatnonzero(inside)[np.argsort(f[inside], kind="stable")][:cfg.starts]
    th0, w0 = th_all[pool[order]], w_all[pool[order]]
    for k in range(len(th0)):
        if spent + cfg.start_budget > cfg.budget or len(solutions) >= SOLUTIONS_SOUGHT:
            break
        sp = _action_space_at(cfg.sigma0, th0[k:k + 1], w0[k:k + 1])
        res = engine.run_search(sp, ev, seed=k, max_evaluations=cfg.start_budget, max_updates=cfg.start_budget)
        spent += res.evaluations
        if res.solved:
            solutions.append((res.theta_init, res.weights, f"action-space CMA-ES (sigma {cfg.sigma0}) from the "
                              f"stored throw ranked {k + 1} nearest to solving the room, seed {k}"))
    gen = _generator(cfg.generator)
    seed = 0
    while spent + cfg.latent_budget <= cfg.budget and len(solutions) < SOLUTIONS_SOUGHT:
        res = engine.run_search(engine.LatentSpace(gen, target), ev, seed=seed, max_evaluations=cfg.latent_budget,
                                max_updates=cfg.latent_budget, restarts=6)
        spent += res.evaluations
        if res.solved:
            solutions.append((res.theta_init, res.weights, f"latent CMA-ES with IPOP restarts on '{gen.name}', "
                              f"seed {seed}"))
        seed += 1
    return solutions, spent


def _certify(out, solutions, csit, target, cfg: Certifier):
    """Fill `out` for a room with `solutions`: the first is the certificate; MuJoCo checks them all
    (the first clean one is kept), and polishes the one it likes best where none is clean."""
    from throwing import analytic

    th = np.concatenate([s[0] for s in solutions])
    w = np.concatenate([s[1] for s in solutions])
    sim = analytic.simulate(th[:1], w[:1])
    out["certified"] = True
    out["certificate"] = {"motion": _motion(th, w, 0), "landing_x": float(sim["landing_x"][0]), "how": solutions[0][2]}
    clean, landing, objective = _first_clean(th, w, csit, target)
    out["mujoco"] = {"checked": int(len(th)), "clean": clean is not None}
    if clean is not None:
        out["mujoco"].update(motion=_motion(th, w, clean), landing_x=float(landing[clean]), how=solutions[clean][2])
    else:  # polish on MuJoCo from the throw MuJoCo likes best
        best = int(np.argmin(np.where(np.isfinite(objective), objective, np.inf)))
        out["mujoco"].update(_polish(th[best:best + 1], w[best:best + 1], solutions[best][2], csit, target, cfg))


def _polish(th, w, how, csit, target, cfg: Certifier) -> dict:
    """Action-space CMA-ES on MuJoCo from the motion (th, w) (found `how`): its evaluations, and where
    it solves the room, its motion as the clean one."""
    from . import engine

    ev = engine.Evaluator(csit, target, "mujoco")
    sp = _action_space_at(POLISH_SIGMA, th, w)
    res = engine.run_search(sp, ev, seed=0, max_evaluations=cfg.polish_budget, max_updates=cfg.polish_budget,
                            popsize=POLISH_POPSIZE)
    got = {"polish_evaluations": int(res.evaluations)}
    if res.solved:
        got.update(clean=True, motion=_motion(res.theta_init, res.weights, 0), landing_x=float(res.landing_x),
                   how=f"action-space CMA-ES on MuJoCo (sigma {POLISH_SIGMA}, popsize {POLISH_POPSIZE}) from {how}")
    return got


# ---------------------------------------------------------------------------- driver side
def data_identity(path) -> dict:
    """The dataset a certification used, by name, size and the sha256 of its first MiB (cheap; a
    regenerated dataset of the same seed has the same bytes)."""
    p = Path(path)
    with open(p, "rb") as f:
        head = hashlib.sha256(f.read(1 << 20)).hexdigest()[:16]
    return {"name": p.name, "size": p.stat().st_size, "sha256_head": head}


def room_tasks(rooms, data, certifier: Certifier = CERTIFIER) -> list[dict]:
    """One JSON-able task per room (:class:`throwing.rooms.Room`)."""
    ident = data_identity(data)
    tasks = []
    for r in rooms:
        body = {k: v for k, v in r.situation.to_toml_dict().items()}
        t = {"situation": body, "target": r.target, "kinds": list(r.kinds) + (["flat"] if r.flat else []),
             "name": r.name, "certifier": certifier.to_dict(), "data": str(data)}
        key = {"situation": body, "target": r.target, "certifier": certifier.to_dict(), "data": ident,
               "format": CERT_FORMAT}
        t["key"] = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:24]
        tasks.append(t)
    return tasks


def _result_ok(r, task) -> bool:
    return (isinstance(r, dict) and r.get("format") == CERT_FORMAT and r.get("key") == task["key"]
            and isinstance(r.get("certified"), bool) and isinstance(r.get("mujoco"), dict)
            and (not r["certified"] or isinstance(r.get("certificate"), dict)))


def certify_rooms(rooms, data, out_dir, certifier: Certifier = CERTIFIER, executor="local", workers=None,
                  progress=True):
    """Certify every room not already certified in ``OUT_DIR/certs/``; returns the results in room order
    and how many were read back (resumed)."""
    from throwing.progress import bar as progress_bar

    from .executors import check_executor, map_tasks, resumable

    workers = check_executor(executor, workers)
    if not Path(data).is_file():
        raise FieldError("data", f"{data} does not exist (make data-paper, or pass another `data`)")
    certs = Path(out_dir) / "certs"
    certs.mkdir(parents=True, exist_ok=True)
    tasks = room_tasks(rooms, data, certifier)
    done, todo = {}, []
    for t in tasks:
        path = certs / f"{t['name']}.json"
        r = None
        if path.is_file():
            try:
                r = fileio.load_json(path, "room certificate")
            except UserError:
                r = None
        if _result_ok(r, t):
            done[t["key"]] = r
        else:
            todo.append(t)
    resumed = len(done)
    by_key = {t["key"]: t for t in tasks}
    bar = progress_bar(total=len(tasks), initial=resumed, desc="certifying rooms", unit="room", quiet=not progress)
    with resumable("certificates", certs):
        for r in map_tasks(certify_room, todo, executor, workers):
            fileio.save_json(certs / f"{by_key[r['key']]['name']}.json", r)
            done[r["key"]] = r
            bar.update(1)
    bar.close()
    return [done[t["key"]] for t in tasks], resumed


def summary(results) -> dict:
    """Counts of a certification: drawn, certified, left out, with no witness, clean on MuJoCo, shares."""
    cert = [r for r in results if r["certified"]]
    shares = np.asarray([r["share"] or 0.0 for r in cert])
    return {"drawn": len(results), "certified": len(cert), "left_out": len(results) - len(cert),
            "no_witness": int(sum(r["witnesses"] == 0 for r in cert)),
            "no_witness_share": float(np.mean([r["witnesses"] == 0 for r in cert])) if cert else None,
            "witness_share_max": float(shares.max()) if len(cert) else None,
            "witness_share_median": float(np.median(shares)) if len(cert) else None,
            "certified_mujoco": int(sum(r["mujoco"]["clean"] for r in cert)),
            "certified_mujoco_share": float(np.mean([r["mujoco"]["clean"] for r in cert])) if cert else None}


def select(results, witnessed=None, no_witness=None) -> list[str]:
    """The names of the rooms a split keeps: the certified ones, in draw order, at most `witnessed` with
    a stored witness and `no_witness` without (None: all)."""
    keep, counts = [], {True: 0, False: 0}
    for r in results:
        if not r["certified"]:
            continue
        w = r["witnesses"] > 0
        quota = witnessed if w else no_witness
        if quota is None or counts[w] < quota:
            keep.append(r["name"])
            counts[w] += 1
    return keep


def write_split(rooms, results, split_dir, meta: dict, keep=None) -> dict:
    """The split's folder: one TOML file per kept room (`keep`: names; None: every certified one) and
    :data:`CERTIFICATE_FILE` (every drawn room's result, certified or not, whether the split keeps it,
    and the summaries of the draw and of the split). Returns the split's summary."""
    from throwing.rooms import DISTRIBUTION

    split_dir = Path(split_dir)
    split_dir.mkdir(parents=True, exist_ok=True)
    by_name = {r.name: r for r in rooms}
    keep = set(select(results) if keep is None else keep)
    for old in split_dir.glob("*.toml"):
        if old.stem not in keep:
            old.unlink()
    for r in results:
        if r["name"] in keep:
            fileio.save_text(split_dir / f"{r['name']}.toml", by_name[r["name"]].situation.to_toml())
    drawn = summary(results)
    s = summary([r for r in results if r["name"] in keep])
    body = {"about": "Certificates of a split of random rooms (search/rooms.py; docs/rooms.md): per room its "
                     "witnesses among the stored throws, a throw that solves it on the analytic backend, and "
                     "whether a throw is clean on MuJoCo. Rooms without a certificate are listed and left out.",
            **meta, "distribution": DISTRIBUTION.to_dict(), "summary": s, "drawn": drawn,
            "rooms": [{**{k: v for k, v in r.items() if k not in ("format", "key")}, "in_split": r["name"] in keep}
                      for r in results]}
    fileio.save_json(split_dir / CERTIFICATE_FILE, body)
    return s


def load_certificates(split_dir) -> dict:
    """{room name: result} of a split folder's :data:`CERTIFICATE_FILE`."""
    body = fileio.load_json(Path(split_dir) / CERTIFICATE_FILE, "room certificates")
    return {r["name"]: r for r in body["rooms"]}


def shipped_witnesses(cells, data) -> dict:
    """{cell id: (witnesses, near)} of the cells that are rooms of a shipped split at their own target,
    from the split's certificates (counted on the same dataset, with the suite's definition:
    :func:`witnesses`), so a report on a split need not screen the dataset again per room (tens of
    seconds each); cells that are not such rooms, or another dataset, are left out."""
    from throwing.situation import BUILTIN_DIR

    ident = data_identity(data)
    out = {}
    for split in SPLITS:
        folder = BUILTIN_DIR / split
        if not (folder / CERTIFICATE_FILE).is_file():
            continue
        body = fileio.load_json(folder / CERTIFICATE_FILE, "room certificates")
        if body.get("data", {}).get("sha256_head") != ident.get("sha256_head") or \
                body.get("data", {}).get("size") != ident.get("size"):
            continue
        rooms = {r["name"]: r for r in body["rooms"]}
        for cid, sit, target in cells:
            r = rooms.get(sit.name)
            if r is not None and abs(float(r["target"]) - float(target)) < 1e-9 and r.get("near") is not None:
                out[cid] = (int(r["witnesses"]), int(r["near"]))
    return out
