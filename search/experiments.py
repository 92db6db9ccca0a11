"""The paper's search experiments, reproduced (`make search`, `python -m search.experiments`).

1. l1 and l2 with target 1.0 m, latent space, many seeds: found motions, objective, landing,
   snapshot sheets with the constraint lines, convergence curves (seed 0 drawn).
2. The comparison on `compare` (target 1.0 m): latent vs action space, the same evaluation
   budget, >= 20 seeds each, analytic backend, every found motion re-simulated on MuJoCo;
   plus the action space with a 10x budget and IPOP restarts, and (when MuJoCo is there) a
   few latent searches run on the MuJoCo backend itself. One table (markdown + JSON) beside
   the paper's figures.
3. Custom situations (not among the built-ins) where a valid throw exists.

Writes OUT/search/: summary.json, comparison.md, comparison.json, l1.npz, l2.npz,
l1_snapshots.png, l2_snapshots.png (stick figures), *_render.png (the MJCF scene through
throwing.render, analytic and MuJoCo side by side), *_convergence.png, custom/*.toml.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

from throwing import fileio
from throwing.errors import UserError

from . import engine, plots, situations
from .cli import save_motion, summary_of

PAPER_ROWS = [
    {"row": "paper: action space (5 runs)", "runs": 5, "solved": 0, "success_rate": 0.0,
     "median_updates": 64, "median_seconds": 796.0, "median_objective": 0.2835,
     "median_landing": 0.80, "median_error_rel": 0.20},
    {"row": "paper: latent space (5 runs)", "runs": 5, "solved": 5, "success_rate": 1.0,
     "median_updates": 9, "median_seconds": 295.0, "median_objective": 0.0,
     "median_landing": 0.94, "median_error_rel": 0.06},
]

#: Situations not among the built-ins, each with a target inside the trained range.
CUSTOM = [
    ({"name": "wall_0.05", "description": "wall 5 cm behind the shoulder, floor 0.3 m",
      "velocity_max": [1.5, 1.5, 1.3], "floor_min_height": 0.3, "behind_x_min": -0.05}, 1.2),
    ({"name": "front_0.45", "description": "obstacle 0.45 m in front, floor 0.25 m",
      "velocity_max": [1.5, 1.5, 1.3], "floor_min_height": 0.25, "front_x_max": 0.45}, 0.9),
    ({"name": "box", "description": "wall 0.2 m behind and obstacle 0.6 m in front, floor 0.15 m",
      "floor_min_height": 0.15, "behind_x_min": -0.2, "front_x_max": 0.6}, 1.3),
    ({"name": "slow_precise", "description": "joint speeds <= 1.2 rad/s, land within 5 cm",
      "velocity_max": [1.2, 1.2, 1.2], "floor_min_height": 0.2, "landing_tolerance": 0.05}, 1.0),
]


def _med(values):
    v = [x for x in values if x is not None and np.isfinite(x)]
    return float(np.median(v)) if v else None


def run_row(label, situation, target, space, seeds, generator=None, backend="analytic", verify=True,
            progress=None, **kw):
    """Searches over `seeds`; returns (row dict, per-run summaries, results)."""
    runs, results = [], []
    for seed in seeds:
        res, _ = engine.search(situation, target, space=space, backend=backend, seed=seed,
                               generator=generator, **kw)
        results.append(res)
        runs.append(summary_of(res, situation, target,
                               {"space": space, "backend": backend, "seed": seed,
                                "popsize": kw.get("popsize", engine.POPSIZE),
                                "max_updates": kw.get("max_updates", engine.MAX_UPDATES)},
                               ("mujoco" if backend == "analytic" else "analytic", None, None, "not verified")))
        if progress:
            r = runs[-1]
            progress(f"  {label} seed {seed:2d}: {'solved' if r['solved'] else 'FAILED'} "
                     f"obj {r['objective'] if r['objective'] is not None else float('inf'):.4g} "
                     f"updates {r['updates']} {r['seconds']:.3f} s landing {r['landing_x']}")
    if verify:  # every found motion re-simulated on the other backend, in one batched call
        th = np.concatenate([r.theta_init for r in results])
        w = np.concatenate([r.weights for r in results])
        other, x, v, err = engine.other_backend_landing(th, w, backend)
        for i, r in enumerate(runs):
            r["other_backend"] = other
            r["other_backend_error"] = err
            xi = None if x is None or not np.isfinite(x[i]) else float(x[i])
            r["landing_x_other_backend"] = r["landing_x_" + other] = xi
            r["valid_other_backend"] = None if v is None else bool(v[i])
    row = summarise(label, runs, target, situation)
    return row, runs, results


def summarise(label, runs, target, situation):
    solved = [r for r in runs if r["solved"]]
    n = len(runs)
    other = runs[0].get("other_backend") if runs else None
    ox = [r.get("landing_x_other_backend") for r in runs]
    row = {
        "row": label, "situation": situation.name, "target": target,
        "space": runs[0]["space"], "backend": runs[0]["backend"], "runs": n, "solved": len(solved),
        "success_rate": len(solved) / n if n else 0.0,
        "median_updates": _med([r["updates_to_solve"] for r in solved]),
        "median_seconds": _med([r["seconds_to_solve"] for r in solved]),
        "max_seconds": max((r["seconds_to_solve"] for r in solved), default=None),
        "median_search_seconds": _med([r["seconds"] for r in runs]),
        "median_evaluations": _med([r["evaluations"] for r in runs]),
        "median_objective": _med([r["objective"] for r in runs]),
        "median_landing": _med([r["landing_x"] for r in runs]),
        "median_error_rel": _med([r["landing_error_rel"] for r in runs]),
        "max_error_rel": max((r["landing_error_rel"] for r in runs if r["landing_error_rel"] is not None),
                             default=None),
        "median_error_rel_first_solved": _med([abs(r["landing_x_first_solved"] - target) / target
                                               for r in solved if r["landing_x_first_solved"] is not None]),
        "other_backend": other,
        "median_landing_other": _med(ox),
        "median_error_rel_other": _med([abs(x - target) / target if x is not None else None for x in ox]),
        "valid_other": sum(bool(r.get("valid_other_backend")) for r in runs),
        "other_backend_error": runs[0].get("other_backend_error") if runs else None,
    }
    if situation.landing_tolerance is not None:  # still solved when landing comes from the other backend?
        tol = situation.landing_tolerance
        row["solved_other"] = sum(bool(r["solved"] and x is not None and abs(x - target) <= tol
                                       and r.get("valid_other_backend")) for r, x in zip(runs, ox))
    return row


def _fmt(v, kind="g"):
    if v is None:
        return "-"
    if kind == "pct":
        return f"{100 * v:.1f} %"
    if kind == "m":
        return f"{v:.3f}"
    if kind == "s":
        return f"{v:.3g}"
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def table_markdown(rows) -> str:
    head = ("| row | solved | updates to success (median) | seconds to success (median) | final objective "
            "(median) | landing [m] (median) | landing error (median) | re-simulated on the other backend: "
            "landing / error / valid |")
    lines = [head, "|" + "---|" * 8]
    for r in rows:
        other = "-"
        if r.get("median_landing_other") is not None:
            other = (f"{r['other_backend']}: {_fmt(r['median_landing_other'], 'm')} / {_fmt(r['median_error_rel_other'], 'pct')} / "
                     f"{r['valid_other']}/{r['runs']}")
            if "solved_other" in r:
                other += f" (solved {r['solved_other']}/{r['runs']})"
        elif r.get("other_backend_error") and r["other_backend_error"] != "not verified":
            other = "not available"
        lines.append(f"| {r['row']}{' [' + r['backend'] + ']' if r.get('backend') else ''} | {r['solved']}/{r['runs']} | {_fmt(r['median_updates'])} | "
                     f"{_fmt(r['median_seconds'], 's')} | {_fmt(r['median_objective'])} | "
                     f"{_fmt(r['median_landing'], 'm')} | {_fmt(r['median_error_rel'], 'pct')} | {other} |")
    return "\n".join(lines)


def mujoco_render(motion_path, png, situation, both, progress):
    """The MJCF scene's snapshot sheet (throwing.render) of a MOTION file, where rendering works."""
    try:
        from throwing import render

        render.render(motion_path, png, backend="both" if both else "analytic", situation=situation)
    except Exception as e:  # noqa: BLE001 -- the stick-figure sheet is drawn regardless
        progress(f"  (no MJCF render of {motion_path}: {e.__class__.__name__}: {e})")


def dataset_existence(situation, target, data_path, tol=0.03):
    """How many dataset motions landing within tol of target satisfy the situation (kinematically)."""
    from search import objective
    from training.dataset import load_dataset

    th, w, x, _ = load_dataset(data_path)
    near = np.abs(x - target) <= tol
    terms = objective.kinematic_terms(th[near], w[near], situation)
    ok = sum(terms.values()) <= 0
    return int(ok.sum()), int(near.sum())


#: Landing-refinement steps of the extra rows (training.generators.refine; beyond the paper).
REFINE_STEPS = 3


def run_experiments(out="out/search", seeds=20, checkpoint=None, generator=None, mujoco=True, quick=False,
                    data="out/data.npz", progress=print, alt_checkpoint="diverse"):
    t_start = time.perf_counter()
    generator_is_default = generator is None and checkpoint is None
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if generator is None:
        from training.generators import load_generator

        generator = load_generator(checkpoint)
    gen_name = str(getattr(generator, "checkpoint", type(generator).__name__))
    seeds = list(range(seeds))
    mj = mujoco
    if mujoco:
        try:
            from throwing.backends import get_backend

            get_backend("mujoco")
        except Exception as e:  # noqa: BLE001
            progress(f"MuJoCo backend unavailable ({e}); skipping the MuJoCo verification")
            mj = False
    summary = {"generator": gen_name, "seeds": len(seeds), "quick": quick, "rows": {}, "runs": {}}

    # ---------------------------------------------------------------- 1. l1 and l2
    paper_rows = []
    for name in ("l1", "l2"):
        sit = situations.load(name)
        progress(f"{name}: latent search, target 1.0 m, {len(seeds)} seeds")
        row, runs, results = run_row(f"{name}: latent", sit, 1.0, "latent", seeds, generator, verify=mj,
                                     progress=progress)
        paper_rows.append(row)
        summary["rows"][name] = row
        summary["runs"][name] = runs
        lit, lruns, _ = run_row(f"{name}: latent, paper's literal rule (objective 0 only)", sit, 1.0, "latent",
                                seeds, generator, verify=mj, require_valid=False)
        paper_rows.append(lit)
        summary["rows"][name + "_literal"] = lit
        summary["runs"][name + "_literal"] = lruns
        res = results[0]
        save_motion(out / f"{name}.npz", res, sit, 1.0, runs[0], "latent")
        plots.snapshot_sheet(res.theta_init, res.weights, out / f"{name}_snapshots.png", situation=sit,
                             target=1.0, title=f"{name}: latent search, seed 0, objective {res.objective:.3g}, "
                                               f"landing {res.landing_x:.3f} m (target 1.0 m)")
        mujoco_render(out / f"{name}.npz", out / f"{name}_render.png", sit, mj, progress)
        plots.convergence([r.history for r in results[:5]], [f"seed {s}" for s in seeds[:5]],
                          out / f"{name}_convergence.png", title=f"{name}, latent space, target 1.0 m")

    # ---------------------------------------------------------------- 1b. the diverse generator
    # The accurate default generator has lost the throws l2 needs; the shipped "diverse" one
    # keeps them (docs/reproduction.md, cWGAN-GP). l2 + a 5 cm landing tolerance recovers accuracy.
    diverse = refined = None
    if alt_checkpoint is not None and generator_is_default:
        from training.generators import load_generator

        try:
            diverse = load_generator(alt_checkpoint)
            refined = load_generator(alt_checkpoint, refine_steps=REFINE_STEPS)
        except UserError as e:
            progress(f"no '{alt_checkpoint}' generator ({e}); skipping its rows")
    if diverse is not None:
        l2tol = dataclasses.replace(situations.load("l2"), name="l2_tol5", landing_tolerance=0.05)
        for key, sit, gen, what in (
                ("l1_diverse", situations.load("l1"), diverse, ""),
                ("l2_diverse", situations.load("l2"), diverse, ""),
                ("l2_tol5_diverse", l2tol, diverse, ""),
                ("l1_diverse_refined", situations.load("l1"), refined, f", {REFINE_STEPS} refinement steps"),
                ("l2_diverse_refined", situations.load("l2"), refined, f", {REFINE_STEPS} refinement steps")):
            label = f"{sit.name}: latent, {alt_checkpoint} generator{what}"
            progress(f"{label}, {len(seeds)} seeds")
            row, runs, results = run_row(label, sit, 1.0, "latent", seeds, gen, verify=mj, progress=progress)
            paper_rows.append(row)
            summary["rows"][key] = row
            summary["runs"][key] = runs
            if key.startswith("l2") and results[0].solved:
                save_motion(out / f"{key}.npz", results[0], sit, 1.0, runs[0], "latent")
                mujoco_render(out / f"{key}.npz", out / f"{key}_render.png", sit, mj, progress)

    # ---------------------------------------------------------------- 2. the comparison
    sit = situations.load("compare")
    budget = engine.MAX_UPDATES
    rows = list(PAPER_ROWS)
    progress(f"compare: latent vs action space, target 1.0 m, {len(seeds)} seeds, {budget} updates x 64")
    lat, lat_runs, lat_res = run_row("ours: latent space", sit, 1.0, "latent", seeds, generator, verify=mj,
                                     progress=progress, max_updates=budget)
    act, act_runs, act_res = run_row("ours: action space", sit, 1.0, "action", seeds, verify=mj,
                                     progress=progress, max_updates=budget)
    big = 10 * budget * engine.POPSIZE
    ipop, ipop_runs, ipop_res = run_row(f"ours: action space, {big:,} evaluations, IPOP restarts", sit, 1.0,
                                        "action", seeds, verify=mj, progress=progress, max_evaluations=big,
                                        restarts=9)
    lit, lit_runs, _ = run_row("ours: action space, literal start (x0 = 0 rad, sigma 0.4 rad, unscaled)", sit,
                               1.0, "action", seeds, verify=mj, progress=progress, max_updates=budget,
                               action_start="zero")
    rows += [lat, act, ipop, lit]
    summary["runs"]["compare_action_literal"] = lit_runs
    if mj:
        n_mj = 2 if quick else 5
        progress(f"compare: latent search on the MuJoCo backend, {n_mj} seeds")
        mjr, mj_runs, _ = run_row("ours: latent space, searched on MuJoCo", sit, 1.0, "latent", seeds[:n_mj],
                                  generator, backend="mujoco", verify=True, progress=progress, max_updates=20)
        rows.append(mjr)
        summary["runs"]["compare_latent_mujoco"] = mj_runs
    summary["rows"]["compare"] = rows
    summary["runs"]["compare_latent"] = lat_runs
    summary["runs"]["compare_action"] = act_runs
    summary["runs"]["compare_action_ipop"] = ipop_runs
    save_motion(out / "compare_latent.npz", lat_res[0], sit, 1.0, lat_runs[0], "latent")
    save_motion(out / "compare_action.npz", act_res[0], sit, 1.0, act_runs[0], "action")
    for tag, res in (("latent", lat_res[0]), ("action", act_res[0])):
        plots.snapshot_sheet(res.theta_init, res.weights, out / f"compare_{tag}_snapshots.png", situation=sit,
                             target=1.0, title=f"compare: {tag} space, seed 0, objective {res.objective:.3g}, "
                                               f"landing {res.landing_x:.3f} m (target 1.0 m)")
    for tag in ("latent", "action"):
        mujoco_render(out / f"compare_{tag}.npz", out / f"compare_{tag}_render.png", sit, mj, progress)
    plots.convergence([lat_res[0].history, act_res[0].history], ["latent", "action"],
                      out / "compare_convergence.png", title="compare, target 1.0 m, seed 0")

    # ---------------------------------------------------------------- 3. custom situations
    custom_rows = []
    (out / "custom").mkdir(exist_ok=True)
    n_custom = seeds[: (3 if quick else 10)]
    for d, target in CUSTOM:
        path = out / "custom" / f"{d['name']}.toml"
        text = "".join(f"{k} = {json.dumps(v)}\n" for k, v in d.items())
        fileio.atomic_write(path, lambda tmp, text=text: Path(tmp).write_text(text))
        s = situations.load(path)
        gens = [(generator, "")] + ([(refined, f", {alt_checkpoint} + {REFINE_STEPS} refinement steps")]
                                    if refined is not None else [])
        for gen, what in gens:
            row, _, _ = run_row(f"{s.name} (target {target} m{what})", s, target, "latent", n_custom, gen,
                                verify=mj, progress=None)
            if Path(data).exists() and not what:
                row["dataset_satisfying"], row["dataset_near_target"] = dataset_existence(s, target, data)
            custom_rows.append(row)
            progress(f"custom {s.name}{what}: solved {row['solved']}/{row['runs']}, median error "
                     f"{_fmt(row['median_error_rel'], 'pct')}")
    summary["rows"]["custom"] = custom_rows

    # ---------------------------------------------------------------- tables
    md = ["## Situations l1 and l2 (latent space, target 1.0 m, analytic backend)", "",
          table_markdown(paper_rows), "",
          "## Comparison on `compare` (target 1.0 m; same budget of "
          f"{budget} updates x 64 unless stated)", "", table_markdown(rows), "",
          "## Custom situations (latent space)", "", table_markdown(custom_rows), ""]
    if any("dataset_satisfying" in r for r in custom_rows):
        md += ["Dataset motions within 3 cm of the target that satisfy the situation's kinematic terms: "
               + ", ".join(f"{r['row']}: {r.get('dataset_satisfying')}/{r.get('dataset_near_target')}"
                           for r in custom_rows if "dataset_satisfying" in r), ""]
    md += [f"Generator: {gen_name}. Seeds 0..{len(seeds) - 1}. Total wall time "
           f"{time.perf_counter() - t_start:.0f} s."]
    text = "\n".join(md) + "\n"
    summary["seconds"] = time.perf_counter() - t_start
    fileio.atomic_write(out / "comparison.md", lambda tmp: Path(tmp).write_text(text))
    fileio.save_json(out / "comparison.json", {k: summary[k] for k in ("generator", "seeds", "rows", "seconds")})
    fileio.save_json(out / "summary.json", summary)
    progress("")
    progress(text)
    rl1, rl2 = summary["rows"]["l1"], summary["rows"]["l2"]
    if "l2_diverse" in summary["rows"]:
        summary["goals_diverse"] = {"l2 solved with the diverse generator": summary["rows"]["l2_diverse"]["solved"],
                                    "l2 + 5 cm tolerance solved": summary["rows"]["l2_tol5_diverse"]["solved"]}
        # The goals with the best shipped choice per situation: l1 and compare on the
        # default generator, l2 on the diverse one with landing refinement.
        rl2 = summary["rows"]["l2_diverse_refined"]
    times = [r["median_seconds"] for r in (rl1, rl2, lat)]
    errs = [rl1["median_error_rel"], rl2["median_error_rel"]]
    goals = {
        "latent search solves l1, l2, compare for every seed":
            (all(r["solved"] == r["runs"] for r in (rl1, rl2, lat)),
             f"l1 {rl1['solved']}/{rl1['runs']}, l2 {rl2['solved']}/{rl2['runs']} ({rl2['row']}), "
             f"compare {lat['solved']}/{lat['runs']}"),
        "median seconds to solve <= 1 s (l1, l2, compare)":
            (all(t is not None and t <= 1.0 for t in times),
             ", ".join("no solve" if t is None else f"{t:.3g} s" for t in times)),
        "median landing error <= 5 % on l1 and l2 (returned motions, analytic)":
            (all(e is not None and e <= 0.05 for e in errs),
             ", ".join("-" if e is None else f"{100 * e:.1f} %" for e in errs)),
    }
    summary["goals"] = {k: {"met": v[0], "values": v[1]} for k, v in goals.items()}
    fileio.save_json(out / "summary.json", summary)
    for k, (met, vals) in goals.items():
        progress(f"goal: {k}: {'met' if met else 'MISSED'} ({vals})")
    return summary


def action_sweep(seeds=20, progress=print):
    """The evidence behind the action-space start and scaling: `compare`, target 1.0 m, 100 updates."""
    sit = situations.load("compare")
    rows = []
    for start, sigma in (("centre", 0.1), ("centre", 0.2), ("centre", 0.4), ("zero", 0.2), ("zero", 0.4)):
        label = (f"centre of limits, range-scaled, sigma {sigma} of each range" if start == "centre"
                 else f"x0 = 0 rad, unscaled, sigma {sigma} rad")
        row, _, _ = run_row(label, sit, 1.0, "action", range(seeds), verify=False, action_start=start,
                            action_sigma0=sigma)
        rows.append(row)
    text = table_markdown(rows)
    progress(text)
    return rows, text


def main(argv=None):
    p = argparse.ArgumentParser(prog="python -m search.experiments", description=__doc__.split("\n")[0])
    p.add_argument("--out", default="out/search", help="output folder (default out/search)")
    p.add_argument("--seeds", type=int, default=20, help="seeds per row (default 20)")
    p.add_argument("--checkpoint", default=None, help="generator RUN_DIR (default: the shipped one)")
    p.add_argument("--no-mujoco", action="store_true", help="skip the MuJoCo verification")
    p.add_argument("--quick", action="store_true", help="fewer seeds / MuJoCo runs (a smoke run)")
    p.add_argument("--standin", default=None, metavar="DATA.npz",
                   help="use the dataset stand-in generator instead of a trained one (smoke runs only)")
    p.add_argument("--data", default="out/data.npz", help="dataset for the custom situations' existence check")
    p.add_argument("--action-sweep", action="store_true",
                   help="only the action-space start / sigma sweep behind the documented defaults")
    a = p.parse_args(argv)
    if a.action_sweep:
        action_sweep(a.seeds)
        return 0
    try:
        if a.seeds < 1:
            raise UserError("--seeds must be >= 1")
        gen = None
        if a.standin:
            from .standin import from_dataset

            gen = from_dataset(a.standin)
        run_experiments(a.out, seeds=a.seeds, checkpoint=a.checkpoint, generator=gen, mujoco=not a.no_mujoco,
                        quick=a.quick, data=a.data)
    except UserError as e:
        print(f"search.experiments: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
