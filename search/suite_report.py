"""The suite's measures, tables and figures (:mod:`search.suite`).

Per method and cell, over its runs (seeds): solved share; evaluations to solve (median, p90, over
the solved runs); ERT, the expected running time of the COCO/BBOB benchmarks (evaluations spent
over all runs / number of solved runs; inf with none solved); median wall seconds per run; the
landing error [cm] of the solved runs' motions on the search backend and re-simulated on the other
backend, and how many stay solved there; the distance of the solved motions to the nearest dataset
throw (Euclidean over the 33 numbers [rad]; 0 = a copy of a stored throw).

Figures: the ECDF of evaluations to solve per method over the witnessed cells (COCO's runtime
distribution), the solved share by method and cell (heat map), and a snapshot sheet of the found
throws for a few cells side by side across methods.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from throwing import fileio
from throwing.contract import FieldError

from .plots import pyplot, save_figure

#: Solved motions whose nearest-dataset distance is computed per chunk (memory: chunk x dataset).
DIST_CHUNK = 32
#: Methods shown in the snapshot sheet (those present), and how many cells.
SHEET_CELLS = 3


def _q(values, p):
    v = [x for x in values if x is not None and np.isfinite(x)]
    return float(np.percentile(v, p)) if v else None


def nearest_distance(motions, data_x, exclude=None):
    """Distance [rad, Euclidean over 33 numbers] of each motion (M, 33) to its nearest row of data_x
    (N, 33); exclude (M,) int: a row of data_x each motion may not match (itself), or None."""
    motions = np.asarray(motions, dtype=np.float64)
    if not len(motions):
        return np.zeros(0)
    dn = (data_x ** 2).sum(1)
    out = np.empty(len(motions))
    for i in range(0, len(motions), DIST_CHUNK):
        m = motions[i:i + DIST_CHUNK]
        d2 = (m ** 2).sum(1)[:, None] + dn[None] - 2 * m @ data_x.T
        if exclude is not None:
            d2[np.arange(len(m)), exclude[i:i + DIST_CHUNK]] = np.inf
        out[i:i + DIST_CHUNK] = np.sqrt(np.maximum(d2.min(1), 0.0))
    return out


#: Stored throws whose distance to their nearest other stored throw gives the scale of the distances.
SELF_SAMPLE = 500


def _verify(runs, backend, situations=None):
    """Re-simulate every run's motion on the other backend (one batched call per situation with
    clutter, one for the rest): (name, x, valid, error, contacts); error: None, the error where no
    batch could be simulated, or {run index: error} of the batches that failed (their runs are left
    unjudged, the others keep their verdicts). situations: {cell id: Situation};
    MuJoCo then has the cell's solids in its scene, and contacts (M,) int are its contacts per run
    (arm steps + 1 where the ball touched a solid before landing; None where the other backend is
    the analytic one)."""
    from throwing.fileio import unflatten

    from .engine import other_backend_landing

    if not runs:
        return None, np.zeros(0), np.zeros(0, bool), None, None
    th, w = unflatten(np.array([r["motion"] for r in runs]))
    th, w = np.ascontiguousarray(th), np.ascontiguousarray(w)
    keys = [None] * len(runs)
    if situations:
        keys = [s if s is not None and s.has_clutter else None
                for s in (situations.get(r["cell"]) for r in runs)]
    x, v, contacts = np.full(len(runs), np.nan), np.zeros(len(runs), bool), np.zeros(len(runs), np.int64)
    other, failed = None, {}
    for key in dict.fromkeys(keys):
        idx = np.array([i for i, k in enumerate(keys) if k == key])
        other, xi, vi, err, ci = other_backend_landing(th[idx], w[idx], backend, situation=key, with_contacts=True)
        if err is not None:  # this batch's runs are not judged; the others keep their verdicts
            failed.update((int(i), f"{getattr(key, 'name', 'the rooms without clutter')}: {err}") for i in idx)
            continue
        x[idx] = np.atleast_1d(np.asarray(xi, dtype=float))
        v[idx] = np.atleast_1d(np.asarray(vi, dtype=bool))
        if ci is not None:
            contacts[idx] = (np.atleast_1d(ci["arm_obstacle_contacts"])
                             + np.atleast_1d(ci["ball_obstacle_contact"]).astype(np.int64))
    if len(failed) == len(runs):  # nothing judged: one error for all, as before
        return other, None, None, next(iter(failed.values())), None
    return other, x, v, failed or None, (contacts if other == "mujoco" else None)


def _run_error(err, i) -> str | None:
    """The verification error of run `i` (:func:`_verify`'s error: None, one for all, or per run)."""
    return err.get(i) if isinstance(err, dict) else err


def _error_text(err) -> str | None:
    """The report's line on verification errors: the one error, or how many runs a failed batch left."""
    if isinstance(err, dict):
        first = next(iter(err.values()))
        return f"{len(err):,} runs not re-simulated ({first[:200]})"
    return err


def _in_window(x, situation, cell) -> bool:
    """Whether landing x [m] is in the cell's window: within its tolerance of the target, or for a
    basket cell (no tolerance) between the basket's walls."""
    if cell["tolerance"] is not None:
        return abs(x - cell["target"]) <= cell["tolerance"] + 1e-12
    from throwing.geometry import basket_inside

    lo, hi = basket_inside(situation.basket)
    return lo <= x <= hi


def summarise(runs, cells, method_list, data, backend, budget, seeds, seed=0, verify=True) -> dict:
    """The suite's JSON summary: cells (with dataset witnesses), per (method, cell) rows, per method totals."""
    from training.coverage import dataset_share
    from training.dataset import load_dataset

    from throwing.cells import cell_situation

    from .rooms import shipped_witnesses

    dth, dw, dx, _ = load_dataset(data)
    known = shipped_witnesses(cells, data)  # a shipped split's rooms: their certificates count them
    cell_info = {}
    for cid, sit, target in cells:
        csit = cell_situation(sit)
        share = ({"witnesses": known[cid][0], "near": known[cid][1]} if cid in known
                 else dataset_share(dth, dw, dx, csit, target))
        cell_info[cid] = {"cell": cid, "situation": sit.name, "target": target,
                          "tolerance": csit.landing_tolerance, "witnesses": share["witnesses"],
                          "near": share["near"], "feasible": share["witnesses"] > 0}
    sits = {cid: cell_situation(sit) for cid, sit, _ in cells}
    other, ox, ov, oerr, ocontacts = (_verify(runs, backend, sits) if verify
                                      else (None, None, None, "not verified", None))
    solved_idx = [i for i, r in enumerate(runs) if r["solved"]]
    dist = np.full(len(runs), np.nan)
    data_x = fileio.flatten(dth, dw)
    if solved_idx:
        dist[solved_idx] = nearest_distance([runs[i]["motion"] for i in solved_idx], data_x)
    pick = np.random.default_rng(seed).choice(len(data_x), min(SELF_SAMPLE, len(data_x)), replace=False)
    self_nn = float(np.median(nearest_distance(data_x[pick], data_x, exclude=pick))) if len(data_x) > 1 else None
    for i, r in enumerate(runs):
        c = cell_info[r["cell"]]
        r["landing_error_cm"] = None if r["landing_x"] is None else abs(r["landing_x"] - c["target"]) * 100
        r["other_backend"] = other
        bad = _run_error(oerr, i)
        xo = None if bad or not np.isfinite(ox[i]) else float(ox[i])
        r["landing_x_other"] = xo
        r["landing_error_other_cm"] = None if xo is None else abs(xo - c["target"]) * 100
        # Still solved there: the kinematic terms do not depend on the backend, the landing does, and
        # on MuJoCo (the physical judge of a cell's solids) no contact with a solid is allowed.
        r["contacts_other"] = None if bad or ocontacts is None else int(ocontacts[i])
        r["solved_other"] = (None if bad else
                             bool(r["solved"] and ov[i] and xo is not None and _in_window(xo, sits[r["cell"]], c)
                                  and not r["contacts_other"]))
        r["dataset_distance"] = None if not np.isfinite(dist[i]) else float(dist[i])
    rows = []
    for m in method_list:
        for cid, _, _ in cells:
            rs = [r for r in runs if r["method"] == m.name and r["cell"] == cid]
            rows.append(_row(m.name, cid, rs, cell_info[cid]))
    totals = {m.name: _totals(m, [r for r in rows if r["method"] == m.name], runs, cell_info) for m in method_list}
    ref = next((m.name for m in method_list if m.kind == "latent" and not m.refine_steps), None)
    for t in totals.values():  # ERT against the first plain latent method's (the default generator's)
        base = totals[ref]["ert_witnessed"] if ref else None
        t["ert_ratio"] = t["ert_witnessed"] / base if base and t["ert_witnessed"] is not None else None
        t["ert_reference"] = ref
    return {"kind": "throwing-suite", "backend": backend, "other_backend": other, "other_backend_error": _error_text(oerr),
            "budget": budget, "seeds": seeds, "first_seed": seed, "data": str(data), "dataset_nn_median": self_nn,
            "methods": {m.name: m.description for m in method_list}, "cells": list(cell_info.values()),
            "rows": rows, "totals": totals,
            "definition": {
                "solved": "objective 0 for the situation (kinematic terms and the landing term with the cell's "
                          "tolerance), a valid throw on the search backend",
                "evaluations": "motions simulated: 1 per candidate sent through the backend, plus 2 per candidate "
                               "and landing-refinement step (a forward simulation and a gradient pass)",
                "ERT": "evaluations spent over all runs / solved runs (COCO)",
                "dataset_distance": "Euclidean distance over the 33 numbers [rad] to the nearest dataset throw",
                "witnesses": "dataset throws that solve the cell (analytic landing as stored)",
                "solved_other": "a solved run whose motion, re-simulated on the other backend (MuJoCo: with the "
                                "cell's solids as geoms), is a valid throw landing in the cell's window, with no "
                                "contact of the arm or the ball with a solid on MuJoCo"}}


def _row(method, cid, rs, cell):
    solved = [r for r in rs if r["solved"]]
    ev = [r["evaluations"] for r in solved]
    spent = sum(r["evaluations"] for r in rs)
    so = None if any(r.get("solved_other") is None for r in solved) else sum(r["solved_other"] for r in solved)
    return {"method": method, "cell": cid, "feasible": cell["feasible"], "runs": len(rs), "solved": len(solved),
            "share": len(solved) / len(rs) if rs else None,
            "evaluations_median": _q(ev, 50), "evaluations_p90": _q(ev, 90),
            "ert": spent / len(solved) if solved else None, "evaluations_spent": spent,
            "seconds_median": _q([r["seconds"] for r in rs], 50),
            "landing_error_cm_median": _q([r["landing_error_cm"] for r in solved], 50),
            "landing_error_other_cm_median": _q([r["landing_error_other_cm"] for r in solved], 50),
            "solved_other": so,
            "dataset_distance_median": _q([r["dataset_distance"] for r in solved], 50)}


def _ert(rows):
    """ERT pooled over cell rows: every evaluation they spent / every run they solved (None: none)."""
    solved = sum(r["solved"] for r in rows)
    return sum(r["evaluations_spent"] for r in rows) / solved if solved else None


def ert_split_table(result) -> list[str]:
    """ERT per method over the witnessed cells, the cells no stored throw solves, and all cells."""
    other = result.get("other_backend") or "the other backend"
    lines = ["| method | solved, all cells | ERT all cells | solved, witnessed | ERT witnessed | "
             f"solved, no witness | ERT no witness | solved plans clean on {other} |", "|---|---|---|---|---|---|---|---|"]
    for name, t in result["totals"].items():
        clean = t.get("solved_other_all")
        clean_text = "-" if clean is None else (f"{clean}/{t['solved_all']}" + (
            f" ({100 * clean / t['solved_all']:.1f} %)" if t["solved_all"] else ""))
        lines.append(f"| `{name}` | {t['solved_all']}/{t['runs_all']} | {_f(t['ert_all'])} | "
                     f"{t['witnessed_solved']}/{t['witnessed_runs']} | {_f(t['ert_witnessed'])} | "
                     f"{t['no_witness_solved']}/{t['no_witness_runs']} | {_f(t['ert_no_witness'])} | {clean_text} |")
    return lines


def _totals(m, rows, runs, cell_info):
    feas = [r for r in rows if r["feasible"]]
    rs = [r for r in runs if r["method"] == m.name and cell_info[r["cell"]]["feasible"]]
    solved = [r for r in rs if r["solved"]]
    return {"cells": len(rows), "witnessed_cells": len(feas),
            "witnessed_cells_all_solved": sum(r["solved"] == r["runs"] for r in feas),
            "witnessed_runs": len(rs), "witnessed_solved": len(solved),
            "no_witness_solved": sum(r["solved"] for r in rows if not r["feasible"]),
            "no_witness_runs": sum(r["runs"] for r in rows if not r["feasible"]),
            "ert_witnessed": (sum(r["evaluations"] for r in rs) / len(solved)) if solved else None,
            "ert_no_witness": _ert([r for r in rows if not r["feasible"]]),
            "ert_all": _ert(rows),
            "runs_all": sum(r["runs"] for r in rows), "solved_all": sum(r["solved"] for r in rows),
            "evaluations_median": _q([r["evaluations"] for r in solved], 50),
            "seconds_median": _q([r["seconds"] for r in rs], 50),
            "landing_error_cm_median": _q([r["landing_error_cm"] for r in solved], 50),
            "solved_other": (None if any(r.get("solved_other") is None for r in solved)
                             else sum(r["solved_other"] for r in solved)),
            "solved_other_all": (None if any(r["solved_other"] is None for r in rows)
                                 else sum(r["solved_other"] for r in rows)),
            "dataset_distance_median": _q([r["dataset_distance"] for r in solved], 50)}


# ---------------------------------------------------------------------------- text
def _f(v, fmt=".0f", none="-"):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return none
    return format(v, fmt)


def _of(k, n):
    return "-" if k is None else f"{k}/{n}"


def totals_table(result) -> list[str]:
    other = result.get("other_backend") or "other backend"
    lines = [f"| method | witnessed cells all solved | runs solved (witnessed cells) | ERT [evals] | median evals "
             f"to solve | ERT / ERT of `{next(iter(result['totals'].values()))['ert_reference']}` | median s per run | median landing error [cm] | solved when re-simulated on {other} | "
             "median distance to dataset [rad] | runs solved on no-witness cells |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, t in result["totals"].items():
        lines.append(f"| `{name}` | {t['witnessed_cells_all_solved']}/{t['witnessed_cells']} | "
                     f"{t['witnessed_solved']}/{t['witnessed_runs']} | {_f(t['ert_witnessed'])} | "
                     f"{_f(t['evaluations_median'])} | {_f(t['ert_ratio'], '.2f', 'inf')} | {_f(t['seconds_median'], '.3f')} | "
                     f"{_f(t['landing_error_cm_median'], '.2f')} | {_of(t['solved_other'], t['witnessed_solved'])} | "
                     f"{_f(t['dataset_distance_median'], '.3f')} | {t['no_witness_solved']} |")
    return lines


#: Beyond this many cells the report's per-cell section is one compact table (the random rooms).
COMPACT_CELLS = 40


def compact_cell_table(result) -> list[str]:
    """One row per cell: its witnesses and each method's solved runs (clean on the other backend)."""
    names = list(result["totals"])
    rows = {(r["method"], r["cell"]): r for r in result["rows"]}
    out = ["| cell | witnesses | " + " | ".join(f"`{n}`" for n in names) + " |",
           "|---|---:|" + "---|" * len(names)]
    for c in result["cells"]:
        cells = []
        for n in names:
            r = rows.get((n, c["cell"]))
            if r is None:
                cells.append("-")
                continue
            so = "" if r["solved_other"] is None else f" ({r['solved_other']})"
            cells.append(f"{r['solved']}/{r['runs']}{so}")
        out.append(f"| `{c['cell']}` | {c['witnesses']} | " + " | ".join(cells) + " |")
    out += ["", "*Solved runs per method (in brackets: of those, clean when re-simulated on the other backend).*", ""]
    return out


def cell_tables(result) -> list[str]:
    if len(result["cells"]) > COMPACT_CELLS:
        return compact_cell_table(result)
    out = []
    cells = result["cells"]
    for c in cells:
        tol = "the basket" if c['tolerance'] is None else f"tolerance {c['tolerance'] * 100:g} cm"
        out += [f"**{c['cell']}** ({tol}; dataset witnesses {c['witnesses']}"
                f"/{c['near']} throws near the target{'' if c['feasible'] else ', **no witness**'})", "",
                "| method | solved | evals median / p90 | ERT | median s | landing error [cm] search / other | "
                "solved on other | dataset distance |", "|---|---|---|---|---|---|---|---|"]
        for r in result["rows"]:
            if r["cell"] != c["cell"]:
                continue
            out.append(f"| `{r['method']}` | {r['solved']}/{r['runs']} | {_f(r['evaluations_median'])} / "
                       f"{_f(r['evaluations_p90'])} | {_f(r['ert'])} | {_f(r['seconds_median'], '.3f')} | "
                       f"{_f(r['landing_error_cm_median'], '.2f')} / {_f(r['landing_error_other_cm_median'], '.2f')} | "
                       f"{_f(r['solved_other'], 'd')} | {_f(r['dataset_distance_median'], '.3f')} |")
        out.append("")
    return out


def format_table(result) -> str:
    lines = [f"suite: {len(result['cells'])} cells ({sum(c['feasible'] for c in result['cells'])} witnessed), "
             f"{result['seeds']} seeds, budget {result['budget']} evaluations, backend {result['backend']}",
             f"{'method':<24} {'cells':>7} {'runs':>9} {'ERT':>7} {'evals':>6} {'err cm':>7} {'other':>9}"]
    for name, t in result["totals"].items():
        lines.append(f"{name:<24} {t['witnessed_cells_all_solved']:>3}/{t['witnessed_cells']:<3} "
                     f"{t['witnessed_solved']:>4}/{t['witnessed_runs']:<4} {_f(t['ert_witnessed'], '7.0f', '    inf')} "
                     f"{_f(t['evaluations_median'], '6.0f', '     -')} {_f(t['landing_error_cm_median'], '7.2f', '      -')} "
                     f"{_of(t['solved_other'], t['witnessed_solved']):>9}")
    return "\n".join(lines)


# ---------------------------------------------------------------------------- figures
def ecdf_figure(result, runs, path, witnessed=True):
    """Share of runs on witnessed cells (`witnessed` False: on the cells without a witness) solved
    within x evaluations, per method (log x)."""
    plt = pyplot()
    feas = {c["cell"] for c in result["cells"] if c["feasible"] == witnessed}
    fig, ax = plt.subplots(figsize=(7.5, 4.6))
    budget = result["budget"]
    lo = 16
    xs = np.unique(np.r_[np.geomspace(lo, budget, 300), budget])
    cmap = plt.get_cmap("tab20")
    for i, name in enumerate(result["totals"]):
        rs = [r for r in runs if r["method"] == name and r["cell"] in feas]
        if not rs:
            continue
        ev = np.sort([r["evaluations"] for r in rs if r["solved"]])
        y = np.searchsorted(ev, xs, side="right") / len(rs)
        ax.step(xs, y, where="post", lw=1.6, color=cmap(i % 20), ls="-" if name.startswith(("latent", "random"))
                else "--", label=name)
    ax.set_xscale("log")
    ax.set_xlim(lo, budget * 1.05)
    ax.set_ylim(0, 1.02)
    ax.set_xlabel("simulated motions (evaluations)")
    ax.set_ylabel("share of runs solved")
    ax.set_title(f"Runtime distribution over {len(feas)} {'witnessed cells' if witnessed else 'cells without a witness'}"
                 f" x {result['seeds']} seeds ({result['backend']} backend)", fontsize=10)
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    save_figure(fig, path)


def heatmap_figure(result, path):
    """Solved share by method (rows) and cell (columns); no-witness cells marked."""
    plt = pyplot()
    names = list(result["totals"])
    cells = [c["cell"] for c in result["cells"]]
    share = np.full((len(names), len(cells)), np.nan)
    for r in result["rows"]:
        share[names.index(r["method"]), cells.index(r["cell"])] = r["share"]
    many = len(cells) > COMPACT_CELLS  # the random rooms: no labels per cell, witnessed ones first
    if many:
        order = sorted(range(len(cells)), key=lambda j: (not result["cells"][j]["feasible"], cells[j]))
        share, cells = share[:, order], [cells[j] for j in order]
    fig, ax = plt.subplots(figsize=(min(max(6, 0.42 * len(cells) + 3), 16), 0.42 * len(names) + 2))
    im = ax.imshow(share, vmin=0, vmax=1, cmap="viridis", aspect="auto", interpolation="nearest")
    if many:
        n_w = sum(c["feasible"] for c in result["cells"])
        ax.axvline(n_w - 0.5, color="w", lw=1.5)
        ax.set_xticks([n_w / 2, n_w + (len(cells) - n_w) / 2])
        ax.set_xticklabels([f"{n_w} witnessed cells", f"{len(cells) - n_w} without a witness"], fontsize=8)
    else:
        ax.set_xticks(range(len(cells)))
        ax.set_xticklabels([c + ("" if result["cells"][j]["feasible"] else " (no witness)")
                            for j, c in enumerate(cells)], rotation=70, ha="right", fontsize=7)
    ax.set_yticks(range(len(names)))
    ax.set_yticklabels(names, fontsize=7)
    for i in range(len(names)):
        for j in range(len(cells)):
            if np.isfinite(share[i, j]) and not many:
                ax.text(j, i, f"{share[i, j] * 100:.0f}", ha="center", va="center", fontsize=6,
                        color="w" if share[i, j] < 0.6 else "k")
    fig.colorbar(im, ax=ax, label="share of seeds solved")
    ax.set_title(f"Solved share (%) by method and cell, {result['seeds']} seeds, {result['backend']} backend",
                 fontsize=10)
    save_figure(fig, path)


def sheet_figure(result, runs, cells, path, spec=None):
    """Found throws (arm frames overlaid, ball path, limits) for a few witnessed cells x methods."""
    from throwing import analytic
    from throwing.fileio import unflatten
    from throwing.spec import DEFAULT_SPEC

    from .plots import draw_limits

    spec = spec or DEFAULT_SPEC
    plt = pyplot()
    feas = [c for c in cells if next(x for x in result["cells"] if x["cell"] == c[0])["feasible"]]
    pick = [feas[int(round(k))] for k in np.linspace(0, len(feas) - 1, min(SHEET_CELLS, len(feas)))] if feas else []
    pick = list(dict.fromkeys(pick))
    names = list(result["totals"])
    if not pick:
        return False
    fig, axes = plt.subplots(len(pick), len(names), figsize=(2.0 * len(names), 2.0 * len(pick)), squeeze=False)
    sh = spec.shoulder_height
    for i, (cid, sit, target) in enumerate(pick):
        for j, name in enumerate(names):
            a = axes[i, j]
            rs = sorted((r for r in runs if r["method"] == name and r["cell"] == cid), key=lambda r: r["seed"])
            r = next((r for r in rs if r["solved"]), rs[0] if rs else None)
            draw_limits(a, sit, target, False)
            if r is not None:
                th, w = unflatten(np.array([r["motion"]]), spec)
                sim = analytic.simulate(np.ascontiguousarray(th), np.ascontiguousarray(w), spec, trajectories=True)
                pts, ball = sim["points"][0], sim["ball"][0]
                for k in np.linspace(0, pts.shape[-1] - 1, 6).round().astype(int):
                    a.plot(np.r_[0.0, pts[:, 0, k]], np.r_[sh, pts[:, 1, k]], "-", color="tab:blue", lw=0.8,
                           alpha=0.35 + 0.65 * k / pts.shape[-1])
                a.plot(ball[0], ball[1], "--", color="tab:red", lw=0.8)
                a.set_title(f"seed {r['seed']}: " + ("solved" if r["solved"] else "not solved"), fontsize=6,
                            color="k" if r["solved"] else "tab:red")
            a.set_xlim(-0.6, 1.5)
            a.set_ylim(-0.05, sh + 0.8)
            a.set_aspect("equal")
            a.set_xticks([])
            a.set_yticks([])
            if i == 0:
                a.text(0.5, 1.25, name, transform=a.transAxes, ha="center", fontsize=6.5, weight="bold")
            if j == 0:
                a.set_ylabel(cid, fontsize=7)
    fig.suptitle(f"Found throws (first solved seed) by cell and method, {result['backend']} backend", fontsize=9)
    save_figure(fig, path)
    return True


#: The figures of a report, in its figures folder.
FIGURES = ("ecdf.png", "ecdf_no_witness.png", "heatmap.png", "sheet.png")


def figures_folder(report, figures, backend) -> tuple[Path, Path]:
    """(the folder relative to the report, the folder) that a report's figures go to: `figures`
    (relative to the report's folder), else figures/suite-BACKEND."""
    rel = Path(figures) if figures else Path("figures") / f"suite-{backend}"
    return rel, Path(report).parent / rel


def check_report_outputs(report, figures, backend, inputs) -> None:
    """Before any work: the report and its figures may be written (a figures folder that is a file,
    or a figure that is one of the command's inputs, is a one-line FieldError)."""
    fileio.check_output(report, inputs=inputs, what="--report")
    _, fig_dir = figures_folder(report, figures, backend)
    existing = next((p for p in [fig_dir, *fig_dir.parents] if os.path.lexists(p)), None)
    if existing is not None and not existing.is_dir():
        raise FieldError("figures", f"{figures or fig_dir}: {existing} is not a folder")
    if fig_dir.is_dir():  # its figures: not inputs, and not links to files elsewhere
        fileio.check_output_dir(fig_dir, inputs=inputs, what="--figures", names=FIGURES)


def write_markdown(result, runs, cells, report, figures=None):
    """The report (markdown) at `report` with its figures in the folder `figures` beside it."""
    report = Path(report)
    fig_rel, fig_dir = figures_folder(report, figures, result["backend"])
    with fileio.outputs_in(fig_dir):  # the figures and the report, all of them or none
        has_no_witness, has_sheet = _write_figures(result, runs, cells, fig_dir)
        _write_report_text(result, runs, report, fig_rel, has_no_witness, has_sheet)
    return report


def _write_figures(result, runs, cells, fig_dir) -> tuple[bool, bool]:
    """The report's figures in `fig_dir`; (whether it drew the no-witness ECDF, whether a sheet)."""
    ecdf_figure(result, runs, fig_dir / "ecdf.png")
    has_no_witness = any(not c["feasible"] for c in result["cells"])
    if has_no_witness:
        ecdf_figure(result, runs, fig_dir / "ecdf_no_witness.png", witnessed=False)
    heatmap_figure(result, fig_dir / "heatmap.png")
    return has_no_witness, sheet_figure(result, runs, cells, fig_dir / "sheet.png")


def _write_report_text(result, runs, report, fig_rel, has_no_witness, has_sheet):
    n_feas = sum(c["feasible"] for c in result["cells"])
    d = result["definition"]
    md = [f"# Search suite ({result['backend']} backend)", "",
          f"Printed by `{result.get('command') or 'throwing suite'}` ({result.get('seconds', 0):.0f} s for this "
          f"invocation, {result.get('runs_resumed', 0)} of {len(runs)} runs resumed from earlier invocations; the "
          f"searches themselves took {result.get('search_seconds_total', 0):.0f} s summed over runs). "
          f"{len(result['cells'])} cells ({n_feas} with a dataset witness), {len(result['methods'])} methods, "
          f"{result['seeds']} seeds each (seeds {result['first_seed']}..{result['first_seed'] + result['seeds'] - 1}), "
          f"budget {result['budget']:,} simulated motions per run; dataset `{result['data']}`.", "",
          f"- **Solved**: {d['solved']}.",
          f"- **Evaluations**: {d['evaluations']}.",
          f"- **ERT**: {d['ERT']}. **Dataset distance**: {d['dataset_distance']}; for scale, a stored throw's "
          f"distance to its nearest other stored throw has median {_f(result.get('dataset_nn_median'), '.3f')} "
          f"({SELF_SAMPLE} sampled).",
          f"- **Witnesses**: {d['witnesses']}.", "",
          "## Methods", "", "| method | what it does |", "|---|---|"]
    md += [f"| `{k}` | {v} |" for k, v in result["methods"].items()]
    md += ["", "## All cells", "", *totals_table(result), "",
           "ERT pooled over the witnessed cells, over the cells that no stored throw solves, and over all "
           "cells (every evaluation spent / every run solved):", "", *ert_split_table(result), "",
           "![Runtime distribution](" + str(fig_rel / "ecdf.png") + ")", "",
           "*The share of runs on witnessed cells solved within x simulated motions (COCO's runtime distribution).*",
           "", *(["![Runtime distribution, no witness](" + str(fig_rel / "ecdf_no_witness.png") + ")", "",
                  "*The same over the cells that no stored throw solves.*", ""] if has_no_witness else []), "![Solved share by cell](" + str(fig_rel / "heatmap.png") + ")", ""]
    if has_sheet:
        md += ["![Found throws](" + str(fig_rel / "sheet.png") + ")", "",
               "*Found throws of a few cells across methods (arm frames light to dark, ball dashed, limits "
               "dash-dotted, target marked).*", ""]
    md += ["## Per cell", "", *cell_tables(result)]
    text = "\n".join(md) + "\n"
    fileio.atomic_write(report, lambda tmp: Path(tmp).write_text(text))
