"""The coverage battery: does a generator produce the throws the data holds, situation by situation?

A *cell* is a situation s and a target D [m]: every target of every situation file with a
``targets`` key (:func:`throwing.cells.battery_cells`). Per cell:

- **dataset share**: among the reference dataset's throws landing within :data:`WINDOW` of D,
  the share whose objective for s (kinematic terms, plus its landing term with target D: its
  ``landing_tolerance`` or the default 3 cm, none where ``target_role`` is ``"condition"``) is exactly 0; the count of those *witness* throws beside it.
  Dataset throws are valid by construction, their landing is the dataset's ``landing_x``.
- **generator share**: of n motions G(z, D), z ~ U[-1, 1]^d (seeded), the share that are valid
  on the analytic backend, land within :data:`WINDOW` of D and have objective exactly 0.
- **ratio** = generator share / dataset share (None where the dataset share is 0). A ratio
  near 1 means the generator hands the latent search as many throws that fit the situation
  as the data has; 0 means the search cannot succeed there.

Per generator, against held-out dataset throws in each of :data:`PRDC_BINS` target bins:
precision / recall (Kynkaanniemi et al. 2019) and density / coverage (Naeem et al. 2020) with
k = :data:`PRDC_K` nearest neighbours, in the standardised 33-D motion space (each dimension
centred and scaled by the reference throws' mean and std), m reference throws per bin and m
generated ones with targets uniform in that bin. See :func:`prdc`.

``throwing coverage`` prints a table, ``--json`` everything, ``--out-dir DIR`` writes
``coverage.json`` and ``coverage.png``. Same seed, same result.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from throwing.cells import WINDOW, cell_id, select_cells  # noqa: F401 (WINDOW: re-exported)
from throwing import analytic, fileio
from throwing.errors import UserError
from throwing.contract import FieldError
from throwing.spec import DEFAULT_SPEC, TaskSpec

#: Generated motions per cell (default of --n).
N_SAMPLES = 20_000
#: Motions per objective evaluation: it allocates (chunk, 3, K) trajectory arrays (K = 200 samples),
#: so this keeps the memory of one evaluation well under 1 GB.
EVAL_CHUNK = 4096
#: Motions per generate call: bounds the memory of a generator's landing refinement (autograd
#: through (chunk, 3, K) trajectories), which otherwise grows with n.
GEN_CHUNK = 2048
#: Nearest neighbours of precision / recall / density / coverage.
PRDC_K = 5
#: Target bins of the prdc metrics, equal widths over the spec's target range (10 cm each).
PRDC_BINS = 6
#: Reference (and generated) throws per prdc bin.
PRDC_M = 2000
#: A generator "covers" a cell when its ratio reaches this (the line in the figure).
RATIO_GOAL = 0.5
#: The default --data: held-out throws made by `make data-heldout` (another seed than the training data).
DEFAULT_DATA = Path("out/data_heldout.npz")
PRDC_METRICS = ("precision", "recall", "density", "coverage")


def satisfies(theta_init, weights, situation, landing_x, target, spec: TaskSpec = DEFAULT_SPEC):
    """True where the situation's objective is exactly 0, (N,) bool; evaluated in chunks of
    :data:`EVAL_CHUNK` motions. landing_x (N,) [m] feeds the landing term (if the situation has one)."""
    from throwing import objective

    ok = np.zeros(len(theta_init), dtype=bool)
    for i in range(0, len(theta_init), EVAL_CHUNK):
        j = slice(i, i + EVAL_CHUNK)
        with np.errstate(invalid="ignore", over="ignore"):
            total, _ = objective.evaluate(theta_init[j], weights[j], situation, spec,
                                          landing_x=landing_x[j], target=target)
        ok[j] = total == 0
    return ok


def dataset_share(theta_init, weights, landing_x, situation, target, spec: TaskSpec = DEFAULT_SPEC) -> dict:
    """Dataset throws (N,) near the target and how many of them satisfy the situation:
    {near, witnesses, share (None where no throw is near)}."""
    near = np.flatnonzero(np.abs(landing_x - target) <= WINDOW)
    ok = satisfies(theta_init[near], weights[near], situation, landing_x[near], target, spec)
    n, k = len(near), int(ok.sum())
    return {"near": n, "witnesses": k, "share": k / n if n else None}


def _generated(gen, target, n, seed, spec):
    """n motions G(z, target), z ~ U[-1, 1]^d, and their analytic landing and validity."""
    from .generators import sample_inputs

    z, t = sample_inputs(n, gen.latent_dim, target=target, seed=seed)
    parts = [gen.generate(z[i:i + GEN_CHUNK], t[i:i + GEN_CHUNK]) for i in range(0, n, GEN_CHUNK)]
    th = np.concatenate([np.asarray(p[0], dtype=np.float64) for p in parts])
    w = np.concatenate([np.asarray(p[1], dtype=np.float64) for p in parts])
    sim = analytic.simulate(th, w, spec)
    return th, w, np.asarray(sim["landing_x"], dtype=np.float64), np.asarray(sim["valid"], dtype=bool)


def generator_share(generated, situation, target, spec: TaskSpec = DEFAULT_SPEC) -> dict:
    """Of the generated motions (theta_init, weights, landing_x, valid): {n, on_target (valid and
    within WINDOW of the target), satisfying (on target and objective 0), share = satisfying / n,
    any_landing_share = the share with objective 0 whatever their landing and validity}.

    The last one tells a generator's missing throws from its inaccurate ones: a cell whose
    any-landing share is near the data's but whose share is not has the throws, off target."""
    th, w, x, valid = generated
    with np.errstate(invalid="ignore"):
        on = valid & (np.abs(x - target) <= WINDOW)
    x = np.where(np.isfinite(x), x, 0.0)
    ok = satisfies(th, w, situation, x, target, spec)
    anywhere = satisfies(th, w, situation.without_landing(), x, target, spec) if situation.tolerance else ok
    k, n = int((ok & on).sum()), len(th)
    return {"n": n, "on_target": int(on.sum()), "satisfying": k, "share": k / n if n else 0.0,
            "any_landing_share": float(anywhere.mean()) if n else 0.0}


# ---------------------------------------------------------------------------- prdc
def prdc(real, fake, k=PRDC_K) -> dict:
    """Precision, recall (Kynkaanniemi et al. 2019), density and coverage (Naeem et al. 2020).

    real (N, D), fake (M, D): points in one feature space. r_i is the distance from real_i to its
    k-th nearest other real point, s_j the same among the fakes. With B(x, r) the open ball:
    precision = share of fakes inside some B(real_i, r_i); recall = share of reals inside some
    B(fake_j, s_j); density = (1 / kM) sum_j #{i: fake_j in B(real_i, r_i)}; coverage = share of
    reals whose ball holds a fake. Strict '<' as in the authors' reference code, so identical sets
    (without ties) give precision = recall = coverage = density = 1. Needs N, M > k.
    """
    import torch

    x = torch.as_tensor(np.asarray(real, dtype=np.float64))
    y = torch.as_tensor(np.asarray(fake, dtype=np.float64))
    if x.ndim != 2 or y.ndim != 2 or x.shape[1] != y.shape[1]:
        raise ValueError(f"real and fake must be (N, D) and (M, D), got {tuple(x.shape)} and {tuple(y.shape)}")
    if min(len(x), len(y)) <= k:
        raise ValueError(f"prdc needs more than k = {k} points in each set, got {len(x)} and {len(y)}")
    dist = lambda a, b: torch.cdist(a, b, compute_mode="donot_use_mm_for_euclid_dist")
    r = torch.kthvalue(dist(x, x), k + 1, dim=1).values  # k + 1: the point itself is the first
    s = torch.kthvalue(dist(y, y), k + 1, dim=1).values
    d = dist(x, y)  # (N, M)
    inside = d < r[:, None]
    return {"precision": float(inside.any(0).double().mean()),
            "recall": float((d < s[None, :]).any(1).double().mean()),
            "density": float(inside.sum(0).double().mean() / k),
            "coverage": float((d.min(1).values < r).double().mean())}


def prdc_bins(spec: TaskSpec = DEFAULT_SPEC) -> np.ndarray:
    """Edges (PRDC_BINS + 1,) of the prdc target bins [m]."""
    return np.linspace(*spec.target_range, PRDC_BINS + 1)


def reference_bins(landing_x, m=PRDC_M, seed=0, spec: TaskSpec = DEFAULT_SPEC):
    """Per prdc bin, the indices into landing_x (N,) [m] of at most m reference throws landing in it
    (a seeded subsample, sorted); the last bin includes its upper edge."""
    edges = prdc_bins(spec)
    out = []
    for i in range(PRDC_BINS):
        last = i == PRDC_BINS - 1
        idx = np.flatnonzero((landing_x >= edges[i]) & ((landing_x <= edges[i + 1]) if last else
                                                         (landing_x < edges[i + 1])))
        if len(idx) > m:
            idx = np.sort(np.random.default_rng([seed, i]).choice(idx, m, replace=False))
        out.append(idx)
    return out


def generator_prdc(gen, reference, ref_idx, mean, std, seed=0, k=PRDC_K, spec: TaskSpec = DEFAULT_SPEC):
    """prdc per bin of a generator: reference (N, 33) motion vectors, ref_idx from :func:`reference_bins`,
    mean / std (33,) the standardisation. Generated targets are uniform in each bin (same z per bin)."""
    from .generators import sample_inputs

    edges = prdc_bins(spec)
    rows = []
    for i, idx in enumerate(ref_idx):
        row = {"bin": [float(edges[i]), float(edges[i + 1])], "m": len(idx)}
        if len(idx) > k:
            z, t = sample_inputs(len(idx), gen.latent_dim, target_range=(edges[i], edges[i + 1]), seed=seed)
            fake = fileio.flatten(*gen.generate(z, t))
            row.update(prdc((reference[idx] - mean) / std, (fake - mean) / std, k))
        else:
            row.update(dict.fromkeys(PRDC_METRICS))
        rows.append(row)
    return rows


# ---------------------------------------------------------------------------- the battery
def label(gen) -> str:
    """A generator's column name: its name, plus '+refineN' with N landing-refinement steps."""
    name = getattr(gen, "name", None) or type(gen).__name__
    steps = int(getattr(gen, "refine_steps", 0) or 0)
    return f"{name}+refine{steps}" if steps else name


def load_reference(data_path, spec: TaskSpec = DEFAULT_SPEC):
    """(theta_init, weights, landing_x, meta) of the reference dataset; a one-line UserError if it is missing."""
    from .dataset import load_dataset

    if not Path(data_path).exists():
        raise UserError(f"dataset file {data_path} does not exist (run 'make data-heldout' to make "
                        f"{DEFAULT_DATA}, the held-out reference)")
    return load_dataset(data_path, spec)


def _summary(cells, lab):
    """Per generator: cells with reference witnesses, covered (ratio >= RATIO_GOAL), missed (ratio 0),
    median and min ratio, and the mean share of its motions that are valid and on target."""
    ratios = [c["generators"][lab]["ratio"] for c in cells if c["generators"][lab]["ratio"] is not None]
    return {"cells_with_data": len(ratios),
            "cells_covered": int(sum(r >= RATIO_GOAL for r in ratios)),
            "cells_missed": int(sum(r == 0 for r in ratios)),
            "median_ratio": float(np.median(ratios)) if ratios else None,
            "min_ratio": float(min(ratios)) if ratios else None,
            "on_target_mean": float(np.mean([c["generators"][lab]["on_target"] / c["generators"][lab]["n"]
                                             for c in cells])) if cells else None}


def coverage(generators, data_path=DEFAULT_DATA, cells=None, n=N_SAMPLES, seed=0, m=PRDC_M, k=PRDC_K,
             progress=False, spec: TaskSpec = DEFAULT_SPEC) -> dict:
    """The coverage battery of each generator against the reference dataset at `data_path`.

    generators: generator objects (``latent_dim``, ``generate(z, target)``; ``name`` and
    ``refine_steps`` label them) or checkpoint names / paths. cells: see :func:`select_cells`.
    Returns a JSON-ready dict: ``cells`` (per cell: dataset near / witnesses / share and, per
    generator label, n / on_target / satisfying / share / ratio), ``generators`` (per label:
    name, family, refine_steps, latent_dim, summary, prdc per bin and its mean), the settings.
    """
    from throwing.progress import bar as progress_bar

    from .generators import load_generator

    if int(n) <= 0:
        raise FieldError("n", f"must be positive, got {n}")
    if int(m) <= k:
        raise UserError(f"prdc needs more than k = {k} throws per bin, got m = {m}")
    cells = select_cells(cells)
    th, w, x, _ = load_reference(data_path, spec)
    gens = [load_generator(g) if isinstance(g, (str, Path)) else g for g in generators]
    labels = [label(g) for g in gens]
    if len(set(labels)) != len(labels):
        raise UserError(f"two generators have the same label ({', '.join(labels)})")
    bar = progress_bar(total=len(cells) * (1 + len(gens)) + len(gens), unit="cell", quiet=not progress,
               desc="coverage", dynamic_ncols=True)
    rows = []
    for s, t, path in cells:
        bar.set_postfix_str(f"dataset {cell_id(s, t)}")
        rows.append({"cell": cell_id(s, t), "situation": s.name, "target": float(t),
                     "file": None if path is None else str(path),
                     "keys": {kk: v for kk, v in s.to_dict().items()
                              if kk not in ("name", "description", "targets") and v is not None},
                     "dataset": dataset_share(th, w, x, s, t, spec), "generators": {}})
        bar.update()
    reference = fileio.flatten(th, w)
    mean, std = reference.mean(0), reference.std(0)
    std = np.where(std > 0, std, 1.0)
    ref_idx = reference_bins(x, m, seed, spec)
    out_gens = {}
    for gen, lab in zip(gens, labels):
        cache = {}
        for row, (s, t, _) in zip(rows, cells):
            bar.set_postfix_str(f"{lab} {row['cell']}")
            key = round(float(t), 9)
            if key not in cache:
                cache[key] = _generated(gen, t, int(n), seed, spec)
            g = generator_share(cache[key], s, t, spec)
            d = row["dataset"]["share"]
            g["ratio"] = g["share"] / d if d else None
            row["generators"][lab] = g
            bar.update()
        del cache
        bar.set_postfix_str(f"{lab} prdc")
        bins = generator_prdc(gen, reference, ref_idx, mean, std, seed, k, spec)
        bar.update()
        out_gens[lab] = {"name": getattr(gen, "name", None), "family": getattr(gen, "family", None),
                         "refine_steps": int(getattr(gen, "refine_steps", 0) or 0),
                         "latent_dim": int(gen.latent_dim), "summary": _summary(rows, lab), "prdc": bins,
                         "prdc_mean": {q: (float(np.mean([b[q] for b in bins if b[q] is not None]))
                                           if any(b[q] is not None for b in bins) else None)
                                       for q in PRDC_METRICS}}
    bar.close()
    return {"data": str(data_path), "n_reference": len(x), "window": WINDOW, "n": int(n), "seed": int(seed),
            "prdc_k": int(k), "prdc_m": int(m), "ratio_goal": RATIO_GOAL, "cells": rows, "generators": out_gens,
            "definitions": {
                "dataset share": f"share of the reference throws landing within {WINDOW} m of the target whose "
                                 "situation objective is exactly 0; witnesses: their count",
                "generator share": f"share of n motions G(z, target), z ~ U[-1, 1]^d, that are valid (analytic), "
                                   f"land within {WINDOW} m of the target and have objective exactly 0",
                "ratio": "generator share / dataset share",
                "prdc": f"precision, recall, density, coverage with k = {k} in the 33-D motion space standardised "
                        f"by the reference throws, m = {m} reference and m generated throws per target bin",
            }}


# ---------------------------------------------------------------------------- output
def _pct(v):
    return "-" if v is None else f"{100 * v:.3g} %"


def table(result) -> str:
    """The per-cell table (dataset share, witnesses, per generator share and ratio) and the prdc means."""
    labs = list(result["generators"])
    head = ["cell", "dataset", "witnesses"] + [f"{lab} {q}" for lab in labs for q in ("share", "ratio", "any x")]
    body = []
    for c in result["cells"]:
        r = [c["cell"], _pct(c["dataset"]["share"]), f"{c['dataset']['witnesses']}/{c['dataset']['near']}"]
        for lab in labs:
            g = c["generators"][lab]
            r += [_pct(g["share"]), "-" if g["ratio"] is None else f"{g['ratio']:.2f}",
                  _pct(g.get("any_landing_share"))]
        body.append(r)
    width = [max(len(str(x)) for x in col) for col in zip(head, *body)]
    fmt = lambda r: "  ".join(str(v).ljust(wd) if i == 0 else str(v).rjust(wd)
                              for i, (v, wd) in enumerate(zip(r, width)))
    lines = [fmt(head), fmt(["-" * wd for wd in width])] + [fmt(r) for r in body] + [""]
    num = lambda v, f: "-" if v is None else format(v, f)
    for lab, g in result["generators"].items():
        s, pm = g["summary"], g["prdc_mean"]
        lines.append(f"{lab}: ratio >= {result['ratio_goal']} in {s['cells_covered']}/{s['cells_with_data']} cells, "
                     f"missed (ratio 0) {s['cells_missed']}, median ratio {num(s['median_ratio'], '.2f')}; prdc mean "
                     + ", ".join(f"{q} {num(pm[q], '.3f')}" for q in PRDC_METRICS))
    lines.append("(any x: the share of generated motions that satisfy the situation whatever their landing and "
                 "validity: near the dataset's share with a low ratio = the throws are there, off target)")
    lines.append(f"(n = {result['n']} per cell, window {result['window'] * 100:g} cm, seed {result['seed']}, "
                 f"reference {result['data']}: {result['n_reference']} throws)")
    return "\n".join(lines)


def plot(result, path):
    """coverage.png: dataset vs generator shares per cell, the ratio per cell (lines at RATIO_GOAL
    and 1), both on log scales with 0 drawn as x at the bottom, and precision / recall / density /
    coverage per target bin. Written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FuncFormatter

    cells, gens = result["cells"], result["generators"]
    labs = list(gens)
    names = [c["cell"].replace("@", " @ ") + " m" for c in cells]
    xs = np.arange(len(cells))
    colours = plt.get_cmap("tab10").colors
    colour = {lab: colours[i % 10] for i, lab in enumerate(["dataset"] + labs)}
    fig = plt.figure(figsize=(max(10.0, 0.75 * len(cells) + 3), 13))
    grid = fig.add_gridspec(3, len(PRDC_METRICS), height_ratios=[1.2, 1, 0.8], hspace=0.75, wspace=0.3)
    ax_share, ax_ratio = fig.add_subplot(grid[0, :]), fig.add_subplot(grid[1, :])

    def bars(ax, series, scale):
        """Grouped bars of (label, values) on a log axis; None is left out, 0 drawn as x at the bottom."""
        width = 0.8 / len(series)
        vals = np.array([[np.nan if v is None else scale * v for v in vs] for _, vs in series], dtype=float)
        pos_min = np.nanmin(vals[vals > 0]) if (vals > 0).any() else 1.0
        floor = pos_min / 3
        for i, (lab, _) in enumerate(series):
            v, pos = vals[i], xs - 0.4 + width * (i + 0.5)
            ax.bar(pos, np.where(v > 0, v, np.nan), width, color=colour[lab], label=lab)
            ax.plot(pos[v == 0], np.full(int((v == 0).sum()), floor), "x", color=colour[lab], ms=7, mew=2)
        ax.set_yscale("log")
        ax.set_ylim(floor / 1.5, (np.nanmax(vals) if (vals > 0).any() else 1.0) * 8)  # headroom: the legend
        ax.yaxis.set_major_formatter(FuncFormatter(lambda y, _: f"{y:g}"))
        ax.set_xticks(xs, names, rotation=40, ha="right", fontsize=9)
        ax.set_xlim(-0.6, len(cells) - 0.4)
        ax.grid(axis="y", alpha=0.3)

    bars(ax_share, [("dataset", [c["dataset"]["share"] for c in cells])]
         + [(lab, [c["generators"][lab]["share"] for c in cells]) for lab in labs], 100)
    ax_share.set_ylabel("share satisfying the situation [%]")
    ax_share.set_title(f"Throws within {result['window'] * 100:g} cm of the target that satisfy the situation: "
                       f"reference data vs {result['n']} generated per cell (x: none)")
    ax_share.legend(fontsize=8, ncol=len(labs) + 1, loc="upper left")
    bars(ax_ratio, [(lab, [c["generators"][lab]["ratio"] for c in cells]) for lab in labs], 1)
    ax_ratio.axhline(RATIO_GOAL, color="k", ls="--", lw=1, label=f"ratio {RATIO_GOAL}")
    ax_ratio.axhline(1.0, color="0.5", ls=":", lw=1.5, label="ratio 1 (as often as the data)")
    ax_ratio.set_ylabel("generator share / dataset share")
    ax_ratio.set_title("Ratio per cell (x: the generator has none; no bar: no reference throw satisfies it)")
    ax_ratio.legend(fontsize=8, ncol=len(labs) + 2, loc="upper left")
    styles = ["o-", "s--", "^-", "D--", "v-", "P--"]
    for j, q in enumerate(PRDC_METRICS):
        ax = fig.add_subplot(grid[2, j])
        for i, lab in enumerate(labs):
            bins = gens[lab]["prdc"]
            ax.plot([np.mean(b["bin"]) for b in bins], [np.nan if b[q] is None else b[q] for b in bins],
                    styles[i % len(styles)], color=colour[lab], label=lab, alpha=0.85, ms=5)
        ax.set_title(q + (f" (k = {result['prdc_k']}, m = {result['prdc_m']} per bin)" if j == 0 else ""), fontsize=10)
        ax.set_xlabel("target bin centre [m]")
        ax.set_ylim(0, max(1.05, ax.get_ylim()[1]))
        ax.grid(alpha=0.3)
        if j == 0:
            ax.legend(fontsize=7)
    fileio.atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=110, format="png", bbox_inches="tight"),
                        suffix=".png")
    plt.close(fig)

