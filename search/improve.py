"""Self-improvement of the planner over rounds: plan fresh training rooms, keep the plans MuJoCo calls
clean in the archive, and measure the planner on rooms-dev with the archive as each round leaves it.

Round 0 measures the planner with the shipped seed throws alone. Round r >= 1 first plans the r-th
batch of training rooms -- drawn from the rooms' distribution with their own seed
(:data:`TRAIN_SEED`, never a split's), a new batch each round -- recording every plan in the
archive (:mod:`search.plan_store`), then measures the planner on the first rooms of ``rooms-dev``
(those plans are not recorded, so a round's measure does not teach the next). After each round a
copy of the archive is kept (``OUT_DIR/archive-round-R.sqlite``), and ``OUT_DIR/improve.json`` and
``OUT_DIR/improve.png`` (solved share, share clean on MuJoCo and ERT over the rounds) are written;
a rerun resumes after the last finished round.
"""

from __future__ import annotations

import shutil
import time
from pathlib import Path

import numpy as np

from throwing import fileio

#: The seed of the training rooms' draw (the splits use 1 and 2).
TRAIN_SEED = 3
RESULT_FILE = "improve.json"


def _measure(cells, gen, arch, seeds, budget):
    from . import engine

    runs = []
    for cid, sit, target in cells:
        for seed in range(seeds):
            t0 = time.perf_counter()
            res, _ = engine.search(sit, target, generator=gen, seed=seed, archive=arch, max_evaluations=budget)
            runs.append({"cell": cid, "seed": seed, "solved": bool(res.solved), "evaluations": int(res.evaluations),
                         "clean": bool((res.judged or {}).get("clean_on_mujoco")), "seconds": time.perf_counter() - t0})
    solved = [r for r in runs if r["solved"]]
    return {"runs": len(runs), "solved": len(solved), "clean": sum(r["clean"] for r in solved),
            "ert": sum(r["evaluations"] for r in runs) / len(solved) if solved else None,
            "seconds_median": float(np.median([r["seconds"] for r in runs])) if runs else None}


def run(out_dir, rounds=3, rooms_per_round=60, dev_rooms=60, seeds=1, budget=6400, progress=True) -> dict:
    """Rounds 0..`rounds` (see the module docstring); returns the result (also OUT_DIR/improve.json)."""
    from throwing import rooms as rooms_mod
    from throwing.cells import cell_id, cell_situation, resolve_cells
    from throwing.progress import bar as progress_bar
    from training.generators import load_generator

    from . import archive as archive_mod
    from . import engine
    from .plan_store import PlanStore

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    result_path = out / RESULT_FILE
    result = fileio.load_json(result_path, "improve result") if result_path.is_file() else None
    key = {"rounds_per": rooms_per_round, "dev_rooms": dev_rooms, "seeds": seeds, "budget": budget,
           "train_seed": TRAIN_SEED}
    if not isinstance(result, dict) or result.get("key") != key:
        result = {"key": key, "rounds": []}
        for old in out.glob("archive*.sqlite*"):
            old.unlink()
    dev = [(cid, cell_situation(s), t) for cid, s, t in resolve_cells("rooms-dev")][:dev_rooms]
    gen = load_generator(None)
    store = PlanStore(out / "archive.sqlite")
    bar = progress_bar(total=rounds + 1, initial=len(result["rounds"]), desc="self-improvement rounds",
                       unit="round", quiet=not progress)
    for r in range(len(result["rounds"]), rounds + 1):
        trained = 0
        if r > 0:
            batch = rooms_mod.draw(rooms_per_round, TRAIN_SEED, "train", start=(r - 1) * rooms_per_round)
            arch = archive_mod.Archive.load(store=store)
            for room in batch:
                sit = cell_situation(room.situation)
                t0 = time.perf_counter()
                res, _ = engine.search(sit, room.target, generator=gen, seed=0, archive=arch, max_evaluations=budget)
                summary = {"solved": res.solved, "clean_on_mujoco": (res.judged or {}).get("clean_on_mujoco"),
                           "landing_x": res.landing_x if np.isfinite(res.landing_x) else None,
                           "mujoco": (res.judged or {}).get("mujoco"), "evaluations": res.evaluations,
                           "method": "plan", "backend": "analytic", "seed": 0, "generator": gen.name}
                archive_mod.record(store, summary, sit, room.target,
                                   fileio.flatten(res.theta_init, res.weights)[0], time.perf_counter() - t0)
                arch.refresh()
                trained += 1
        arch = archive_mod.Archive.load(store=store)
        m = _measure(dev, gen, arch, seeds, budget)
        m.update(round=r, training_rooms=trained, archive_plans=store.count(), archive_clean=store.count(clean=True))
        shutil.copyfile(out / "archive.sqlite", out / f"archive-round-{r}.sqlite")
        result["rounds"].append(m)
        fileio.save_json(result_path, result)
        bar.update(1)
    bar.close()
    store.close()
    figure(result, out / "improve.png")
    return result


def figure(result, path):
    from .plots import pyplot, save_figure

    plt = pyplot()
    rs = result["rounds"]
    x = [r["round"] for r in rs]
    fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3.6))
    a.plot(x, [r["solved"] / r["runs"] for r in rs], "o-", label="solved")
    a.plot(x, [r["clean"] / r["runs"] for r in rs], "s--", label="solved and clean on MuJoCo")
    a.set_ylim(0, 1.02)
    a.set_xlabel("round")
    a.set_ylabel("share of runs on rooms-dev")
    a.legend(fontsize=8)
    b.plot(x, [r["ert"] if r["ert"] is not None else np.nan for r in rs], "o-")
    b.set_xlabel("round")
    b.set_ylabel("ERT [simulated motions]")
    for ax in (a, b):
        ax.set_xticks(x)
        ax.grid(alpha=0.3)
    fig.suptitle(f"The planner over rounds of self-improvement ({rs[0]['runs']} runs on rooms-dev per round; "
                 f"{result['key']['rounds_per']} training rooms per round)", fontsize=9)
    save_figure(fig, path)
