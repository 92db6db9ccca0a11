"""`throwing suite`: every search method on every cell, counted in simulated motions (`make suite`).

A *cell* is a (situation, target D [m]) pair: by default every cell of the coverage battery
(:func:`throwing.cells.battery_cells`). A run *solves* a cell when its returned motion has
objective 0 for the cell's situation, is a valid throw on the search backend, and lands within the
cell's tolerance of D: the situation's ``landing_tolerance``, or :data:`training.coverage.WINDOW`
(3 cm) where it has none -- the suite adds that landing term to every cell, so that every method
is asked for the same thing (without it an action-space search is done by any throw landing
anywhere in 0.8-1.4 m). A cell is *witnessed* when the dataset holds a throw that solves it.

Every method gets the same budget of simulated motions (:data:`BUDGET`, 6,400 = 100 updates x
64): a candidate sent through the backend costs 1, each landing-refinement step
:data:`training.generators.REFINE_STEP_EVALUATIONS` (= 2: a forward simulation and a gradient
pass) more per motion. The methods are listed by :func:`method_table` (``throwing suite --list``).

Each (method, cell, seed) run is independent and deterministic: it runs in a local process pool
(``--workers``) or as Ray tasks (``--executor ray``) with the same results, and each result is
written atomically to ``OUT_DIR/runs/METHOD/CELL/SEED.json`` as it arrives, so a rerun with the
same ``--out-dir`` skips what is done. Afterwards every found motion is re-simulated on the other
backend and its distance to the nearest dataset throw measured (:mod:`search.suite_report`), and
the tables and figures are written.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import time
from pathlib import Path

import numpy as np

from throwing import fileio
from throwing.contract import FieldError
from throwing.errors import UserError
from throwing.spec import DEFAULT_SPEC

from throwing import cells as situations
from throwing import situation as situation_mod

from . import engine
from .executors import check_executor
from throwing.cells import cell_situation, resolve_cells  # noqa: F401 (resolve_cells: re-exported)

#: The default evaluation budget per run (simulated motions): the paper's 100 updates x 64.
BUDGET = engine.MAX_UPDATES * engine.POPSIZE
#: Landing-refinement steps of the "with refinement" methods.
REFINE_STEPS = 3
#: Initial step size of the action-space CMA-ES started at the best dataset throw, in units of each
#: coordinate's range (a quarter of engine.ACTION_SIGMA0: the start is already a throw, keep near it).
DATASET_SIGMA0 = 0.05
#: Most seeds per method and cell, and most worker processes, `throwing suite` takes.
MAX_SEEDS = 10_000
MAX_WORKERS = 256
#: Version of the run files; a different one is not resumed from.
RUN_FORMAT = 1
#: The paper's comparison as a preset: its three situations at 1.0 m and the methods it compared.
PRESETS = {
    "paper": {"cells": [("l1", 1.0), ("l2", 1.0), ("compare", 1.0)],
              "methods": ["latent-{default}", "latent-{default}-refine3", "action-centre", "action-literal",
                          "action-ipop", "dataset-refine3", "dataset-cma"]},
}


def default_data() -> Path:
    """The paper-scale dataset where it was made (`make data-paper`), else the Makefile's default."""
    return Path("out/data_paper.npz") if Path("out/data_paper.npz").exists() else Path("out/data.npz")


# ---------------------------------------------------------------------------- methods
@dataclasses.dataclass(frozen=True)
class Method:
    name: str
    kind: str  # plan, latent, gradient, random, action, dataset, dataset-cma
    description: str
    generator: str | None = None
    refine_steps: int = 0
    start: str = "centre"
    restarts: int = 0
    options: str = ""
    """The planner's settings as JSON text ({"settings": {...}, "schedule": [[space, start, margins,
    share], ...]}: :class:`search.planner.PlannerSettings` and :class:`search.planner.Attempt`); empty:
    its defaults (how the tuning on rooms-dev runs variants, ``search/tune.py``)."""


def methods(generators=None) -> dict[str, Method]:
    """Every method of the suite by name, for the shipped generators (or those named)."""
    from training.generators import DEFAULT_NAME, shipped_names

    gens = [str(g) for g in generators] if generators else shipped_names()
    labels = {}
    for g in gens:  # two run folders with one name would make one method and silently drop the other
        lab = generator_label(g)
        if lab in labels and labels[lab] != g:
            raise FieldError("generators", f"{labels[lab]} and {g} both give the method name '{lab}'; "
                            "rename one of the folders")
        labels[lab] = g
    out = {}
    for g in gens:
        lab = generator_label(g)
        out[f"latent-{lab}"] = Method(f"latent-{lab}", "latent", f"latent CMA-ES on the '{lab}' generator (the "
                                      "paper's method: mean 0, sigma 0.4, popsize 64)", generator=g)
        out[f"latent-{lab}-refine{REFINE_STEPS}"] = Method(
            f"latent-{lab}-refine{REFINE_STEPS}", "latent", f"latent CMA-ES on '{lab}', every candidate refined "
            f"{REFINE_STEPS} Gauss-Newton steps towards the target", generator=g, refine_steps=REFINE_STEPS)
    dflt = DEFAULT_NAME if DEFAULT_NAME in gens else gens[0]
    lab = generator_label(dflt)
    out[f"plan-{lab}"] = Method(f"plan-{lab}", "plan", f"the room planner on '{lab}' (the default of throwing "
                                "search: latent CMA-ES with clearance margins, every solution judged on MuJoCo and "
                                "polished on both simulators where MuJoCo refuses; MuJoCo's throws counted)",
                                generator=dflt)
    out[f"gradient-{lab}"] = Method(f"gradient-{lab}", "gradient", f"gradient-guided latent search on '{lab}' "
                                    "(beyond the paper: 16 latent points moved by Adam through the generator, the "
                                    "differentiable simulator and the situation's terms; 3 simulated motions per "
                                    "candidate step)", generator=dflt)
    out[f"random-{lab}"] = Method(f"random-{lab}", "random", f"latent random sampling on '{lab}' "
                                  "(z ~ U[-1, 1]^d, 64 per population, no CMA-ES)", generator=dflt)
    out["action-centre"] = Method("action-centre", "action", "action-space CMA-ES from the centre of the limits, "
                                  f"range-scaled, sigma {engine.ACTION_SIGMA0} of each range")
    out["action-literal"] = Method("action-literal", "action", "action-space CMA-ES, the paper's literal start "
                                   "(x0 = 0 rad, sigma 0.4 rad, unscaled)", start="zero")
    out["action-ipop"] = Method("action-ipop", "action", "action-space CMA-ES (centred, range-scaled) with IPOP "
                                "restarts (popsize doubled each time pycma stops)", restarts=20)
    out[f"dataset-refine{REFINE_STEPS}"] = Method(
        f"dataset-refine{REFINE_STEPS}", "dataset", "dataset lookup: the stored throws satisfying the situation "
        f"nearest the target, {REFINE_STEPS} refinement steps each, 64 at a time (no generator)",
        refine_steps=REFINE_STEPS)
    out["dataset-cma"] = Method("dataset-cma", "dataset-cma", "action-space CMA-ES (range-scaled) started at the "
                                f"best stored throw, sigma {DATASET_SIGMA0} of each range")
    return out


def generator_label(g) -> str:
    """A generator's name in method names: a shipped name as it is, a RUN_DIR or file by its folder."""
    from training.generators import SHIPPED, canonical_name

    g = canonical_name(g)
    if g in SHIPPED:
        return g
    p = Path(g)
    return p.parent.name if p.suffix == ".pt" else p.name


def resolve_methods(names, generators=None) -> list[Method]:
    """Method objects for `names` (None: all); '{default}' in a name is the default generator
    (the first of `generators` where those are given)."""
    from training.generators import DEFAULT_NAME

    table = methods(generators)
    if not names:
        return list(table.values())
    dflt = generator_label(generators[0]) if generators else DEFAULT_NAME
    out = []
    for n in names:
        n = n.replace("{default}", dflt)
        if n not in table:
            raise UserError(f"unknown method '{n}' (methods: {', '.join(table)})")
        if table[n] not in out:
            out.append(table[n])
    return out


# ---------------------------------------------------------------------------- cells
def preset_cells(name):
    p = PRESETS[name]
    return [(situations.cell_id(situation_mod.load(s), t), situation_mod.load(s), float(t)) for s, t in p["cells"]]


# ---------------------------------------------------------------------------- one run (worker side)
_CACHE: dict = {}


def _generator(name, refine_steps):
    from training.generators import load_generator

    from .worker_cache import once

    return once(_CACHE, ("gen", name, refine_steps), lambda: load_generator(name, device="cpu",
                                                                             refine_steps=refine_steps))


def _dataset(path):
    from .worker_cache import load_throws, once

    return once(_CACHE, ("data", str(path)), lambda: load_throws(path))


def dataset_candidates(path, situation, target, n):
    """The first n stored throws in lookup order (:func:`search.baselines.rank_dataset`) as (n, 33)
    motion vectors. Computed once per cell by the driver and sent with the task, so a worker (a
    Ray node too) needs neither the dataset file nor the ranking."""
    from .baselines import rank_dataset

    th, w, x = _dataset(path)
    order = rank_dataset(th, w, x, situation, target)[0][:n]
    return fileio.flatten(th[order], w[order])


def _ranking_path(out_dir, data, situation, target, n):
    st = Path(data).stat()
    key = json.dumps({"data": str(Path(data).resolve()), "size": st.st_size, "mtime": st.st_mtime_ns,
                      "situation": situation.to_dict(), "target": float(target), "n": int(n), "format": RUN_FORMAT},
                     sort_keys=True)
    return Path(out_dir) / "ranking" / f"{hashlib.sha256(key.encode()).hexdigest()[:24]}.npz", key


def _cached_ranking(out_dir, data, situation, target, n):
    """The cached :func:`dataset_candidates` of a cell, or None (missing, damaged or foreign)."""
    path, key = _ranking_path(out_dir, data, situation, target, n)
    if path.is_file():
        try:
            got = fileio.load_npz(path, "ranking cache")
            if got["meta"].get("key") == key and got["candidates"].shape[1:] == (DEFAULT_SPEC.motion_dim,):
                return np.asarray(got["candidates"], dtype=np.float64)
        except (UserError, KeyError, AttributeError, ValueError):
            pass
    return None


def rank_task(task: dict) -> dict:
    """One cell's ranking of the stored throws (JSON-able in and out: it runs on the executors); written
    to OUT_DIR/ranking/ (ranking a cell with solids evaluates up to every stored throw: tens of
    seconds), keyed by the dataset file (path, size, modification time), the cell and n."""
    sit = situation_mod.from_dict(task["situation"])
    out = dataset_candidates(task["data"], sit, task["target"], task["n"])
    path, key = _ranking_path(task["out_dir"], task["data"], sit, task["target"], task["n"])
    path.parent.mkdir(parents=True, exist_ok=True)
    fileio.save_npz(path, meta={"key": key}, candidates=out)
    return {"cell": task["cell"]}


def run_one(task: dict) -> dict:
    """One (method, cell, seed) run; `task` is JSON-able (it travels to pool or Ray workers).

    Returns the run's result: solved, evaluations (simulated motions), updates, restarts,
    stop_reason, objective, landing_x [m], valid, motion (the returned throw, 33 numbers) and
    seconds (wall time of the search alone), with the task's key, method, cell, seed, backend
    and budget."""
    import torch

    torch.set_num_threads(1)
    m = Method(**task["method"])
    sit = situation_mod.from_dict(task["situation"])
    target, seed, budget, backend = float(task["target"]), int(task["seed"]), int(task["budget"]), task["backend"]
    ev = engine.Evaluator(sit, target, backend)
    # Loading a generator or the MuJoCo model happens once per worker (cached): not timed.
    if m.generator is not None:
        _generator(m.generator, m.refine_steps)
    if backend == "mujoco":
        from throwing import mujoco_backend

        mujoco_backend.get_model()
    t0 = time.perf_counter()
    res = _search(m, task, sit, ev, seed, budget)
    wall = time.perf_counter() - t0
    landing = res.landing_x if np.isfinite(res.landing_x) else None
    return {"format": RUN_FORMAT, "key": task["key"], "method": m.name, "cell": task["cell"], "seed": seed,
            "backend": backend, "budget": budget, "solved": bool(res.solved), "evaluations": int(res.evaluations),
            "updates": int(res.updates), "restarts": int(res.restarts), "stop_reason": res.stop_reason,
            "objective": float(res.objective) if np.isfinite(res.objective) else None,
            "landing_x": landing, "valid": bool(res.valid),
            "motion": fileio.flatten(res.theta_init, res.weights)[0].tolist(), "seconds": wall,
            "clean_on_mujoco": (res.judged or {}).get("clean_on_mujoco") if m.kind == "plan" else None}


def _search(m: Method, task, sit, ev: engine.Evaluator, seed, budget) -> engine.SearchResult:
    """Method `m`'s search of the task's cell (`ev`: its evaluator on the task's backend)."""
    from .baselines import dataset_lookup, random_sampling

    target = ev.target
    if m.kind == "latent":
        gen = _generator(m.generator, m.refine_steps)
        return engine.run_search(engine.LatentSpace(gen, target), ev, seed=seed, max_evaluations=budget,
                                 max_updates=budget)
    if m.kind == "plan":
        from .planner import options_of, plan

        gen = _generator(m.generator, m.refine_steps)
        settings, schedule = options_of(m.options)
        return plan(engine.LatentSpace(gen, target), sit, target, ev.backend, seed=seed, budget=budget,
                    settings=settings, schedule=schedule)
    if m.kind == "gradient":
        from .gradient import gradient_search

        return gradient_search(_generator(m.generator, m.refine_steps), ev, seed=seed, max_evaluations=budget)
    if m.kind == "random":
        return random_sampling(_generator(m.generator, m.refine_steps), ev, seed=seed, budget=budget)
    if m.kind == "action":
        sp = engine.ActionSpace(start=m.start)
        return engine.run_search(sp, ev, seed=seed, max_evaluations=budget, restarts=m.restarts,
                                 max_updates=budget if m.restarts else engine.MAX_UPDATES * 1000)
    if m.kind in ("dataset", "dataset-cma"):
        th, w = fileio.unflatten(np.asarray(task["candidates"], dtype=np.float64))
        th, w = np.ascontiguousarray(th), np.ascontiguousarray(w)
        if m.kind == "dataset":
            return dataset_lookup(th, w, np.arange(len(th)), ev, refine_steps=m.refine_steps, budget=budget)
        sp = engine.ActionSpace(start="centre", sigma0=DATASET_SIGMA0)
        sp.x0 = sp.encode(th[:1], w[:1])[0]
        return engine.run_search(sp, ev, seed=seed, max_evaluations=budget, max_updates=budget)
    raise UserError(f"unknown method kind '{m.kind}'")  # pragma: no cover - Method objects come from methods()


# ---------------------------------------------------------------------------- executors
def _run_path(out_dir, task):
    return Path(out_dir) / "runs" / task["method"]["name"] / task["cell"] / f"{task['seed']}.json"


def _number(v, lo=-math.inf, hi=math.inf, integer=False) -> bool:
    """A JSON number (not a bool), finite, in [lo, hi] (an integer where asked)."""
    if isinstance(v, bool) or not isinstance(v, int if integer else (int, float)):
        return False
    return math.isfinite(v) and lo <= v <= hi


def _run_file_ok(r, task) -> bool:
    """Whether a run file holds a run of `task` of the shape :func:`run_one` writes: every field
    present with its type and range, and consistent (a solved run is valid and landed)."""
    if not isinstance(r, dict) or r.get("format") != RUN_FORMAT or r.get("key") != task["key"]:
        return False
    motion = r.get("motion")
    ok = (all(isinstance(r.get(k), str) for k in ("method", "cell", "backend", "stop_reason"))
          and all(isinstance(r.get(k), bool) for k in ("solved", "valid"))
          and _number(r.get("seed"), 0, integer=True) and _number(r.get("budget"), 1, integer=True)
          and _number(r.get("evaluations"), 0, task["budget"], integer=True)
          and _number(r.get("updates"), 0, integer=True) and _number(r.get("restarts"), 0, integer=True)
          and (r.get("objective") is None or _number(r.get("objective"), 0))
          and (r.get("landing_x") is None or _number(r.get("landing_x")))
          and "objective" in r and "landing_x" in r
          and isinstance(motion, list) and len(motion) == DEFAULT_SPEC.motion_dim and all(map(_number, motion))
          and _number(r.get("seconds"), 0))
    return ok and (not r["solved"] or (r["valid"] and r["landing_x"] is not None and r["objective"] is not None))


def _done(path, task):
    """The finished run at `path` for `task`, or None (missing, not a regular file, damaged, another
    task's, or not of the shape this version writes, :func:`_run_file_ok`: it is run again)."""
    if not Path(path).is_file():
        return None
    try:
        r = fileio.load_json(path, "suite run file")
    except UserError:
        return None
    return r if _run_file_ok(r, task) else None


#: The files a suite writes in OUT_DIR besides runs/ (and, by default, its figures folder).
RESULT_FILE, REPORT_FILE = "suite.json", "SUITE.md"
OUT_FILES = (RESULT_FILE, REPORT_FILE)


class SuiteRuns(list):
    """The run results of :func:`run_suite`, in task order; ``resumed``: how many of them were read
    from OUT_DIR (run before) rather than run now."""

    resumed: int = 0


def run_suite(cells, method_list, seeds=20, backend="analytic", budget=BUDGET, out_dir="out/suite", data=None,
              executor="local", workers=None, seed=0, progress=True, inputs=(), require_data=False):
    """Run every (method, cell, seed) not already in out_dir; returns the run results (:class:`SuiteRuns`).
    inputs: files the command reads (the dataset is one), which no run file may replace; require_data:
    the dataset must exist even where no method reads it (the report does)."""
    workers = _check_settings(method_list, seeds, budget, executor, workers, backend)
    data = Path(data) if data is not None else default_data()
    inputs = [data, *inputs]
    _check_data(method_list, data, executor, workers, require_data)
    _check_own_folders(out_dir)
    weights = _generator_weights(method_list)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    fileio.check_writable(out_dir / "suite.json")
    tasks = _tasks(cells, method_list, [int(seed) + k for k in range(seeds)], budget, backend, data, weights)
    results, todo = {}, []
    for t in tasks:
        r = _done(_run_path(out_dir, t), t)
        if r is None:
            todo.append(t)
        else:
            results[t["key"]] = r
    _attach_candidates(todo, cells, budget, data, out_dir, executor, workers, progress)
    _run_tasks(todo, len(tasks), results, out_dir, inputs, executor, workers, backend, progress)
    out = SuiteRuns(results[t["key"]] for t in tasks)
    out.resumed = len(tasks) - len(todo)
    return out


def _population_cost(m: Method) -> int:
    """Simulated motions one population of `m` costs (each candidate, and its refinement steps)."""
    from training.generators import REFINE_STEP_EVALUATIONS

    return engine.POPSIZE * (1 + REFINE_STEP_EVALUATIONS * m.refine_steps)


def _check_settings(method_list, seeds, budget, executor, workers, backend) -> int:
    """The number of workers; UserError (before any work) where seeds, the budget (one population of
    every method), the executor, the workers or the backend is out of bounds or unavailable."""
    from throwing.backends import get_backend

    if seeds < 1:
        raise FieldError("seeds", f"must be at least 1, got {seeds}")
    if budget < engine.POPSIZE:
        raise FieldError("budget", f"must be at least one population ({engine.POPSIZE}), got {budget}")
    for m in method_list:
        need = _population_cost(m)
        if budget < need:
            raise FieldError("budget", f"{budget} is less than one population of {m.name} "
                            f"({engine.POPSIZE} candidates x {need // engine.POPSIZE} simulated motions = {need})")
    workers = check_executor(executor, workers, connect=False)  # Ray's address: after the data (_check_data)
    try:
        get_backend(backend)
    except (ImportError, KeyError, ValueError) as e:
        raise UserError(f"backend '{backend}' is not available ({e})") from None
    return workers


def _check_own_folders(out_dir):
    """UserError (before any work) where OUT_DIR/runs or OUT_DIR/ranking, or a folder inside them, is a
    symbolic link: the suite writes its run files and rankings inside OUT_DIR, never through a link
    to a folder elsewhere (a link in place of a file is replaced)."""
    for sub in ("runs", "ranking"):
        top = Path(out_dir) / sub
        if os.path.islink(top):
            raise UserError(f"{top} is a symbolic link; the suite keeps its {sub} inside {out_dir} itself, never "
                            "through a link (remove the link)")
        for root, dirs, _ in os.walk(top):
            for d in dirs:
                if os.path.islink(os.path.join(root, d)):
                    raise UserError(f"{os.path.join(root, d)} is a symbolic link; the suite keeps its {sub} "
                                    f"inside {out_dir} itself, never through a link (remove the link)")


def _check_data(method_list, data: Path, executor, workers, require_data):
    """UserError (before any work) where the dataset is missing but read, or Ray does not answer."""
    if any(m.kind.startswith("dataset") for m in method_list) and not data.exists():
        raise FieldError("data", f"{data} does not exist (make data, or pass another `data`)")
    if executor == "ray":
        check_executor(executor, workers)  # Ray installed and RAY_ADDRESS answering: before any work
    if require_data and not data.is_file():  # the report ranks every cell's stored throws: before any run
        raise FieldError("data", f"{data} does not exist or is not a file (make data, or pass another `data`)")


def _generator_weights(method_list) -> dict:
    """{method: its checkpoint's sha256} (a retrained generator of the same name is a new run); a
    missing generator is one line before any work."""
    weights = {}
    for m in method_list:
        if m.generator is not None:
            from training.generators import resolve_checkpoint

            weights[m.name] = hashlib.sha256(resolve_checkpoint(m.generator).read_bytes()).hexdigest()[:16]
    return weights


def _tasks(cells, method_list, seed_list, budget, backend, data, weights) -> list[dict]:
    """Every (method, cell, seed) task, JSON-able, with its key (what makes a run file this task's)."""
    planner_print = None
    if any(m.kind == "plan" for m in method_list):
        from .planner import fingerprint

        planner_print = fingerprint()
    tasks = []
    # Seed-major order: an interrupted suite holds whole seeds of every cell, so a rerun with fewer
    # --seeds has nothing left to do.
    for s in seed_list:
        for cid, sit, target in cells:
            csit = cell_situation(sit)
            for m in method_list:
                sd = {k: v for k, v in csit.to_dict().items() if v is not None and k != "targets"}
                t = {"method": dataclasses.asdict(m), "cell": cid, "situation": sd, "target": target, "seed": s,
                     "budget": int(budget), "backend": backend, "data": str(data)}
                if m.name in weights:
                    t["generator_sha256"] = weights[m.name]
                if m.kind == "plan":  # the planner's defaults and seed archive: a changed planner runs again
                    t["planner"] = planner_print
                t["key"] = json.dumps({k: v for k, v in t.items() if k != "data"}, sort_keys=True)
                tasks.append(t)
    return tasks


def _attach_candidates(todo, cells, budget, data, out_dir, executor, workers, progress):
    """The stored throws each pending dataset run may evaluate, added to its task (``candidates``): the
    cells' rankings, made on the executors where not cached in OUT_DIR/ranking/."""
    from throwing.progress import bar as progress_bar

    from .executors import map_tasks, resumable

    need = {}  # cell -> stored throws its pending dataset runs may evaluate
    for t in todo:
        m = Method(**t["method"])
        if m.kind.startswith("dataset"):
            # one population more than the budget can pay for, so the budget (not the list) ends a run
            n = 1 if m.kind == "dataset-cma" else engine.POPSIZE * (budget // _population_cost(m) + 1)
            need[t["cell"]] = max(need.get(t["cell"], 0), n)
    ranked = [c for c in cells if c[0] in need]
    missing = [{"cell": cid, "situation": cell_situation(sit).to_toml_dict(), "target": target, "n": need[cid],
                "data": str(data), "out_dir": str(out_dir)}
               for cid, sit, target in ranked if _cached_ranking(out_dir, data, cell_situation(sit), target,
                                                                 need[cid]) is None]
    ranking = progress_bar(total=len(ranked), initial=len(ranked) - len(missing), desc="ranking the dataset per cell",
                           unit="cell", quiet=not progress or not need)
    with resumable("rankings", Path(out_dir) / "ranking"):
        for _ in map_tasks(rank_task, missing, executor, workers):  # on the executors: the cells in parallel
            ranking.update(1)
    ranking.close()
    cands = {cid: _cached_ranking(out_dir, data, cell_situation(sit), target, need[cid]) for cid, sit, target in ranked}
    for t in todo:
        if Method(**t["method"]).kind.startswith("dataset"):
            n = 1 if t["method"]["kind"] == "dataset-cma" else need[t["cell"]]
            t["candidates"] = cands[t["cell"]][:n].tolist()


def _run_tasks(todo, total, results, out_dir, inputs, executor, workers, backend, progress):
    """Run the pending tasks on the executors, each result written to its run file as it arrives and
    added to `results` (key -> run)."""
    from throwing.progress import bar as progress_bar

    from .executors import map_tasks, resumable

    bar = progress_bar(total=total, initial=total - len(todo), desc=f"suite ({backend})", unit="run",
                       quiet=not progress)
    by_key = {t["key"]: t for t in todo}
    with resumable("runs", Path(out_dir) / "runs"):
        for r in map_tasks(run_one, todo, executor, workers):
            path = _run_path(out_dir, by_key[r["key"]])
            path.parent.mkdir(parents=True, exist_ok=True)
            if os.path.islink(path):  # OUT_DIR/runs is the suite's own: a link there is replaced, never written through
                os.unlink(path)
            fileio.save_json(fileio.check_output(path, inputs=inputs, what="a suite run file"), r)
            results[r["key"]] = r
            bar.update(1)
    bar.close()
