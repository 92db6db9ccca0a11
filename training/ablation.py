"""`throwing ablation`: the paper's cWGAN-GP losses alone, one open choice changed per variant.

Each variant is a named config of :data:`training.cgan.ABLATION` (``throwing train --config
abl-...`` trains one by hand). For each, this command trains it into ``OUT_DIR/NAME`` (resuming
a run that was interrupted, skipping one that is finished), then measures it:

- ``throwing evaluate --n 1000`` (analytic): mean error, valid, error of the valid throws, drop;
- ``throwing coverage --n N`` against held-out throws: smallest ratio, cells covered, recall.

Every result is written to ``OUT_DIR/ablation.json`` as soon as it is measured (atomically), and
the ranked table to ``OUT_DIR/ABLATION.md``. ``make ablation`` runs the whole ablation. Before any
training the run folders and every file written (each RUN_DIR's files, ablation.json, ABLATION.md)
are checked against the inputs (--data, --heldout, --wide-data), and an existing ablation.json must
hold rows of the shape this command writes: a damaged one is a one-line error (it is never
silently rebuilt: the rows of variants not asked for this time would be lost). An interrupted run
is resumed by the same ``throwing ablation`` command.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

from throwing import fileio
from throwing.errors import UserError

from . import cgan
from .generators import GENERATOR_FILE, STATE_FILE

#: Variants trained on the paper's weight range [-2, 2) (the --wide-data dataset).
WIDE = ("abl-w2",)
RESULTS = "ablation.json"
TABLE = "ABLATION.md"


def _finished(run_dir: Path) -> bool:
    path = run_dir / GENERATOR_FILE
    if not path.exists():
        return False
    obj = fileio.load_torch(path, "checkpoint")
    if not isinstance(obj, dict):
        raise UserError(f"checkpoint {path} is not a checkpoint of this project")
    return obj.get("step") == obj.get("total_steps")


#: The fields of a row of ablation.json that the table and the summary line read: numbers, and
#: numbers or null (measurements that may be missing).
_NUMBERS = ("mean_error_pct", "valid_pct", "drop_pct", "train_seconds")
_NUMBERS_OR_NULL = ("valid_error_pct", "landing_std_cm_fixed_target", "min_ratio", "recall", "cells_covered",
                    "cells_with_data")
_OPTIONAL_NUMBERS = ("condition_corr", "condition_slope", "critic_gap_generated", "critic_gap_condition",
                     "critic_gap_noise3")


def check_results(results, path) -> dict:
    """`results` (the parsed ablation.json at `path`) when it has the shape :func:`run` writes: a
    table of rows by variant name, each with its config, its changes and the numbers the table
    shows. UserError (one line, naming the first problem) otherwise."""
    import numbers

    def bad(why):
        raise UserError(f"{path} is damaged ({why}); restore it, or remove it and rerun to measure the "
                        "variants again (finished runs are not retrained)")

    def is_number(v):
        return isinstance(v, numbers.Real) and not isinstance(v, bool)

    if not isinstance(results, dict):
        bad(f"not a table of variants ({type(results).__name__})")
    for name, row in results.items():
        if not isinstance(row, dict):
            bad(f"'{name}' is not a row ({type(row).__name__})")
        if row.get("config") != name:
            bad(f"'{name}' has config {row.get('config')!r}")
        if not isinstance(row.get("changes"), dict):
            bad(f"'{name}' has no table of changes")
        for key in _NUMBERS:
            if not is_number(row.get(key)):
                bad(f"'{name}': {key} is {row.get(key)!r}, not a number")
        for key in _NUMBERS_OR_NULL:
            if key not in row or not (row[key] is None or is_number(row[key])):
                bad(f"'{name}': {key} is {row.get(key)!r}, not a number or null")
        for key in _OPTIONAL_NUMBERS:
            if not (row.get(key) is None or is_number(row[key])):
                bad(f"'{name}': {key} is {row[key]!r}, not a number or null")
    try:
        table(results)
    except (KeyError, TypeError, ValueError, AttributeError) as e:  # pragma: no cover - the checks above
        bad(f"{type(e).__name__}: {e}")
    return results


def load_results(out_dir) -> dict:
    """The results so far (OUT_DIR/ablation.json, checked: :func:`check_results`), {} where none."""
    import os

    path = Path(out_dir) / RESULTS
    if not os.path.lexists(path):
        return {}
    return check_results(fileio.load_json(path, "ablation results"), path)


def check_outputs(variants, out_dir, inputs):
    """Every folder and file the ablation writes in OUT_DIR, checked against its `inputs` before any
    work (as ``train --out`` is): OUT_DIR itself with ablation.json and ABLATION.md, and each
    variant's run folder OUT_DIR/NAME with every file a run writes (:data:`training.runs.RUN_FILES`)
    and its TensorBoard folder. A dataset inside a run folder under a run file's name is refused,
    not replaced."""
    from .runs import RUN_FILES

    fileio.check_parent_folder(out_dir, "--out-dir")
    out_dir = fileio.check_output_dir(out_dir, inputs=inputs, what="--out-dir", names=(RESULTS, TABLE))
    if not out_dir.is_dir():
        return
    for name in variants:
        run_dir = out_dir / name
        fileio.check_output_dir(run_dir, inputs=inputs, what="--out-dir", names=RUN_FILES)
        if run_dir.is_dir() and ((run_dir / "tb").exists() or (run_dir / "tb").is_symlink()):
            fileio.check_output_dir(run_dir / "tb", inputs=inputs, what="--out-dir")


def measure(run_dir: Path, heldout, n_eval=1000, n_coverage=4000, seed=0) -> dict:
    """The ablation's numbers for one finished run (evaluation.json is written into the run)."""
    from .coverage import coverage, label
    from .evaluation import evaluate
    from .generators import load_generator

    ev = evaluate(run_dir / GENERATOR_FILE, n=n_eval, seed=seed, out_dir=run_dir)
    gen = load_generator(run_dir / GENERATOR_FILE)
    follow = conditioning(gen, n_eval, seed)
    data = fileio.load_json(run_dir / "config.json")["data"]
    probe = critic_probe(run_dir, data, seed=seed) if Path(data).is_file() else {}
    cov = coverage([gen], heldout, n=n_coverage, seed=seed)
    summ = cov["generators"][label(gen)]
    return {"mean_error_pct": ev["mean_error_pct"], "valid_pct": 100 * ev["valid_fraction"],
            "valid_error_pct": ev["mean_error_pct_valid"], "drop_pct": 100 * ev["drop_fraction"],
            "landing_std_cm_fixed_target": ev["diversity"]["landing_std_cm"],
            "min_ratio": summ["summary"]["min_ratio"], "median_ratio": summ["summary"]["median_ratio"],
            "cells_covered": summ["summary"]["cells_covered"], "cells_with_data": summ["summary"]["cells_with_data"],
            "recall": summ["prdc_mean"]["recall"], "precision": summ["prdc_mean"]["precision"], **follow, **probe}


def critic_probe(run_dir: Path, data, n=4000, seed=0) -> dict:
    """What the trained critic D (from the run's state.pt) tells apart, as gaps of its mean score
    E[D(real)] - E[D(other)] on n training throws: ``critic_gap_generated`` (the generator's throws for
    the same conditions; what the adversarial loss pushes on), ``critic_gap_condition`` (the same real
    throws paired with shuffled conditions: a critic that ties the motion to its landing scores these
    far below the real pairs), and ``critic_gap_noise3`` (real throws moved by 3 % of each dimension's
    range, which lands them about 9 % off their target)."""
    import numpy as np
    import torch

    from throwing import fileio as fio

    from .dataset import load_dataset

    st = fileio.load_torch(run_dir / STATE_FILE, "training state")
    obj = fileio.load_torch(run_dir / GENERATOR_FILE, "checkpoint")
    lo, hi = np.asarray(obj.get("norm_lo", obj["lo"])), np.asarray(obj.get("norm_hi", obj["hi"]))
    G, D = cgan.build_networks(obj["architecture"], lo, hi, obj["target_range"])
    G.load_state_dict(st["G"])
    D.load_state_dict(st["D"])
    G.eval(), D.eval()
    th, w, land, _ = load_dataset(data)
    x = fio.flatten(th, w)
    rng = np.random.default_rng(seed)
    idx = rng.choice(len(x), min(n, len(x)), replace=False)
    u = torch.as_tensor(2 * (x[idx] - lo) / (hi - lo) - 1, dtype=torch.float32)
    t = torch.as_tensor(land[idx], dtype=torch.float32)
    with torch.no_grad():
        c = G.condition(t)
    z = torch.as_tensor(rng.uniform(-1, 1, (len(idx), G.latent_dim)), dtype=torch.float32)
    shuffled = torch.as_tensor(rng.permutation(len(idx)))
    noise = torch.as_tensor(rng.normal(0, 0.03 * 2, u.shape), dtype=torch.float32)  # u spans 2 per range
    return cgan.critic_probe(G, D, u, c, t, z, shuffled, noise)


def conditioning(gen, n=1000, seed=0) -> dict:
    """How much the landing follows the condition: over the released throws of n generated motions
    (targets U[target range], the evaluation's inputs), the correlation of landing and target and
    the slope of landing on target (both 1 for a generator that lands on its condition; 0 for one
    that ignores it)."""
    import numpy as np

    from throwing import analytic

    from .generators import sample_inputs

    z, t = sample_inputs(n, gen.latent_dim, target_range=gen.target_range, seed=seed)
    res = analytic.simulate(*gen.generate(z, t))
    ok = np.asarray(res["released"]) & np.isfinite(res["landing_x"])
    x, t = np.asarray(res["landing_x"])[ok], t[ok]
    if len(x) < 3 or np.std(x) == 0:
        return {"condition_corr": None, "condition_slope": None}
    return {"condition_corr": float(np.corrcoef(t, x)[0, 1]), "condition_slope": float(np.polyfit(t, x, 1)[0])}


def run(variants, data, heldout, out_dir, wide_data=None, seed=0, max_steps=None, n_eval=1000,
        n_coverage=4000, progress=True, device="cpu") -> dict:
    from .runs import run_words

    out_dir = Path(out_dir)
    check_outputs(variants, out_dir, [data, heldout, wide_data])
    results = load_results(out_dir)  # a damaged one: refused before any training
    out_dir.mkdir(exist_ok=True)
    results_path = out_dir / RESULTS
    for name in variants:
        run_dir = out_dir / name
        config = dataclasses.replace(cgan.CONFIGS[name], seed=seed)
        source = wide_data if name in WIDE else data
        t0 = time.perf_counter()
        if not _finished(run_dir):
            # this command resumes its runs itself: an interrupted one says to rerun it, not `train --resume`
            with run_words("out_dir", None, f"the same 'throwing ablation' command (with --out-dir {out_dir} it "
                                            f"resumes {run_dir})"):
                summary = cgan.train(source, run_dir, config, resume=(run_dir / STATE_FILE).exists(),
                                     device=device, progress=progress, max_steps=max_steps, evaluate_after=False)
            if not summary["done"]:
                print(f"{name}: {summary['steps']}/{summary['total_steps']} steps (resumable), not measured")
                continue
        row = {"config": name, "changes": cgan.ABLATION[name], "data": str(source),
               "steps": config.total_steps(_data_size(run_dir)), **measure(run_dir, heldout, n_eval, n_coverage, seed),
               "train_seconds": _train_seconds(run_dir),
               "measure_seconds": round(time.perf_counter() - t0, 1)}
        results[name] = row
        fileio.save_json(results_path, results)
        fileio.atomic_write(out_dir / TABLE, lambda tmp: Path(tmp).write_text(table(results)))
        print(f"{name}: error {row['mean_error_pct']:.1f} %, valid {row['valid_pct']:.1f} %, "
              f"min ratio {_fmt(row['min_ratio'])}, recall {_fmt(row['recall'])}", flush=True)
    return results


def _data_size(run_dir: Path) -> int:
    return int(fileio.load_json(run_dir / "config.json")["dataset"]["size"])


def _train_seconds(run_dir: Path) -> float:
    from .runs import read_losses_csv

    fields, rows = read_losses_csv(run_dir / "losses.csv")
    if "seconds" not in fields:
        raise UserError(f"losses file {run_dir / 'losses.csv'} has no 'seconds' column")
    return float(rows[-1][fields.index("seconds")]) if rows else 0.0


def _fmt(v, digits=3):
    return "-" if v is None else f"{v:.{digits}g}"


def table(results: dict) -> str:
    """The ranked Markdown table (by mean error, lowest first)."""
    head = ("| rank | config | change from quick-paper | mean error | valid | error of valid | drop | "
            "landing follows target (corr / slope) | critic gap: generated / shuffled condition / 3 % noise | "
            "landing std, one target | min ratio | cells >= 0.5 | recall | train s |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n")
    rows = sorted(results.values(), key=lambda r: r["mean_error_pct"])
    lines = []
    for i, r in enumerate(rows, 1):
        change = ", ".join(f"{k}={v}" for k, v in r["changes"].items()) or "none"
        if r["config"] in WIDE:
            change = "data: weights from [-2, 2)"
        lines.append(f"| {i} | {r['config']} | {change} | {r['mean_error_pct']:.1f} % | {r['valid_pct']:.1f} % | "
                     f"{_fmt(r['valid_error_pct'])} % | {r['drop_pct']:.1f} % | "
                     f"{_fmt(r.get('condition_corr'), 2)} / {_fmt(r.get('condition_slope'), 2)} | "
                     f"{_fmt(r.get('critic_gap_generated'), 2)} / {_fmt(r.get('critic_gap_condition'), 2)} / "
                     f"{_fmt(r.get('critic_gap_noise3'), 2)} | "
                     f"{_fmt(r['landing_std_cm_fixed_target'])} cm | {_fmt(r['min_ratio'])} | "
                     f"{r['cells_covered']}/{r['cells_with_data']} | {_fmt(r['recall'])} | {r['train_seconds']:.0f} |")
    return head + "\n".join(lines) + "\n"


def sensitivity(data, levels=(0.001, 0.003, 0.01, 0.03, 0.1), n=2000, seed=0) -> list[dict]:
    """How precise a generator must be: stored throws of `data` moved by Gaussian noise of each level
    (a fraction of each dimension's range in the data), simulated on the analytic backend; the
    median landing shift, the mean landing error relative to the throw's own landing (never
    released = landing at 0) and the share still valid. ``throwing sensitivity DATA``."""
    import numpy as np

    from throwing import analytic
    from throwing import fileio as fio

    from .dataset import load_dataset

    th, w, land, _ = load_dataset(data)
    x = fio.flatten(th, w)
    lo, hi = x.min(0), x.max(0)
    rng = np.random.default_rng(seed)
    idx = rng.choice(len(x), min(n, len(x)), replace=False)
    rows = []
    for s in levels:
        t2, w2 = fio.unflatten(x[idx] + rng.normal(0, s, (len(idx), x.shape[1])) * (hi - lo))
        r = analytic.simulate(np.ascontiguousarray(t2), np.ascontiguousarray(w2))
        xl = np.where(r["released"] & np.isfinite(r["landing_x"]), r["landing_x"], 0.0)
        err = np.abs(xl - land[idx])
        rows.append({"noise_fraction_of_range": s, "median_shift_cm": float(np.median(err) * 100),
                     "mean_error_pct": float(np.mean(err / land[idx]) * 100), "valid_pct": float(np.mean(r["valid"]) * 100)})
    return rows

