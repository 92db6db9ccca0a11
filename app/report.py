"""`throwing report`: assemble reports/REPORT.md from the outputs of every stage.

The inputs are the files the stage commands write (see the `report` and `reproduce`
targets of the Makefile); each number in the report names the command that produced it.
A missing input leaves its section marked "not run" instead of failing the report.

`throwing diversity-sheet` renders several latent samples for one target side by side
(the issue's "throws of different shapes for the same target"). The commands: :mod:`app.commands.report`.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from throwing import fileio
from throwing.errors import UserError, WriteError

PAPER = {
    "dataset_size": 282_500,
    "mean_error_pct": 9.0,
    "mean_error_cm": 9.0,
    "sim_vs_robot_cm": (1.4, 8.7),
}


def _load_json(path):
    """The JSON input at path (None where it is missing); a FIFO, a folder or bad JSON is a UserError."""
    path = Path(path)
    if not os.path.lexists(path):
        return None
    return fileio.load_json(path, "report input")


def _pct(x, digits=1):
    return "-" if x is None else f"{100 * x:.{digits}f} %"


def _cm(x, digits=2):
    return "-" if x is None else f"{100 * x:.{digits}f} cm"


class _Doc:
    def __init__(self, figures_dir: Path, rel: str, inputs=()):
        self.lines, self.figures_dir, self.rel, self.inputs = [], figures_dir, rel, list(inputs)

    def __call__(self, *lines):
        self.lines += lines

    def figure(self, src, name, caption):
        src = Path(src)
        if not src.exists():
            self(f"*(figure {name} not produced: {src} missing)*", "")
            return
        dest = self.figures_dir / name
        fileio.check_output(dest, inputs=self.inputs, what="a report figure")
        fileio.atomic_write(dest, lambda tmp: shutil.copyfile(src, tmp), suffix=src.suffix)  # a link: refused
        self(f"![{caption}]({self.rel}/{name})", f"*{caption}*", "")


def _dataset_section(doc, data_path, label, command):
    if data_path is None or not Path(data_path).exists():
        doc(f"*{label}: not run (`{command}`).*", "")
        return None
    meta = fileio.load_npz(data_path, "dataset file")["meta"]
    acc = np.asarray(meta["bins"]["acceptance"])
    doc(f"**{label}** (`{command}`): {meta['size']:,} motions from {meta['candidates']:,} uniform candidates "
        f"(valid rate {meta['valid_rate']:.2e}), levelled into {len(acc)} equal bins over "
        f"{meta['spec']['target_range'][0]}-{meta['spec']['target_range'][1]} m; per-bin acceptance "
        f"{acc.min():.2e} (rarest, farthest bin) to {acc.max():.2e}; {meta['seconds']:.0f} s at "
        f"{meta['candidates_per_s']:,.0f} candidates/s. Share of the dataset satisfying l1 / l2 kinematically: "
        f"{_pct(meta['situation_shares']['l1'])} / {_pct(meta['situation_shares']['l2'])}. "
        f"Diversity: per-dimension std {meta['diversity']['std_mean']:.3f} of the sampling range "
        f"(uniform 0.289), nearest-neighbour median {meta['diversity']['nn_median']:.2f}.", "")
    return meta


# ---------------------------------------------------------------- generators: coverage battery, search battery
#: Commands that write the inputs of the generator sections (see the Makefile's `report` target).
COVERAGE_CMD = "throwing coverage --out-dir DIR/coverage --refine-steps 0 3"
BATTERY_CMD = "throwing search-battery --checkpoint NAME --seeds 20 --out DIR/search_battery/NAME.json"
#: Marks a cell where the generator (coverage) or the search (battery) failed.
FAIL = "✗"
_READ_ERRORS = (OSError, ValueError, KeyError, TypeError, AttributeError, IndexError)


#: The paper's search experiments: the suite's paper preset (search.suite.PRESETS).
SEARCH_CMD = "throwing suite --preset paper --seeds 20 --out-dir DIR/search"


def _paper_suite_rows(doc, srch):
    """Summary rows of the suite's paper preset: each cell's default latent search, and the paper's
    comparison (latent vs action space on `compare`) in the suite's counts."""
    rows = {(r["method"], r["cell"]): r for r in srch["rows"]}
    latent = next((m for m in srch["methods"] if m.startswith("latent-") and "refine" not in m), None)
    n = srch["seeds"]
    for cell in ("l1@1.00", "l2@1.00"):
        r = rows.get((latent, cell))
        if r:
            doc(f"| latent search {cell.split('@')[0]}, target 1.0 m (within 3 cm) | objective 0 | `{latent}`: "
                f"{r['solved']}/{r['runs']} seeds solved, median landing error "
                f"{_val(r['landing_error_cm_median'], ' cm')} | `{SEARCH_CMD}` |")
    lat, act, lit = (rows.get((m, "compare@1.00")) for m in (latent, "action-centre", "action-literal"))
    if lat and act and lit:
        doc(f"| latent vs action space on `compare` ({n} seeds, {srch['budget']:,} simulated motions each) | "
            "5/5 vs 0/5 solved; 6 % vs 20 % error; 295 s vs 796 s | "
            f"`{latent}` {lat['solved']}/{lat['runs']}, ERT {_val(lat['ert'], '', '.0f')} evaluations; "
            f"action space, paper's start {lit['solved']}/{lit['runs']}, ERT {_val(lit['ert'], '', '.0f')}; "
            f"centred and range-scaled {act['solved']}/{act['runs']}, ERT {_val(act['ert'], '', '.0f')} | "
            f"`{SEARCH_CMD}` |")


def _val(x, unit="", fmt=".2f"):
    return "-" if x is None else f"{x:{fmt}}{unit}"


def _paper_suite_section(doc, srch, inputs):
    from search import suite_report

    doc(f"The paper's three situations at 1.0 m as a preset of the search suite (`{SEARCH_CMD}`; the whole "
        "battery: [SUITE.md](SUITE.md), `make suite`; with MuJoCo in the loop: [SUITE_mujoco.md](SUITE_mujoco.md), "
        "`make suite-mujoco`). "
        f"{srch['seeds']} seeds per method, {srch['budget']:,} simulated motions per run; a run solves a cell when "
        "its throw satisfies the situation and lands within the situation's tolerance (3 cm where it has none) of "
        f"the target, on the {srch['backend']} backend; {srch['seconds']:.0f} s in all.", "")
    doc(*suite_report.totals_table(srch), "", *suite_report.cell_tables(srch))
    figs = inputs / "search" / "figures" / f"suite-{srch['backend']}"
    doc.figure(figs / "sheet.png", "search_sheet.png", "Throws found for l1, l2 and compare (target 1.0 m) by each "
               "method (first solved seed).")
    doc.figure(figs / "ecdf.png", "search_ecdf.png", "Share of runs solved within x simulated motions, per method.")


#: The clutter battery's suites (`make suite-clutter`, `make suite-clutter-mujoco`), read from these
#: folders of the inputs where they were run.
CLUTTER_SUITES = (("suite-clutter", "SUITE_clutter.md", "make suite-clutter"),
                  ("suite-clutter-mujoco", "SUITE_clutter_mujoco.md", "make suite-clutter-mujoco"))


def clutter_section(doc, inputs):
    """The clutter battery beside the coverage battery: each backend's ERT split (witnessed cells,
    cells no stored throw solves, all) and pictures of throws found there on both backends."""
    from search import suite_report

    doc("The clutter battery (`--situations clutter`: fences, table-and-shelf gaps, ceilings, shelves, boxes "
        "in the workspace, baskets and combinations with l1 / l2; cells, witnesses and certificates in "
        "[docs/clutter.md](../docs/clutter.md)) beside the coverage battery: solids that bind the arm and the "
        "ball, judged on MuJoCo by its contacts.", "")
    ran = False
    for folder, md, cmd in CLUTTER_SUITES:
        res = _try_json(Path(inputs) / folder / "suite.json")
        if not res:
            continue
        ran = True
        doc(f"**{res['backend']}** (`{cmd}`, [{md}]({md}); {res['seeds']} seeds, {res['budget']:,} simulated "
            f"motions per run, {len(res['cells'])} cells of which {sum(not c['feasible'] for c in res['cells'])} "
            "without a witness):", "", *suite_report.ert_split_table(res), "")
    if not ran:
        doc("*not run (`make suite-clutter`, `make suite-clutter-mujoco`).*", "")
    figs = sorted((Path(inputs) / "clutter-figures").glob("*.png"))
    for f in figs:
        doc.figure(f, f"clutter_{f.name}", f"{f.stem.replace('_at_', '@').replace('_', ' ')}: analytic (left) and "
                   "MuJoCo with the solids as geoms (right) (`throwing clutter render`).")


def _try_json(path):
    """The JSON at path, or None where it is missing or unreadable."""
    try:
        return _load_json(path)
    except (OSError, ValueError):  # UserError is a ValueError
        return None


def _label(name, refine_steps) -> str:
    """A generator's label as `throwing coverage` writes it: NAME, plus '+refineN' with N refinement steps."""
    steps = int(refine_steps or 0)
    return f"{name}+refine{steps}" if steps else str(name)


def _display(name) -> str:
    """Short name of a generator: a shipped name as is; a checkpoint path as its run folder."""
    p = Path(str(name))
    if p.suffix == ".pt":
        return p.parent.name or str(name)
    return p.name if len(p.parts) > 1 else str(name)


def _checkpoint_dir(name) -> Path:
    from training.generators import SHIPPED, canonical_name

    name = canonical_name(name)
    if name in SHIPPED:
        return SHIPPED[name]
    p = Path(str(name))
    return p.parent if p.suffix == ".pt" else p


def _num(v, fmt):
    return "-" if v is None else format(v, fmt)


def _share(v):
    """A share as a percentage with 3 significant digits ('0 %' exactly for none)."""
    if v is None:
        return "-"
    x = 100 * v
    return "0 %" if x == 0 else (f"{x:.1f} %" if x >= 10 else (f"{x:.2f} %" if x >= 1 else f"{x:#.2g} %"))


def _ratio(v, goal):
    """Ratio: bold where it reaches the goal, marked where the generator has no such throw."""
    if v is None:
        return "-"
    if v == 0:
        return f"0 {FAIL}"
    text = f"{v:.2f}" if v >= 0.01 else f"{v:.1g}"
    return f"**{text}**" if v >= goal else text


def _secs(v):
    if v is None:
        return "-"
    return f"{v:.3g} s" if v < 100 else f"{v:,.0f} s"


def _duration(s):
    if s is None:
        return "-"
    return f"{s:.0f} s" if s < 120 else (f"{s / 60:.1f} min" if s < 7200 else f"{s / 3600:.1f} h")


def _table(head, rows):
    return ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] + ["| " + " | ".join(map(str, r)) + " |"
                                                                        for r in rows]


def _load_batteries(folder):
    """{label: result} of every search_battery/*.json (a later file of the same label replaces an
    earlier one) and the names of the files that could not be read."""
    found, bad = {}, []
    for path in sorted(Path(folder).glob("*.json")) if Path(folder).is_dir() else []:
        try:
            r = json.loads(path.read_text())
            lab = _label(r["generator"], r.get("refine_steps"))
            for c in r["cells"]:
                c["cell"], int(c["solved"]), int(c["runs"])
        except _READ_ERRORS:
            bad.append(path.name)
            continue
        r["_file"] = path.name
        found[lab] = r
    return found, bad


def _generators(cov, batteries) -> dict:
    """Every generator label of either input, best known order first (the shipped order, then by
    name and refinement steps; other checkpoints, such as a paper-scale run, before the shipped ones):
    {label: {name, refine_steps, family, coverage (its entry in coverage.json), battery}}."""
    from training.generators import SHIPPED

    gens = {}
    for lab, g in ((cov or {}).get("generators") or {}).items():
        gens[lab] = {"name": g.get("name") or lab.split("+refine")[0],
                     "refine_steps": int(g.get("refine_steps") or 0),
                     "family": g.get("family"), "coverage": g, "battery": None}
    for lab, r in batteries.items():
        e = gens.setdefault(lab, {"name": r["generator"], "refine_steps": int(r.get("refine_steps") or 0),
                                  "family": r.get("family"), "coverage": None, "battery": None})
        e["battery"] = r
        e["family"] = e["family"] or r.get("family")
    shipped = list(SHIPPED)
    key = lambda lab: (shipped.index(gens[lab]["name"]) if gens[lab]["name"] in shipped else -1,
                       str(gens[lab]["name"]), gens[lab]["refine_steps"])
    out = {lab: gens[lab] for lab in sorted(gens, key=key)}
    for lab, e in out.items():
        e["display"] = _label(_display(e["name"]), e["refine_steps"])
    return out


def _prdc_means(g) -> dict:
    """Mean precision / recall / density / coverage over the target bins of one coverage.json generator."""
    bins = g.get("prdc") or []
    out = {}
    for q in ("precision", "recall", "density", "coverage"):
        vals = [b[q] for b in bins if b.get(q) is not None]
        out[q] = float(np.mean(vals)) if vals else (g.get("prdc_mean") or {}).get(q)
    return out


def _battery_stats(r) -> dict:
    """cells fully solved, cells, runs solved, runs, median of the per-cell medians [s], the largest
    per-cell median [s] and its cell."""
    cells = r["cells"]
    med = [(c["seconds_median"], c["cell"]) for c in cells if c.get("seconds_median") is not None]
    return {"full": sum(int(c["solved"]) == int(c["runs"]) for c in cells), "cells": len(cells),
            "solved": sum(int(c["solved"]) for c in cells), "runs": sum(int(c["runs"]) for c in cells),
            "on_target": (sum(int(c["on_target"]) for c in cells) if all("on_target" in c for c in cells)
                          else None),
            "median_s": float(np.median([m for m, _ in med])) if med else None,
            "max": max(med) if med else (None, None)}


def _evaluation(name, refine_steps, inputs):
    """The analytic evaluation of a generator (with its refinement steps): the checkpoint folder's
    evaluation[_refineN].json, else the report inputs' one where it is of the same checkpoint."""
    fname = f"evaluation_refine{refine_steps}.json" if refine_steps else "evaluation.json"
    try:
        folder = _checkpoint_dir(name)
    except (TypeError, ValueError):
        return None
    ev = _try_json(folder / fname)
    if ev is not None:
        return ev
    ev = _try_json(Path(inputs) / fname)
    try:
        same = ev is not None and Path(ev["checkpoint"]).resolve() == (folder / "generator.pt").resolve()
    except (KeyError, TypeError, OSError):
        same = False
    return ev if same else None


def _training_seconds(name):
    """Training wall time: the `seconds` column of the last row of the checkpoint's losses.csv."""
    import csv

    try:
        with open(_checkpoint_dir(name) / "losses.csv", newline="") as f:
            last = None
            for last in csv.DictReader(f):
                pass
        return None if last is None else float(last["seconds"])
    except (OSError, KeyError, TypeError, ValueError):
        return None


def _config_name(name, ev):
    if ev and ev.get("config"):
        return ev["config"]
    cfg = _try_json(_checkpoint_dir(name) / "config.json")
    try:
        return cfg["config"]["name"]
    except (KeyError, TypeError):
        return None


def _coverage_section(doc, cov, gens, inputs):
    labs = [lab for lab, e in gens.items() if e["coverage"] is not None]
    goal = cov.get("ratio_goal", 0.5)
    from training.generators import SHIPPED

    steps = sorted({gens[lab]["refine_steps"] for lab in labs})
    names = list(dict.fromkeys(gens[lab]["name"] for lab in labs))
    picks = "" if all(n in SHIPPED for n in names) else "".join(f"--checkpoint {n} " for n in names)
    cmd = (f"throwing coverage {picks}--data {cov.get('data', '-')} --refine-steps {' '.join(map(str, steps))} "
           f"--out-dir {Path(inputs) / 'coverage'}")
    defs = cov.get("definitions") or {}
    dataset_def = defs.get("dataset share", "share of the reference throws near the target that satisfy the "
                                            "situation").split("; witnesses")[0]
    doc(f"Does a generator hand the latent search the throws the data holds, situation by situation? A *cell* is a "
        f"situation and a target (`throwing situations`). Printed by `{cmd}` ({cov.get('n', 0):,} generated "
        f"motions per cell, seed {cov.get('seed', '-')}, reference: {cov.get('n_reference', 0):,} held-out throws "
        f"of `{cov.get('data', '-')}`). Columns: *dataset share* is the {dataset_def}; *witnesses / near*: how many "
        f"reference throws satisfy the cell / land within {100 * cov.get('window', 0.03):g} cm of its target; "
        f"per generator, *share* is the {defs.get('generator share', 'share of generated motions that satisfy it')}, "
        f"and *ratio* is {defs.get('ratio', 'generator share / dataset share')} "
        f"(**bold**: ratio >= {goal:g}, the generator covers the cell; {FAIL}: it made no throw that satisfies the "
        "cell; -: no reference throw satisfies it).", "")
    rows = []
    for c in cov["cells"]:
        d = c["dataset"]
        row = [f"`{c['cell']}`", _share(d.get("share")), f"{d['witnesses']:,} / {d['near']:,}"]
        for lab in labs:
            g = c["generators"].get(lab)
            row.append("-" if g is None else f"{_share(g.get('share'))} / {_ratio(g.get('ratio'), goal)}")
        rows.append(row)
    heads = [f"{gens[lab]['display']}: share / ratio" for lab in labs]
    doc(*_table(["cell", "dataset share", "witnesses / near"] + heads, rows), "")
    doc(f"Per generator: cells covered (ratio >= {goal:g}) out of the cells with reference witnesses, cells where it "
        f"made none ({FAIL}), median and least ratio over those cells, the mean share of its motions that are valid "
        f"and land within {100 * cov.get('window', 0.03):g} cm of the target, and "
        f"{defs.get('prdc', 'precision, recall, density and coverage')}, each averaged over the target bins.", "")
    rows = []
    for lab in labs:
        g = gens[lab]["coverage"]
        s, pm = g.get("summary") or {}, _prdc_means(g)
        rows.append([f"`{gens[lab]['display']}`", g.get("family") or "-", gens[lab]["refine_steps"],
                     f"{_num(s.get('cells_covered'), 'd')} / {_num(s.get('cells_with_data'), 'd')}",
                     _num(s.get("cells_missed"), "d"), _num(s.get("median_ratio"), ".2f"),
                     _num(s.get("min_ratio"), ".2f"), _pct(s.get("on_target_mean")),
                     *(_num(pm[q], ".3f") for q in ("precision", "recall", "density", "coverage"))])
    doc(*_table(["generator", "family", "refine steps", f"ratio >= {goal:g}", f"none ({FAIL})", "median ratio",
                 "min ratio", "valid, on target", "precision", "recall", "density", "coverage"], rows), "")
    doc.figure(Path(inputs) / "coverage" / "coverage.png", "coverage.png",
               "Coverage battery: share of throws satisfying each cell in the reference data and per generator "
               f"(top), their ratio with the {goal:g} line (middle), precision / recall / density / coverage per "
               "target bin (bottom).")


def _battery_section(doc, gens, cov, inputs):
    labs = [lab for lab, e in gens.items() if e["battery"] is not None]
    order = [c["cell"] for c in (cov or {}).get("cells", [])]
    for lab in labs:
        order += [c["cell"] for c in gens[lab]["battery"]["cells"] if c["cell"] not in order]
    by = {lab: {c["cell"]: c for c in gens[lab]["battery"]["cells"]} for lab in labs}
    order = [cell for cell in order if any(cell in by[lab] for lab in labs)]
    definition = next((gens[lab]["battery"].get("definition") for lab in labs
                       if gens[lab]["battery"].get("definition")), None)
    seeds = {gens[lab]["battery"].get("seeds") for lab in labs}
    cmd = BATTERY_CMD.replace("DIR", str(inputs))
    if len(seeds) == 1 and None not in seeds:
        cmd = cmd.replace("--seeds 20", f"--seeds {seeds.pop()}")
    doc("The latent search as a user runs it, on every cell of the coverage battery and many seeds. Printed by "
        f"`{cmd}`." + (f" Each run: {definition}." if definition else "")
        + f" Each entry: seeds solved / seeds run, and the median wall seconds of the solved runs; {FAIL}: not every "
        "seed solved; -: the cell was not run for that generator.", "")
    rows = []
    for cell in order:
        row = [f"`{cell}`"]
        for lab in labs:
            c = by[lab].get(cell)
            if c is None:
                row.append("-")
                continue
            mark = "" if int(c["solved"]) == int(c["runs"]) else f" {FAIL}"
            row.append(f"{c['solved']}/{c['runs']}{mark}, {_secs(c.get('seconds_median'))}")
        rows.append(row)
    doc(*_table(["cell"] + [f"{gens[lab]['display']}: solved, median s" for lab in labs], rows), "")
    for lab in labs:
        r, st = gens[lab]["battery"], _battery_stats(gens[lab]["battery"])
        big, where = st["max"]
        doc(f"- `{gens[lab]['display']}` ({r.get('family') or '-'}, refine steps {gens[lab]['refine_steps']}, "
            f"{r.get('seeds', '-')} seeds; `{r['_file']}`): all solved: "
            f"**{'yes' if st['full'] == st['cells'] else 'no'}** "
            f"({st['full']}/{st['cells']} cells, {st['solved']}/{st['runs']} runs"
            + (f"; {st['on_target']} of the solutions land within the cell's window, 3 cm where it has none"
               if st["on_target"] is not None else "")
            + "); largest median "
            + (f"{_secs(big)} (`{where}`)." if big is not None else "- (nothing solved)."))
    doc("")


def _comparison_section(doc, gens, inputs):
    doc("One row per generator of the two batteries above. Mean error and valid: `throwing evaluate --checkpoint NAME "
        "--n 1000 [--refine-steps N]` on the analytic backend (`training/checkpoints/NAME/evaluation[_refineN].json`); "
        "training time: the last `seconds` of the checkpoint's `losses.csv`; covered, median ratio and mean recall: "
        "the coverage battery; search: cells where every seed solved / cells run, and the median over cells of the "
        "per-cell median seconds.", "")
    rows = []
    for lab, e in gens.items():
        ev = _evaluation(e["name"], e["refine_steps"], inputs)
        g = e["coverage"] or {}
        s = g.get("summary") or {}
        st = _battery_stats(e["battery"]) if e["battery"] is not None else None
        rows.append([f"`{e['display']}`", e["family"] or "-", _config_name(e["name"], ev) or "-",
                     "-" if not ev else f"{ev['mean_error_pct']:.2f} % ({ev['mean_error_cm']:.2f} cm)",
                     "-" if not ev else _pct(ev.get("valid_fraction")), _duration(_training_seconds(e["name"])),
                     "-" if not g else f"{_num(s.get('cells_covered'), 'd')} / {_num(s.get('cells_with_data'), 'd')}",
                     _num(s.get("median_ratio"), ".2f"), _num(_prdc_means(g)["recall"], ".3f") if g else "-",
                     "-" if st is None else f"{st['full']} / {st['cells']}",
                     "-" if st is None else _secs(st["median_s"])])
    doc(*_table(["generator", "family", "config", "mean error", "valid", "training time", "cells covered",
                 "median ratio", "mean recall", "search: cells solved", "search: median s"], rows), "")


def _summary_rows(doc, cov, gens):
    """Rows of the 'Paper vs this project' table: the search battery and the coverage of the default generator
    (training.generators.DEFAULT_NAME; else the first generator of the inputs)."""
    from training.generators import DEFAULT_NAME

    def pick(kind):
        labs = [lab for lab, e in gens.items() if e[kind] is not None]
        return DEFAULT_NAME if DEFAULT_NAME in labs else next(iter(labs), None)

    lab = pick("battery")
    if lab is not None:
        r, st = gens[lab]["battery"], _battery_stats(gens[lab]["battery"])
        big, where = st["max"]
        doc(f"| latent search on the coverage battery ({st['cells']} cells x {r.get('seeds', '-')} seeds) | - | "
            f"`{gens[lab]['display']}`: {st['full']}/{st['cells']} cells solved in every seed ({st['solved']}/"
            f"{st['runs']} runs); median search {_secs(st['median_s'])} (median of the cells' medians), slowest "
            f"cell {_secs(big)}" + (f" (`{where}`)" if where else "")
            + f" | `throwing search-battery --checkpoint {_display(gens[lab]['name'])} --seeds {r.get('seeds', 20)}` |")
    lab = pick("coverage")
    if lab is not None:
        s = gens[lab]["coverage"].get("summary") or {}
        goal = cov.get("ratio_goal", 0.5) if cov else 0.5
        text = (f"`{gens[lab]['display']}`: {_num(s.get('cells_covered'), 'd')}/"
                f"{_num(s.get('cells_with_data'), 'd')} cells (none in {_num(s.get('cells_missed'), 'd')}; "
                f"median ratio {_num(s.get('median_ratio'), '.2f')})")
        cands = [((b["coverage"].get("summary") or {}), b["display"]) for b in gens.values()
                 if b["coverage"] is not None]
        best = max(cands, key=lambda x: x[0].get("cells_covered") or 0) if cands else None
        if best and (best[0].get("cells_covered") or 0) > (s.get("cells_covered") or 0):
            text += (f"; best `{best[1]}`: {best[0]['cells_covered']}/"
                     f"{_num(best[0].get('cells_with_data'), 'd')}")
        doc(f"| generator coverage: cells with ratio >= {goal:g} | - | {text} | `throwing coverage` |")


def _guarded(doc, what, fn, *args):
    """Run a section writer; an input of an unexpected shape leaves a line (none where `what` is None,
    as inside a table) instead of failing the report."""
    mark = len(doc.lines)
    try:
        fn(doc, *args)
    except WriteError:  # an output that cannot be written ends the report (its inputs may be unreadable)
        raise
    except _READ_ERRORS as e:
        del doc.lines[mark:]
        if what:
            doc(f"*{what}: could not read the inputs ({type(e).__name__}: {e}).*", "")


#: Most files under --inputs that are checked against the outputs (a stage folder holds tens).
MAX_STAGE_FILES = 10_000


def stage_files(inputs) -> list[Path]:
    """The files under the --inputs folder (what the report reads), at most :data:`MAX_STAGE_FILES`."""
    out = []
    for root, _, names in os.walk(inputs):
        out += [Path(root) / n for n in names]
        if len(out) >= MAX_STAGE_FILES:
            break
    return out[:MAX_STAGE_FILES]


def check_figures(figures, report_dir=None) -> str:
    """`figures` (--figures: the figure folder, relative to the report's folder) when it stays inside
    that folder: a relative path without '..' (``../../x`` wrote the figures elsewhere, and the
    report's links pointed out of it), and, where `report_dir` is given, one that does not leave it
    through a symlink either. UserError (one line) otherwise."""
    text = str(figures)
    p = Path(text)
    if "\0" in text or p.is_absolute() or ".." in p.parts:
        raise UserError(f"--figures {text!r} leaves the report's folder; give a folder name inside it "
                        "(default figures)")
    if report_dir is not None:
        base = os.path.realpath(report_dir)
        real = os.path.realpath(os.path.join(base, text))
        if os.path.commonpath([base, real]) != base:
            raise UserError(f"--figures {text!r} leaves the report's folder {report_dir} (through a symlink, "
                            f"to {real}); give a folder inside it")
    return text


def build_checked(inputs="out/report", out="reports/REPORT.md", data="out/data.npz", data_paper=None,
                  title_note="", figures="figures") -> Path:
    """:func:`build`, its inputs checked: `inputs` must be a folder where it exists (a missing one marks
    every stage "not run"), and an input of the right syntax but the wrong shape (a list, a missing or
    mistyped field) is one UserError naming the folder (the report is written atomically, so nothing
    was replaced)."""
    if os.path.lexists(inputs) and not Path(inputs).is_dir():
        raise UserError(f"--inputs {inputs} is not a folder (the stage outputs: 'make report' writes "
                        "out/report)")
    try:
        return build(inputs, out, data=data, data_paper=data_paper, title_note=title_note, figures=figures)
    except UserError:
        raise  # already one line naming its file (UserError is a ValueError: not one of the shapes below)
    except (KeyError, TypeError, IndexError, AttributeError, ValueError) as e:
        raise UserError(f"an input under --inputs {inputs} does not have the shape its stage writes "
                        f"({e.__class__.__name__}: {str(e)[:80]}); rerun the stage that wrote it") from None


def build(inputs="out/report", out="reports/REPORT.md", data="out/data.npz", data_paper=None,
          title_note="", figures="figures") -> Path:
    """Write the report from the stage outputs under `inputs`; returns its path."""
    figures = check_figures(figures)  # before any folder is made
    inputs, out = Path(inputs), Path(out)
    # every file it reads: the datasets and each stage output under --inputs (none may be replaced)
    read = [data, data_paper, *stage_files(inputs)]
    made = next((p for p in reversed([out.parent, *out.parent.parents]) if not os.path.lexists(p)), None)
    _check_out(out, read, figures)  # makes the report's folder (removed again where refused)
    # the report and its figures land together or not at all; a folder it made is removed on an error
    with fileio.outputs_in(out.parent / figures, made=made) as fig_dir:
        return _write_report(inputs, out, data, data_paper, title_note, figures, fig_dir, read)


def _write_report(inputs, out, data, data_paper, title_note, figures, fig_dir, read) -> Path:
    """The report's sections, in order, written atomically to `out`."""
    doc = _Doc(fig_dir, figures, read)
    st = _read_stages(inputs)
    _intro(doc, title_note)
    _summary_table(doc, st, data, data_paper)
    doc("## Motion primitives", "")
    doc.figure(inputs / "primitives.png", "primitives.png",
               "The 10 rest-to-rest S-curve primitives and their velocities (`make primitives`).")
    doc("## Dataset", "")
    _dataset_section(doc, data_paper, "Paper-scale dataset", "throwing data --size 282500")
    _dataset_section(doc, data, "Default dataset", "throwing data --size 60000 --seed 0")
    _generator_section(doc, st.ev, st.ev_mj, inputs)
    _search_sections(doc, st, inputs)
    _backend_section(doc, st.cmp, inputs)
    _speed_section(doc, st.bench)
    text = "\n".join(doc.lines).rstrip() + "\n"

    def write(tmp):
        Path(tmp).write_text(text)

    fileio.atomic_write(out, write)
    return out


def _check_out(out: Path, read: list, figures: str):
    """Make the report's folder and check that `out` replaces none of the files `read` and that the
    figure folder stays inside the report's; where it is refused, the folders it made are removed."""
    missing = [p for p in [out.parent, *out.parent.parents] if not os.path.lexists(p)]
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        fileio.check_output(out, inputs=read, what="--out")
        check_figures(figures, out.parent)
    except UserError:
        for folder in missing:  # refused before any work: no folder left behind
            with contextlib.suppress(OSError):
                folder.rmdir()
        raise


@dataclass
class _Stages:
    """What the stages wrote under --inputs (None where a stage was not run)."""

    ev: dict | None  # evaluation.json
    ev_mj: dict | None  # evaluation_mujoco.json
    cmp: dict | None  # compare/compare.json
    srch: dict | None  # search/suite.json
    bench: dict | None  # bench.json
    cov: dict | None  # coverage/coverage.json (None as well where it has another shape)
    gens: dict  # :func:`_generators`
    bad_batteries: list  # the unreadable files of search_battery/


def _read_stages(inputs: Path) -> _Stages:
    """The stage outputs under `inputs`, read in a fixed order (a FIFO or bad JSON: UserError)."""
    ev = _load_json(inputs / "evaluation.json")
    ev_mj = _load_json(inputs / "evaluation_mujoco.json")
    cmp = _load_json(inputs / "compare" / "compare.json")
    srch = _try_json(inputs / "search" / "suite.json")
    bench = _load_json(inputs / "bench.json")
    cov = _try_json(inputs / "coverage" / "coverage.json")
    batteries, bad_batteries = _load_batteries(inputs / "search_battery")
    try:
        gens = _generators(cov, batteries)
    except _READ_ERRORS:  # a coverage.json of another shape: its section says so below
        cov, gens = None, _generators(None, batteries)
    return _Stages(ev, ev_mj, cmp, srch, bench, cov, gens, bad_batteries)


def _intro(doc, title_note: str):
    doc("# throwing-cgan: reproduction report", "",
        "Kutsuzawa et al., *Motion Generation Considering Situation with Conditional Generative Adversarial "
        "Networks for Throwing Robots*, reproduced. Produced by `make report` (quick: shipped generator, default "
        "dataset) or `make reproduce` (paper scale); every number below names the command that printed it. "
        "Where and why the reproduction differs from the paper: [docs/reproduction.md](../docs/reproduction.md)."
        + (f" {title_note}" if title_note else ""), "")


def _summary_table(doc, st: _Stages, data, data_paper):
    """The table "Paper vs this project": one row per quantity the paper reports and the stages measured."""
    ev, ev_mj, cmp = st.ev, st.ev_mj, st.cmp
    doc("## Paper vs this project", "",
        "| quantity | paper | this project | command |", "|---|---|---|---|")
    dmeta = fileio.load_npz(data, "dataset file")["meta"] if data and Path(data).exists() else None
    pmeta = fileio.load_npz(data_paper, "dataset file")["meta"] if data_paper and Path(data_paper).exists() else None
    if pmeta:
        doc(f"| training data | 282,500 motions | {pmeta['size']:,} motions ({pmeta['seconds']:.0f} s) | `make data-paper` |")
    if dmeta:
        doc(f"| training data (default) | - | {dmeta['size']:,} motions ({dmeta['seconds']:.0f} s) | `make data` |")
    if ev:
        doc(f"| generator mean error, 1000 motions | 9 % (9 cm) | `{Path(ev['checkpoint']).parent.name}`: {ev['mean_error_pct']:.2f} % "
            f"({ev['mean_error_cm']:.2f} cm), {_pct(ev['valid_fraction'])} valid | `throwing evaluate` |")
    if ev_mj:
        doc(f"| same, simulated on MuJoCo | (real robot: 1.4-8.7 cm off the simulation) | {ev_mj['mean_error_pct']:.2f} % "
            f"({ev_mj['mean_error_cm']:.2f} cm), {_pct(ev_mj['valid_fraction'])} valid | "
            f"`throwing evaluate --backend mujoco` |")
    if st.srch:
        _guarded(doc, None, _paper_suite_rows, st.srch)
    _guarded(doc, None, _summary_rows, st.cov, st.gens)
    if cmp:
        doc(f"| analytic vs MuJoCo landing, {cmp['n']} throws | - | median {_cm(cmp['landing_abs_diff_median'])}, "
            f"p90 {_cm(cmp['landing_abs_diff_p90'])} | `throwing compare` |")
    doc("")


def _generator_section(doc, ev, ev_mj, inputs: Path):
    """The default generator: its evaluation (analytic, and MuJoCo where run) and its figures."""
    gen_name = Path(ev["checkpoint"]).parent.name if ev else "-"
    doc(f"## The default generator (`{gen_name}`)" if ev else "## The default generator", "")
    if not ev:
        doc("*not run (`throwing evaluate`).*", "")
        return
    d = ev["diversity"]
    doc(f"`throwing evaluate --n 1000` on {ev['checkpoint'].split('/')[-2]} (config `{ev['config']}`, "
        f"step {ev['step']}): mean |landing - target| {ev['mean_error_cm']:.2f} cm = "
        f"{ev['mean_error_pct']:.2f} % of the target (paper: 9 %), valid {_pct(ev['valid_fraction'])}, "
        f"dropped {_pct(ev['drop_fraction'])}. Diversity at {d['target']} m across z: per-dimension std "
        f"{d['std_mean']:.3f} of the data range, initial-pose std {d['theta_init_std_deg']} deg.", "")
    if ev_mj:
        doc(f"On MuJoCo (`--backend mujoco`): {ev_mj['mean_error_pct']:.2f} % ({ev_mj['mean_error_cm']:.2f} cm), "
            f"valid {_pct(ev_mj['valid_fraction'])}, dropped {_pct(ev_mj['drop_fraction'])}.", "")
    doc.figure(inputs / "evaluation.png", "evaluation.png",
               "Target vs flying distance of 1000 generated throws (the paper's Fig. of the same name).")
    doc.figure(inputs / "losses.png", "losses.png", f"Training losses of `{gen_name}` (the paper's Fig. \"Training losses\" for a cWGAN-GP; "
               "negative log-likelihood and sample terms for a flow; the landing surrogate's regression error for the "
               "surrogate family, whose flow was trained before it).")
    doc.figure(inputs / "diversity.png", "diversity.png",
               "Six latent samples for the same target (`throwing diversity-sheet`): different throws.")


def _search_sections(doc, st: _Stages, inputs: Path):
    """The search and generator sections: the paper's latent search, the coverage battery, the search
    battery, the clutter battery and the generator comparison ("not run" where their inputs are missing)."""
    gens = st.gens
    doc("## Latent search (the paper's Simulation Results)", "")
    if st.srch:
        _guarded(doc, "paper preset of the suite", _paper_suite_section, st.srch, inputs)
    else:
        doc(f"*not run (`{SEARCH_CMD}`).*", "")
    doc("## Generators: coverage battery", "")
    if st.cov is not None and any(e["coverage"] is not None for e in gens.values()):
        _guarded(doc, "coverage battery", _coverage_section, st.cov, gens, inputs)
    else:
        doc(f"*not run (`{COVERAGE_CMD}`).*", "")
    doc("## Latent search on the battery", "")
    if any(e["battery"] is not None for e in gens.values()):
        _guarded(doc, "search battery", _battery_section, gens, st.cov, inputs)
    else:
        doc(f"*not run (`{BATTERY_CMD}`).*", "")
    if st.bad_batteries:
        doc(f"*(unreadable, left out: {', '.join(f'search_battery/{n}' for n in st.bad_batteries)})*", "")
    doc("## Search in clutter (the clutter battery)", "")
    _guarded(doc, "clutter battery", clutter_section, inputs)
    doc("## Generator comparison", "")
    if gens:
        _guarded(doc, "generator comparison", _comparison_section, gens, inputs)
    else:
        doc(f"*not run (`{COVERAGE_CMD}`; `{BATTERY_CMD}`).*", "")


def _backend_section(doc, cmp, inputs: Path):
    """Backend agreement: `throwing compare`'s landing and release differences, and its figure."""
    doc("## Backend agreement (analytic vs MuJoCo)", "")
    if not cmp:
        doc("*not run (`throwing compare`).*", "")
        return
    doc(f"`throwing compare --n {cmp['n']}`: released in both {cmp['released_both']:.3f}; |landing difference| "
        f"median {_cm(cmp['landing_abs_diff_median'])}, p90 {_cm(cmp['landing_abs_diff_p90'])}, max "
        f"{_cm(cmp['landing_abs_diff_max'])}; release time difference median "
        f"{1000 * cmp['release_time_diff_median']:.1f} ms; MuJoCo tracking error RMS (worst joint) "
        f"{1000 * max(cmp['track_rms_max']):.4f} mrad. For reference, the paper's simulation and robot "
        f"differed by 1.4-8.7 cm.", "")
    doc.figure(inputs / "compare" / "compare.png", "compare.png",
               "Analytic vs MuJoCo landing (left) and MuJoCo residual against the target (right).")


def _speed_section(doc, bench):
    doc("## Speed (`throwing bench`)", "")
    if bench:
        from app.bench import format_table

        doc("```", *format_table(bench).splitlines(), "```", "")
    else:
        doc("*not run (`throwing bench`).*", "")


def diversity_sheet(out, target=1.1, n=6, seed=0, checkpoint=None, allow_extrapolation=False):
    """Render n latent samples for one target, stacked into one PNG (analytic backend)."""
    import tempfile

    import imageio.v2 as iio

    from training.generators import check_targets, load_generator

    from throwing import render

    from training.generators import checkpoint_files

    out = fileio.check_output(out, inputs=[checkpoint, *checkpoint_files(checkpoint)], what="--out")
    if out.suffix.lower() != ".png":
        raise UserError(f"--out must be a .png file, got {out.name}")
    gen = load_generator(checkpoint)
    check_targets([target], gen, allow_extrapolation)
    rng = np.random.default_rng(seed)
    z = rng.uniform(-1, 1, (n, gen.latent_dim))
    th, w = gen.generate(z, np.full(n, target))
    frames = []
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "m.npz"
        np.savez(src, theta_init=th, weights=w, target=np.full(n, target), z=z)
        for i in range(n):
            png = Path(tmp) / f"{i}.png"
            render.render(src, png, index=i, backend="analytic")
            frames.append(iio.imread(png))
    rows = [np.concatenate(frames[i:i + 2], axis=1) for i in range(0, n - n % 2, 2)]
    sheet = np.concatenate(rows, axis=0)

    # encoded in memory, then written atomically: a write error is one line and the old sheet stays
    fileio.write_bytes(out, iio.imwrite("<bytes>", sheet, format="png"), suffix=".png")
    return out
