"""The paper's real-robot experiments (Tables III and IV) on the `servo` robot, and a
correction table beyond the paper -> reports/ROBOT.md.

``throwing robot-experiments --measure out/robot/robot.json --out-dir out/robot --report reports/ROBOT.md``
(``make robot-experiments`` runs ``throwing robot`` for the measurement first).

- Table III: three motions of the default generator for each of 100 and 120 cm
  (z ~ U[-1, 1]^d from ``sample_inputs(seed=GEN_SEEDS[target])``; the first three that are
  valid on the analytic rule), each on the analytic rule, the `ideal` robot and the `servo`
  robot over :data:`TRIALS` trials with trial variation (mean +- std).
- Table IV: two l1 latent searches at 100 cm (seeds from :data:`SEARCH_SEEDS`, the first
  two that solve), the same columns.
- Correction: an experimenter's re-aim on the `servo` robot: after each single trial the aim
  moves by (target - observed), and the original motion is refined (Gauss-Newton through
  the analytic simulator, :func:`training.generators.refine`) to land at the aim on the
  analytic rule; trials are counted until one lands within :data:`TOLERANCE`.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from throwing import fileio
from throwing.errors import UserError
from throwing.contract import FieldError
from throwing.spec import DEFAULT_SPEC

from throwing import situation as situations

from . import engine

#: The paper's Tables III and IV: (No., target, simulation, actual robot mean, std) [m].
PAPER_III = [(1, 1.0, 1.073, 1.087, 0.005), (2, 1.0, 0.988, 1.018, 0.006), (3, 1.0, 1.006, 1.073, 0.007),
             (4, 1.2, 1.176, 1.151, 0.005), (5, 1.2, 1.128, 1.155, 0.006), (6, 1.2, 1.175, 1.174, 0.017)]
PAPER_IV = [(7, 1.0, 0.991, 1.138, 0.009), (8, 1.0, 0.990, 1.045, 0.013)]
TARGETS_III = (1.0, 1.2)
#: Seed of the latent samples of each Table III target (fixed: the rows are reproducible).
GEN_SEEDS = {1.0: 100, 1.2: 120}
#: Latent samples drawn per target; the first three valid ones are the rows.
N_CANDIDATES = 32
#: CMA-ES seeds tried in order for Table IV; the first two that solve are the rows.
SEARCH_SEEDS = tuple(range(10))
#: Trials per row (the paper's "mean +- std").
TRIALS = 10
#: Seed of the trial variation of each table (all its rows in one batch, as
#: ``throwing simulate TABLE.npz --backend mujoco --robot servo --trials 10 --seed 1000``).
TRIAL_SEED = 1000
#: Correction: landing tolerance [m], most trials, refinement steps per re-aim.
TOLERANCE = 0.02
MAX_TRIALS = 10
REFINE_STEPS = 3


def generated_rows(gen, spec=DEFAULT_SPEC):
    """Table III motions: list of (row no., target, theta_init (3,), weights (3, J), note)."""
    from throwing import analytic
    from training.generators import sample_inputs

    rows = []
    for target in TARGETS_III:
        z, t = sample_inputs(N_CANDIDATES, gen.latent_dim, target=target, seed=GEN_SEEDS[target])
        th, w = gen.generate(z, t)
        ok = np.flatnonzero(analytic.simulate(th, w, spec)["valid"])[:3]
        if len(ok) < 3:
            raise UserError(f"fewer than 3 of {N_CANDIDATES} generated motions for {target} m are valid")
        for i in ok:
            rows.append((len(rows) + 1, target, th[i], w[i], f"sample {i} of seed {GEN_SEEDS[target]}"))
    return rows


def searched_rows(gen, progress=print, spec=DEFAULT_SPEC):
    """Table IV motions: the first two solved l1 latent searches at 1.0 m."""
    sit = situations.load("l1")
    rows = []
    for seed in SEARCH_SEEDS:
        res, _ = engine.search(sit, 1.0, space="latent", seed=seed, generator=gen, spec=spec)
        progress(f"  l1 search seed {seed}: {'solved' if res.solved else 'not solved'} "
                 f"in {res.updates} updates, landing {res.landing_x:.3f} m")
        if res.solved:
            rows.append((7 + len(rows), 1.0, res.theta_init[0], res.weights[0], f"l1 search seed {seed}"))
        if len(rows) == 2:
            return rows, sit
    raise UserError(f"fewer than two of the l1 searches (seeds {SEARCH_SEEDS}) solved")


def _f(x):
    return float(x) if x is not None and np.isfinite(x) else None


def measure_rows(rows, progress=print, spec=DEFAULT_SPEC):
    """Every row on analytic, ideal, servo (nominal) and servo over TRIALS trials."""
    from throwing import analytic, mujoco_backend
    from throwing.robot import trials

    th = np.stack([r[2] for r in rows])
    w = np.stack([r[3] for r in rows])
    a = analytic.simulate(th, w, spec)
    ri = mujoco_backend.simulate(th, w, spec)
    rs = mujoco_backend.simulate(th, w, spec, robot="servo")
    tr = trials(th, w, TRIALS, seed=TRIAL_SEED, spec=spec)
    limit = spec.array("servo_torque_limit")
    out = []
    for i, (no, target, _, _, note) in enumerate(rows):
        out.append({
            "no": no, "target": target, "note": note,
            "analytic": _f(a["landing_x"][i]), "ideal": _f(ri["landing_x"][i]),
            "servo_nominal": _f(rs["landing_x"][i]),
            "servo_mean": _f(tr["landing_mean"][i]), "servo_std": _f(tr["landing_std"][i]),
            "servo_trials": [_f(x) for x in tr["landing"][i]],
            "released_trials": int(tr["released"][i].sum()),
            "saturated_trials": int(tr["saturated"][i].sum()),
            "track_rms_mrad": (1000 * rs["track_rms"][i]).tolist(),
            "torque_peak_of_limit": (rs["torque_demand_peak"][i] / limit).tolist(),
            "theta_init": th[i].tolist(), "weights": w[i].tolist(),
        })
        r = out[-1]
        progress(f"  row {no}: target {target:.2f} analytic {r['analytic']} ideal {r['ideal']} "
                 f"servo {r['servo_mean']} +- {r['servo_std']}")
    return out


def correct(row, situation=None, progress=print, spec=DEFAULT_SPEC):
    """Re-aim on the servo robot until a single trial lands within TOLERANCE of the target.

    Trial k (seed TRIAL_SEED * 10 + 100 no + k) runs the current motion once; if it misses,
    aim += target - observed and the motion becomes the original refined to land at the aim
    on the analytic rule. Returns a dict: trials (count, None when MAX_TRIALS did not do),
    observed (list [m]), aims, and the corrected motion's TRIALS-trial mean / std.
    """
    from throwing import analytic
    from throwing.robot import trials
    from training.generators import refine

    target = row["target"]
    th0 = np.asarray(row["theta_init"])[None]
    w0 = np.asarray(row["weights"])[None]
    x0 = fileio.flatten(th0, w0)
    th, w = th0, w0
    aim, observed, aims, hit = target, [], [], None
    for k in range(1, MAX_TRIALS + 1):
        o = trials(th, w, 1, seed=TRIAL_SEED * 10 + 100 * row["no"] + k, spec=spec)["landing"][0, 0]
        observed.append(_f(o))
        aims.append(aim)
        if not np.isfinite(o):
            break
        if abs(o - target) <= TOLERANCE:
            hit = k
            break
        aim = aim + (target - o)
        th, w = fileio.unflatten(refine(x0, np.array([aim]), REFINE_STEPS, spec), spec)
    check = trials(th, w, TRIALS, seed=TRIAL_SEED * 20 + row["no"], spec=spec)
    a = analytic.simulate(th, w, spec)
    out = {"no": row["no"], "target": target, "trials": hit, "observed": observed, "aims": aims,
           "final_aim": aim, "final_analytic": _f(a["landing_x"][0]), "final_valid": bool(a["valid"][0]),
           "final_mean": _f(check["landing_mean"][0]), "final_std": _f(check["landing_std"][0]),
           "final_within": int((np.abs(check["landing"][0] - target) <= TOLERANCE).sum()),
           "motion_change": float(np.abs(fileio.flatten(th, w) - x0).max())}
    if situation is not None:
        f, *_ = engine.Evaluator(situation, target, "analytic", spec)(th, w)
        out["objective_after"] = float(f[0])
    progress(f"  row {row['no']}: within {TOLERANCE * 100:.0f} cm after {hit} trial(s); observed "
             + ", ".join("-" if x is None else f"{x:.3f}" for x in observed))
    return out


def render_sheet(row, path, situation=None, spec=DEFAULT_SPEC, title=""):
    """The servo robot's throw (strobe, orange path) with the analytic ball path in blue."""
    from throwing.render import Scene, label, write_png, throw_of

    th, w = np.asarray(row["theta_init"]), np.asarray(row["weights"])
    servo = throw_of(th, w, "mujoco", spec, robot="servo")
    ana = throw_of(th, w, "analytic", spec)
    with Scene(spec, situation) as sc:
        img = sc.sheet(servo, row["target"], overlay=ana)
    lines = [title, f"servo robot (orange): landing {servo['landing_x']:.3f} m",
             f"analytic rule (blue): landing {ana['landing_x']:.3f} m   target {row['target']:.2f} m (red)"]
    write_png(Path(path), label(img, [x for x in lines if x]))


# ---------------------------------------------------------------------------- report
def _cm(x, digits=1):
    return "-" if x is None else f"{100 * x:.{digits}f}"


def _pm(m, s):
    return "no throw" if m is None else f"{100 * m:.1f} ± {100 * s:.1f}"


def table(rows, paper):
    lines = ["| No. | target [cm] | analytic [cm] | ideal MuJoCo [cm] | servo MuJoCo, 10 trials [cm] | "
             "servo - analytic [cm] | tracking RMS, worst joint [mrad] | peak torque / limit | "
             "paper: simulation [cm] | paper: actual robot [cm] | paper: robot - simulation [cm] |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r, p in zip(rows, paper):
        d = None if r["servo_mean"] is None or r["analytic"] is None else r["servo_mean"] - r["analytic"]
        lines.append(
            f"| {r['no']} | {_cm(r['target'])} | {_cm(r['analytic'])} | {_cm(r['ideal'])} | "
            f"{_pm(r['servo_mean'], r['servo_std'])} | {'-' if d is None else f'{100 * d:+.1f}'} | "
            f"{max(r['track_rms_mrad']):.2f} | {max(r['torque_peak_of_limit']):.2f} | {_cm(p[2])} | "
            f"{_pm(p[3], p[4])} | {100 * (p[3] - p[2]):+.1f} |")
    return "\n".join(lines)


def correction_table(corr):
    lines = ["| No. | target [cm] | trials to land within 2 cm | landings of those trials [cm] | "
             "final aim on the analytic rule [cm] | corrected motion, 10 trials [cm] | of 10 within 2 cm | "
             "largest change of the 33 numbers [rad] | l1 objective after |",
             "|---|---|---|---|---|---|---|---|---|"]
    for c in corr:
        obs = ", ".join("-" if x is None else f"{100 * x:.1f}" for x in c["observed"])
        obj = "-" if "objective_after" not in c else f"{c['objective_after']:.3g}"
        n_tr = c["trials"] if c["trials"] else f"> {MAX_TRIALS}"
        lines.append(
            f"| {c['no']} | {_cm(c['target'])} | {n_tr} | {obs} | "
            f"{_cm(c['final_aim'])} | {_pm(c['final_mean'], c['final_std'])} | {c['final_within']} | "
            f"{c['motion_change']:.3f} | {obj} |")
    return "\n".join(lines)


def summary_numbers(rows3, rows4):
    """Differences servo mean - analytic [m] per table, and the paper's."""
    def diffs(rows):
        return [abs(r["servo_mean"] - r["analytic"]) for r in rows
                if r["servo_mean"] is not None and r["analytic"] is not None]

    def diffs_ideal(rows):
        return [abs(r["servo_mean"] - r["ideal"]) for r in rows
                if r["servo_mean"] is not None and r["ideal"] is not None]

    return {"servo_minus_analytic_III": diffs(rows3), "servo_minus_analytic_IV": diffs(rows4),
            "servo_minus_ideal": diffs_ideal(rows3 + rows4),
            "paper_III": [abs(p[3] - p[2]) for p in PAPER_III], "paper_IV": [abs(p[3] - p[2]) for p in PAPER_IV],
            "std_III": [r["servo_std"] for r in rows3 if r["servo_std"] is not None],
            "std_IV": [r["servo_std"] for r in rows4 if r["servo_std"] is not None]}


def write_report(path, res, measure, fig_dir_rel):
    s = res["summary"]
    rng = lambda v: f"{100 * min(v):.1f}-{100 * max(v):.1f} cm" if v else "-"  # noqa: E731
    c = res["correction"]
    n_hit = [x["trials"] for x in c if x["trials"]]
    lines = [
        "# The paper's real-robot experiments on the servo robot",
        "",
        "Generated by `make robot-experiments` (`throwing robot` and `throwing robot-experiments`); every number "
        "below is printed by those commands into `out/robot/`. The `servo` robot is a physical MuJoCo arm "
        "under computed-torque control with torque limits, re-run over trials with randomised ball, "
        "friction, start offset and sensor noise (docs/robot.md).",
        "",
        "## Summary",
        "",
        f"- **This reproduction**: the servo robot lands {rng(s['servo_minus_analytic_III'])} from the analytic "
        f"simulation for the generated throws (Table III) and {rng(s['servo_minus_analytic_IV'])} for the "
        f"l1-searched ones (Table IV); trial-to-trial std {rng(s['std_III'] + s['std_IV'])}. "
        f"Re-aiming lands a trial within 2 cm after {min(n_hit) if n_hit else '-'}-{max(n_hit) if n_hit else '-'} "
        f"trials in {len(n_hit)} of {len(c)} rows.",
        f"- **Paper (ToroboArm)**: actual robot {rng(s['paper_III'])} from the simulation for generated throws, "
        f"{rng(s['paper_IV'])} for searched ones; std 0.5-1.7 cm.",
        f"- **Where our gap comes from**: the servo robot's trial mean is {rng(s['servo_minus_ideal'])} from the "
        "`ideal` robot's landing, so most of the servo - analytic gap is the contact model (ideal MuJoCo vs the "
        "analytic rule), not control deviation. A well-modelled computed-torque arm within its torque limits "
        "does not reproduce the paper's larger gaps, in particular not the 5-15 cm of its searched throws; "
        "they would need errors this stand-in does not model (for example a mis-modelled end-effector, joint "
        "elasticity or a slower servo).",
        "",
    ]
    if measure is not None:
        from throwing.robot import summary_lines

        lines += ["## The servo robot on dataset throws", "", "`throwing robot --data out/data.npz --n 2000 --seed 0`:",
                  "", "```", *summary_lines(measure), "```", "",
                  f"![servo robot on dataset throws]({fig_dir_rel}/robot.png)", ""]
    lines += [
        "## Table III: generated throws",
        "",
        f"Default generator ({res['generator']}), targets 100 and 120 cm, latent samples of seeds "
        f"{GEN_SEEDS[1.0]} and {GEN_SEEDS[1.2]} (the first three valid on the analytic rule). The paper's rows "
        "are its own motions, not these; they stand beside ours for the size of the gaps.",
        "",
        table(res["table_III"], PAPER_III),
        "",
        f"![row {res['table_III'][1]['no']} on the servo robot]({fig_dir_rel}/table3_row2.png)",
        "",
        "## Table IV: l1-searched throws",
        "",
        "Latent CMA-ES search for l1 at 100 cm (the first two seeds that solve).",
        "",
        table(res["table_IV"], PAPER_IV),
        "",
        f"![row {res['table_IV'][0]['no']} on the servo robot]({fig_dir_rel}/table4_row7.png)",
        "",
        "The motions of both tables are in "
        f"[{fig_dir_rel}/table3_motions.npz]({fig_dir_rel}/table3_motions.npz) and "
        f"[{fig_dir_rel}/table4_motions.npz]({fig_dir_rel}/table4_motions.npz); "
        f"`throwing simulate {Path(path).parent / fig_dir_rel}/table3_motions.npz --backend mujoco --robot servo --trials {TRIALS} "
        f"--seed {TRIAL_SEED} --out R.npz` re-simulates a table's servo column (drop `--trials`/`--seed` and "
        "`--robot` for the ideal one, use `--backend analytic` for the analytic one).",
        "",
        "## Beyond the paper: closing the gap on the robot",
        "",
        f"After each single servo trial the aim moves by the target minus the observed landing, and the row's "
        f"original motion is refined ({REFINE_STEPS} Gauss-Newton steps through the analytic simulator) to land "
        f"at the aim; trials are counted until one lands within {TOLERANCE * 100:.0f} cm (at most {MAX_TRIALS}). "
        f"The corrected motion is then re-run over {TRIALS} fresh trials.",
        "",
        correction_table(c),
        "",
        f"Runtime of `throwing robot-experiments`: {res['seconds']:.0f} s.",
        "",
    ]
    fileio.atomic_write(path, lambda tmp: Path(tmp).write_text("\n".join(lines)), suffix=".md")


#: The files robot-experiments writes into OUT_DIR, and those a report copies beside itself.
OUT_FILES = ("table3_motions.npz", "table4_motions.npz", "table3_row2.png", "table4_row7.png", "robot_experiments.json")
REPORT_FILES = ("table3_row2.png", "table4_row7.png", "robot.png", "table3_motions.npz", "table4_motions.npz")


def read_measure(path) -> dict:
    """The robot.json of ``throwing robot`` at `path`, checked to hold what the report quotes; FieldError
    naming ``measure`` otherwise (a FIFO, a folder, not JSON, another JSON)."""
    from throwing.contract import as_field
    from throwing.robot import summary_lines

    measure = as_field("measure", fileio.load_json, path)
    try:
        summary_lines(measure)
        if isinstance(measure["n"], bool) or not isinstance(measure["n"], int) or measure["n"] < 1:
            raise ValueError(f"n = {str(measure['n'])[:20]} is not a count of throws")
    except (KeyError, TypeError, ValueError, IndexError, AttributeError) as e:
        raise FieldError("measure", f"{path} is not the robot.json of 'throwing robot' "
                                    f"({type(e).__name__}: {str(e)[:60]})") from None
    return measure


def check_outputs(out_dir, report, measure_path) -> Path:
    """Before any work: OUT_DIR, the report and its figures folder may be written, none of them onto
    an input (the measurement); returns OUT_DIR."""
    inputs = [measure_path]
    out = fileio.check_output_dir(out_dir, inputs=inputs, what="--out-dir", names=OUT_FILES)
    if report is not None:  # neither an input nor one of OUT_DIR's own files
        own = [Path(out) / name for name in OUT_FILES]
        if any(fileio.same_file(report, p) for p in own):
            raise FieldError("report", f"{report} is one of the files `out_dir` gets; choose another path")
        report = fileio.check_output(report, inputs=inputs, what="--report")
        fig_dir = Path(report).parent / "figures_robot"
        fileio.check_output_dir(fig_dir, inputs=[*inputs, report], what="the report's figures folder",
                                names=REPORT_FILES)
    return out


def _write_outputs(out, res, rows3, rows4, sit, t0):
    for name, rows in (("table3_motions.npz", rows3), ("table4_motions.npz", rows4)):
        fileio.save_npz(out / name, meta={"trial_seed": TRIAL_SEED, "trials": TRIALS},
                        theta_init=np.array([r["theta_init"] for r in rows]),
                        weights=np.array([r["weights"] for r in rows]),
                        target=np.array([r["target"] for r in rows]), no=np.array([r["no"] for r in rows]))
    render_sheet(rows3[1], out / "table3_row2.png", title=f"Table III row {rows3[1]['no']}")
    render_sheet(rows4[0], out / "table4_row7.png", situation=sit, title=f"Table IV row {rows4[0]['no']} (l1)")
    res["seconds"] = time.perf_counter() - t0
    fileio.save_json(out / "robot_experiments.json", res)


def _write_report_files(report: Path, out, res, measure, measure_path):
    """The report and, beside it in figures_robot/, copies of OUT_DIR's figures and motions (and the
    measurement's robot.png), inside the caller's :func:`throwing.fileio.outputs_in` block."""
    import shutil

    fig_dir = report.parent / "figures_robot"
    with fileio.outputs_in(fig_dir):
        for name in REPORT_FILES:
            src = (out / name) if name != "robot.png" or measure_path is None else Path(measure_path).parent / name
            src = fileio.written(src)  # OUT_DIR's files are staged until the block ends
            if src.is_file() and not fileio.same_file(src, fig_dir / name):  # a measurement kept in the folder stays
                fileio.atomic_write(fig_dir / name, lambda tmp, _src=src: shutil.copyfile(_src, tmp))
    write_report(report, res, measure, fig_dir.name)


def run(out_dir="out/robot", report=None, measure_path=None, checkpoint=None, progress=print):
    from training.generators import load_generator

    t0 = time.perf_counter()
    measure = None if measure_path is None else read_measure(measure_path)
    out = check_outputs(out_dir, report, measure_path)
    gen = load_generator(checkpoint)
    progress("Table III: generated motions")
    rows3 = measure_rows(generated_rows(gen), progress)
    progress("Table IV: l1 searches")
    srows, sit = searched_rows(gen, progress)
    rows4 = measure_rows(srows, progress)
    progress("Correction")
    corr = [correct(r, None, progress) for r in rows3] + [correct(r, sit, progress) for r in rows4]
    res = {"generator": str(getattr(gen, "name", gen.checkpoint)), "table_III": rows3, "table_IV": rows4,
           "correction": corr, "summary": summary_numbers(rows3, rows4),
           "paper_III": PAPER_III, "paper_IV": PAPER_IV, "trials": TRIALS}
    with fileio.outputs_in(out):  # OUT_DIR's files and the report's, all of them or none
        _write_outputs(out, res, rows3, rows4, sit, t0)
        if report is not None:
            _write_report_files(Path(report), out, res, measure, measure_path)
            progress(f"-> {report}")
    progress(f"-> {out}/robot_experiments.json, table3_row2.png, table4_row7.png ({res['seconds']:.0f} s)")
    return res
