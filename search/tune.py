"""Tuning the room planner on ``rooms-dev`` (never on ``rooms-test``): variants of its settings and
schedule, each run as a suite method on the same rooms and seeds, tabulated by solved share, share
clean on MuJoCo and ERT (witnessed rooms, rooms without a witness, all rooms).

``throwing rooms tune [--rooms N] [--seeds K] [--variants A,B] [--baselines M,N]`` (``make tune``)
prints the table that docs/rooms.md, "The planner", quotes; the runs are the suite's run files, so
an interrupted tuning resumes.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

#: The variants tried, by name: planner options (:func:`search.planner.options_of`) as dicts.
VARIANTS = {
    "default": {},
    "margins": {"settings": {"margin": 0.01, "window_margin": 0.01, "sharpness": 0.5}},
    "margins-no-sharpness": {"settings": {"margin": 0.01, "window_margin": 0.01}},
    "margin-5mm": {"settings": {"margin": 0.005, "window_margin": 0.005, "sharpness": 0.5}},
    "margin-20mm": {"settings": {"margin": 0.02, "window_margin": 0.01, "sharpness": 0.5}},
    "action-first": {"schedule": [["action", 0, True, 0.25], ["latent", -1, True, 0.25], ["action", 1, False, 0.2],
                                  ["latent", 0, False, 0.15], ["latent", -1, False, 0.15]]},
    "action-only": {"schedule": [["action", 0, True, 0.25], ["action", 1, True, 0.25], ["action", 2, False, 0.25],
                                 ["action", 0, False, 0.25]]},
    "latent-only": {"schedule": [["latent", -1, True, 0.5], ["latent", -1, False, 0.5]]},
    "codes": {"schedule": [["latent", 0, True, 0.3], ["latent", 1, True, 0.2], ["latent", -1, False, 0.3],
                           ["action", 0, False, 0.2]]},
    "no-polish": {"settings": {"polishes": 0}},
    "warm-8": {"settings": {"warm_neighbours": 8}},
    "verify-1": {"settings": {"verify": 1}},
}


def dev_cells(n=None, split="rooms-dev", certs="out/rooms/certs"):
    """[(cell id, Situation, target)] of the split's rooms: the shipped folder where it exists, else
    the certified rooms among the certification's results in `certs` (while it runs)."""
    from throwing import situation as situation_mod
    from throwing.cells import resolve_cells

    folder = situation_mod.BUILTIN_DIR / split
    if any(folder.glob("*.toml")):
        cells = resolve_cells(split)
    else:
        from throwing.cells import cell_id

        prefix = {"rooms-dev": "dev", "rooms-test": "test"}[split]
        cells = []
        for f in sorted(Path(certs).glob(f"{prefix}*.json")):
            r = json.loads(f.read_text())
            if r.get("certified"):
                from search.rooms import SPLITS
                from throwing.rooms import draw_one

                room = draw_one(SPLITS[split]["seed"], int(r["name"][len(prefix):len(prefix) + 3]), prefix)
                cells.append((cell_id(room.situation, room.target), room.situation, room.target))
    return cells[:n] if n else cells


def witnesses_of(cells, split="rooms-dev", certs="out/rooms/certs") -> dict:
    """{cell id: witnesses} from the split's certificates (shipped, or the certification's results)."""
    from throwing import situation as situation_mod

    folder = situation_mod.BUILTIN_DIR / split
    out = {}
    if (folder / "certificates.json").is_file():
        rooms = {r["name"]: r for r in json.loads((folder / "certificates.json").read_text())["rooms"]}
    else:
        rooms = {json.loads(f.read_text())["name"]: json.loads(f.read_text()) for f in Path(certs).glob("*.json")}
    for cid, sit, _ in cells:
        out[cid] = rooms.get(sit.name, {}).get("witnesses")
    return out


def table(runs, methods, wit) -> list[dict]:
    rows = []
    for m in methods:
        rs = [r for r in runs if r["method"] == m.name]
        out = {"variant": m.name}
        for part, keep in (("all", lambda r: True), ("witnessed", lambda r: (wit.get(r["cell"]) or 0) > 0),
                           ("no witness", lambda r: (wit.get(r["cell"]) or 0) == 0)):
            sub = [r for r in rs if keep(r)]
            solved = [r for r in sub if r["solved"]]
            out[part] = {"runs": len(sub), "solved": len(solved),
                         "clean": sum(bool(r.get("clean_on_mujoco")) for r in solved),
                         "ert": sum(r["evaluations"] for r in sub) / len(solved) if solved else None}
        out["seconds_median"] = float(np.median([r["seconds"] for r in rs])) if rs else None
        rows.append(out)
    return rows


def format_rows(rows) -> str:
    lines = ["| variant | solved | clean on MuJoCo (of solved) | ERT all | ERT witnessed | ERT no witness | "
             "solved, no witness | median s |", "|---|---|---|---|---|---|---|---|"]
    f = lambda v: "-" if v is None else f"{v:,.0f}"
    for r in rows:
        a, w, n = r["all"], r["witnessed"], r["no witness"]
        lines.append(f"| `{r['variant']}` | {a['solved']}/{a['runs']} | {a['clean']}/{a['solved']} | {f(a['ert'])} | "
                     f"{f(w['ert'])} | {f(n['ert'])} | {n['solved']}/{n['runs']} | {r['seconds_median']:.2f} |")
    return "\n".join(lines)


def run(rooms=None, seeds=3, variants=None, baselines=(), budget=None, workers=None, out_dir="out/tune") -> dict:
    """Run the variants (and baselines) on the first `rooms` rooms of rooms-dev; {rows, rooms, seeds, budget}."""
    from search.suite import BUDGET, Method, resolve_methods, run_suite
    from throwing.errors import UserError
    from training.generators import DEFAULT_NAME

    cells = dev_cells(rooms)
    if not cells:
        raise UserError("no certified rooms of rooms-dev yet (throwing rooms certify --split rooms-dev)")
    budget = BUDGET if budget is None else int(budget)
    methods = [Method(f"plan-{v}", "plan", f"the planner, variant {v}", generator=DEFAULT_NAME,
                      options=json.dumps(VARIANTS[v], sort_keys=True)) for v in (variants or list(VARIANTS))]
    methods += resolve_methods(list(baselines), [DEFAULT_NAME]) if baselines else []
    runs = run_suite(cells, methods, seeds=seeds, budget=budget, out_dir=out_dir, workers=workers, progress=True)
    return {"rows": table(runs, methods, witnesses_of(cells)), "rooms": len(cells), "seeds": int(seeds),
            "budget": budget}
