"""The clutter battery (``throwing/situations/clutter/``): witness counts and certificates.

The clutter battery is a second set of cells beside the coverage battery: situations with solids
(``[[box]]``), ceilings and baskets, some combined with the paper's flat limits. Its cells are read
with ``--situations clutter`` (:func:`throwing.cells.resolve_cells`) by ``throwing coverage``,
``throwing search-battery`` and ``throwing suite``, and a single one loads as ``clutter/NAME``.

- :func:`witness_counts`: per cell, the stored throws that solve it (*witnesses*: a valid throw
  on the analytic backend with objective exactly 0 for the cell's situation, its landing window
  included: :func:`throwing.cells.cell_situation`) and their share: witnesses over the stored
  throws landing within :data:`throwing.cells.WINDOW` of the target, or, for a basket cell,
  over all stored throws.
- Certificates (:data:`CERTIFICATES`, JSON): for every cell without a witness, a throw (33 numbers)
  that solves it, found by a search (:func:`certify`); :func:`check_certificate` re-simulates one and
  recomputes the objective (it trusts no stored flag).

``throwing clutter table [--data out/data_paper.npz] [--json]`` prints the witness table;
``throwing clutter certify CELL ...`` searches certificates for cells (a few thousand
evaluations each) and adds them to the certificate file (:mod:`app.commands.clutter`).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from throwing import analytic, fileio, geometry
from throwing.situation import CLUTTER_DIR
from throwing.spec import DEFAULT_SPEC, TaskSpec

from throwing import cells as situations

#: The certificate file: a throw that solves each cell the stored throws do not witness.
CERTIFICATES = CLUTTER_DIR / "certificates.json"
#: Motions per objective evaluation (bounds the (chunk, 3, K) trajectory arrays).
CHUNK = 4096
#: A cell's kind is the part of its situation's name before the first '_'.
KINDS = {
    "fence": "a box on the floor between the arm and the target: the ball must clear it",
    "gap": "a table below and a shelf above, the ball flies through the gap between them",
    "ceiling": "a low ceiling over the whole scene",
    "shelf": "a board above the arm",
    "workspace": "a box inside the arm's workspace",
    "basket": "two walls: the ball must land between them",
    "combo": "solids with the paper's flat limits (wall behind, arm range, floor, joint speeds)",
}


def kind_of(situation) -> str:
    """The kind of a clutter cell: its situation name's prefix (see :data:`KINDS`)."""
    k = situation.name.split("_", 1)[0]
    return k if k in KINDS else "other"


def clutter_cells(targets=None, cells=None):
    """[(cell id, Situation, target)] of the clutter battery (:func:`throwing.cells.resolve_cells`)."""
    return situations.resolve_cells("clutter", targets, cells)


def _cell_chunks(theta_init, weights, situation, target, spec: TaskSpec = DEFAULT_SPEC):
    """Yield (rows, objective, sim) per chunk of CHUNK motions: the analytic backend's result and the
    cell situation's objective (window included)."""
    from throwing import objective

    csit = situations.cell_situation(situation)
    for i in range(0, len(theta_init), CHUNK):
        th = np.ascontiguousarray(theta_init[i:i + CHUNK], dtype=np.float64)
        w = np.ascontiguousarray(weights[i:i + CHUNK], dtype=np.float64)
        sim = analytic.simulate(th, w, spec, threads=1)
        with np.errstate(invalid="ignore", over="ignore"):
            total, _ = objective.evaluate(th, w, csit, spec, landing_x=sim["landing_x"], target=target, sim=sim)
        yield slice(i, i + CHUNK), total, sim


def candidates(landing_x, situation, target, spec: TaskSpec = DEFAULT_SPEC):
    """Indices of the stored throws whose landing can satisfy the cell's landing window (the
    others cannot solve it: prefilter on the stored landing, which is the analytic one)."""
    csit = situations.cell_situation(situation)
    if csit.basket is not None:
        lo, hi = geometry.basket_inside(csit.basket, spec)
        return np.flatnonzero((landing_x >= lo - 1e-9) & (landing_x <= hi + 1e-9))
    return np.flatnonzero(np.abs(landing_x - target) <= csit.tolerance + 1e-9)


def witness_counts(cells, data, spec: TaskSpec = DEFAULT_SPEC) -> list[dict]:
    """Per cell (cell id, Situation, target): {cell, kind, near, witnesses, share, of}.

    data: (theta_init (N, 3), weights (N, 3, J), landing_x (N,)) of the stored throws. near: the
    stored throws landing within WINDOW of the target; share = witnesses / near, or for a basket
    cell witnesses / N (``of`` says which)."""
    from training.coverage import dataset_share  # the one definition of a witness (the suite's too)

    th, w, x = data[:3]
    rows = []
    for cid, sit, target in cells:
        share = dataset_share(th, w, x, situations.cell_situation(sit), target, spec)
        near, k = share["near"], share["witnesses"]
        basket = sit.basket is not None
        den = len(x) if basket else near
        rows.append({"cell": cid, "kind": kind_of(sit), "target": float(target), "near": near, "witnesses": k,
                     "share": k / den if den else None, "of": "all stored throws" if basket else "near"})
    return rows


def format_table(rows) -> str:
    lines = ["| cell | kind | stored near throws | witnesses | share |", "|---|---|---:|---:|---:|"]
    for r in rows:
        share = "-" if r["share"] is None else f"{100 * r['share']:.3g} %" + (" (of all)" if r["of"] != "near" else "")
        lines.append(f"| `{r['cell']}` | {r['kind']} | {r['near']:,} | {r['witnesses']:,} | {share} |")
    return "\n".join(lines)


# ---------------------------------------------------------------------------- certificates
def load_certificates(path=CERTIFICATES) -> dict:
    """{cell id: certificate} of the certificate file (theta_init [3], weights [3][J], landing_x, method...)."""
    d = json.loads(Path(path).read_text())
    return {c["cell"]: c for c in d["certificates"]}


def check_certificate(cert, situation, target, spec: TaskSpec = DEFAULT_SPEC) -> dict:
    """Re-simulate a certificate on the analytic backend and recompute its objective for the cell
    situation (window included): {solved, objective, terms, landing_x, valid}."""
    from throwing import objective

    th = np.asarray(cert["theta_init"], dtype=np.float64).reshape(1, spec.n_joints)
    w = np.asarray(cert["weights"], dtype=np.float64).reshape(1, spec.n_joints, spec.n_primitives)
    sim = analytic.simulate(th, w, spec, threads=1)
    total, terms = objective.evaluate(th, w, situations.cell_situation(situation), spec,
                                      landing_x=sim["landing_x"], target=target, sim=sim)
    valid = bool(sim["valid"][0])
    return {"solved": bool(total[0] == 0 and valid), "objective": float(total[0]),
            "terms": {k: float(v[0]) for k, v in terms.items()}, "landing_x": float(sim["landing_x"][0]),
            "valid": valid}


def objective_of(theta_init, weights, situation, target, spec: TaskSpec = DEFAULT_SPEC):
    """(N,) objective of the cell situation (window included) plus the engine's validity term."""
    from throwing import objective

    out = np.empty(len(theta_init))
    for rows, total, sim in _cell_chunks(theta_init, weights, situation, target, spec):
        out[rows] = total + objective.validity_term(sim, sim["landing_x"], spec)
    return np.where(np.isnan(out), np.inf, out)


#: Stored throws landing within this distance of the target [m] are ranked as certificate starts.
START_WINDOW = 0.1


def nearest_starts(data, situation, target, n, spec: TaskSpec = DEFAULT_SPEC):
    """The n stored throws landing inside the cell's window (:func:`candidates`; where fewer do,
    within :data:`START_WINDOW` of the target) with the smallest objective for the cell (clutter
    terms, window and validity included), best first: (theta_init, weights, objective)."""
    th, w, x = data[:3]
    idx = candidates(x, situation, target, spec)
    if len(idx) < n:
        idx = np.flatnonzero(np.abs(x - target) <= START_WINDOW)
    f = objective_of(th[idx], w[idx], situation, target, spec)
    order = np.argsort(f, kind="stable")[:n]
    return th[idx[order]], w[idx[order]], f[order]


def certify(situation, target, data, starts=8, budget=4000, sigma0=0.05, seed=0, start=None,
            spec: TaskSpec = DEFAULT_SPEC) -> dict | None:
    """Action-space CMA-ES (range-scaled, popsize 64, `budget` evaluations per start) on the cell
    situation, started at each of the `starts` stored throws nearest to solving it
    (:func:`nearest_starts`), or at the motion `start` (theta_init (1, 3), weights (1, 3, J)), until
    one run solves it. Returns the certificate dict or None."""
    from . import engine

    csit = situations.cell_situation(situation)
    ev = engine.Evaluator(csit, target, "analytic", spec)
    if start is None:
        th0, w0, f0 = nearest_starts(data, csit, target, starts, spec)
        where = "the stored throws nearest to solving the cell (objective {first:.3g} ... {this:.3g})"
    else:
        th0, w0 = (np.asarray(a, dtype=np.float64) for a in start)
        f0 = objective_of(th0, w0, csit, target, spec)
        where = "the given motion (objective {this:.3g})"
    spent = 0
    for k in range(len(th0)):
        sp = engine.ActionSpace(spec, sigma0=sigma0, start="centre")
        sp.x0 = sp.encode(th0[k:k + 1], w0[k:k + 1])[0]
        res = engine.run_search(sp, ev, seed=seed + k, max_evaluations=budget, max_updates=budget)
        spent += res.evaluations
        if res.solved:
            return {"theta_init": res.theta_init[0].tolist(), "weights": res.weights[0].tolist(),
                    "landing_x": float(res.landing_x), "target": float(target),
                    "method": f"action-space CMA-ES (range-scaled, sigma {sigma0}, popsize 64, at most {budget} "
                              f"evaluations a start, seed {seed + k}) from "
                              + where.format(first=f0[0], this=f0[k]) + f"; start {k + 1} solved it",
                    "evaluations": int(spent), "starts": k + 1}
        print(f"  start {k + 1}: objective {f0[k]:.4g} -> {res.objective:.4g} ({res.stop_reason}, "
              f"{res.evaluations} evaluations)", file=sys.stderr, flush=True)
    return None


def certify_chain(situation, target, data, via=(), sigma_via=0.02, **kw) -> dict | None:
    """:func:`certify` by continuation: first at the target ``via[0]`` from the stored throws, then
    at each next target of `via` and finally at `target`, each started from the previous solution
    (sigma `sigma_via`). Evaluations add up over the chain."""
    if not via:
        return certify(situation, target, data, **kw)
    steps, spent, cert = [], 0, None
    for k, t in enumerate(list(via) + [target]):
        args = dict(kw)
        if cert is not None:
            args.update(start=(np.asarray([cert["theta_init"]]), np.asarray([cert["weights"]])), sigma0=sigma_via)
        cert = certify(situation, t, data, **args)
        if cert is None:
            return None
        spent += cert["evaluations"]
        steps.append(f"target {t:.2f} m: {cert['method']} ({cert['evaluations']} evaluations)")
    cert.update(method="continuation over the targets " + ", ".join(f"{t:.2f}" for t in list(via) + [target])
                + " m: " + "; ".join(steps), evaluations=spent)
    return cert


def save_certificates(certs: dict, path=CERTIFICATES):
    body = {"about": "Throws that solve the clutter cells without a stored witness (out/data_paper.npz): "
                     "theta_init [rad], weights [rad] (3 x 10), the analytic landing [m] and how each was "
                     "found. tests/test_clutter_battery.py re-simulates them.",
            "certificates": [certs[k] | {"cell": k} for k in sorted(certs)]}
    fileio.save_json(path, body)


# ---------------------------------------------------------------------------- pictures
def render_figures(out_dir, runs_dir=None, methods=None, backend="both") -> list[str]:
    """Pictures of throws in clutter, each drawn on both backends (MuJoCo with the solids as geoms):
    the certificate of every cell without a witness, and (with `runs_dir`, a suite's ``runs/``
    folder) the first solved seed of each of `methods` on those cells. Returns the PNG paths."""
    import tempfile

    from throwing import render

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    certs = load_certificates()
    cells = {cid: (sit, t) for cid, sit, t in clutter_cells()}
    shots = [(cid, "certificate", np.asarray(c["theta_init"] + sum(c["weights"], []), dtype=np.float64))
             for cid, c in sorted(certs.items()) if cid in cells]
    for m in methods or ():
        for cid in sorted(certs):
            for f in sorted((Path(runs_dir) / m / cid).glob("*.json"), key=lambda p: int(p.stem))[:100]:
                r = fileio.load_json(f, "suite run file")
                if r.get("solved") is True:
                    shots.append((cid, f"{m} seed {r['seed']}", np.asarray(r["motion"], dtype=np.float64)))
                    break
    paths = []
    with tempfile.TemporaryDirectory() as tmp:
        for cid, what, x in shots:
            sit, target = cells[cid]
            th, w = fileio.unflatten(x[None])
            npz = Path(tmp) / "m.npz"
            fileio.save_npz(npz, meta={"situation": sit.to_dict(), "target": target},
                            theta_init=np.ascontiguousarray(th), weights=np.ascontiguousarray(w),
                            target=np.array([target]))
            name = f"{cid.replace('@', '_at_')}_{what.split()[0]}.png"
            render.render(npz, out_dir / name, backend=backend, situation=situations.cell_situation(sit))
            paths.append(str(out_dir / name))
            print(f"{cid} ({what}) -> {out_dir / name}", flush=True)
    return paths
