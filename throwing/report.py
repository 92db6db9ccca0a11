"""`throwing report`: assemble reports/REPORT.md from the outputs of every stage.

The inputs are the files the stage commands write (see the `report` and `reproduce`
targets of the Makefile); each number in the report names the command that produced it.
A missing input leaves its section marked "not run" instead of failing the report.

`throwing diversity-sheet` renders several latent samples for one target side by side
(the issue's "throws of different shapes for the same target").
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

from . import fileio
from .errors import UserError, seed_arg

PAPER = {
    "dataset_size": 282_500,
    "mean_error_pct": 9.0,
    "mean_error_cm": 9.0,
    "sim_vs_robot_cm": (1.4, 8.7),
}


def _load_json(path):
    path = Path(path)
    if not path.exists():
        return None
    with open(path) as f:
        return json.load(f)


def _pct(x, digits=1):
    return "-" if x is None else f"{100 * x:.{digits}f} %"


def _cm(x, digits=2):
    return "-" if x is None else f"{100 * x:.{digits}f} cm"


class _Doc:
    def __init__(self, figures_dir: Path, rel: str):
        self.lines, self.figures_dir, self.rel = [], figures_dir, rel

    def __call__(self, *lines):
        self.lines += lines

    def figure(self, src, name, caption):
        src = Path(src)
        if not src.exists():
            self(f"*(figure {name} not produced: {src} missing)*", "")
            return
        fileio.atomic_write(self.figures_dir / name, lambda tmp: shutil.copyfile(src, tmp), suffix=src.suffix)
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


def build(inputs="out/report", out="reports/REPORT.md", data="out/data.npz", data_paper=None,
          title_note="", figures="figures") -> Path:
    """Write the report from the stage outputs under `inputs`; returns its path."""
    inputs, out = Path(inputs), Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fileio.check_writable(out)
    fig_dir = out.parent / figures
    fig_dir.mkdir(parents=True, exist_ok=True)
    doc = _Doc(fig_dir, figures)
    ev = _load_json(inputs / "evaluation.json")
    ev_mj = _load_json(inputs / "evaluation_mujoco.json")
    cmp = _load_json(inputs / "compare" / "compare.json")
    srch = _load_json(inputs / "search" / "summary.json")
    bench = _load_json(inputs / "bench.json")

    doc("# throwing-cgan: reproduction report", "",
        "Kutsuzawa et al., *Motion Generation Considering Situation with Conditional Generative Adversarial "
        "Networks for Throwing Robots*, reproduced. Produced by `make report` (quick: shipped generator, default "
        "dataset) or `make reproduce` (paper scale); every number below names the command that printed it. "
        "Where and why the reproduction differs from the paper: [docs/reproduction.md](../docs/reproduction.md)."
        + (f" {title_note}" if title_note else ""), "")

    # ---------------------------------------------------------------- summary table
    doc("## Paper vs this project", "",
        "| quantity | paper | this project | command |", "|---|---|---|---|")
    dmeta = fileio.load_npz(data, "dataset file")["meta"] if data and Path(data).exists() else None
    pmeta = fileio.load_npz(data_paper, "dataset file")["meta"] if data_paper and Path(data_paper).exists() else None
    if pmeta:
        doc(f"| training data | 282,500 motions | {pmeta['size']:,} motions ({pmeta['seconds']:.0f} s) | `make data-paper` |")
    if dmeta:
        doc(f"| training data (default) | - | {dmeta['size']:,} motions ({dmeta['seconds']:.0f} s) | `make data` |")
    if ev:
        doc(f"| generator mean error, 1000 motions | 9 % (9 cm) | {ev['mean_error_pct']:.2f} % "
            f"({ev['mean_error_cm']:.2f} cm), {_pct(ev['valid_fraction'])} valid | `throwing evaluate` |")
    if ev_mj:
        doc(f"| same, simulated on MuJoCo | (real robot: 1.4-8.7 cm off the simulation) | {ev_mj['mean_error_pct']:.2f} % "
            f"({ev_mj['mean_error_cm']:.2f} cm), {_pct(ev_mj['valid_fraction'])} valid | "
            f"`throwing evaluate --backend mujoco` |")
    if srch:
        rows = srch["rows"]
        for key, name in (("l1", "l1"), ("l2", "l2"), ("l2_diverse", "l2, `diverse` generator"),
                          ("l2_tol5_diverse", "l2 + 5 cm landing tolerance, `diverse` generator"),
                          ("l2_diverse_refined", "l2, `diverse` generator, 3 landing-refinement steps")):
            r = rows.get(key)
            if r:
                doc(f"| latent search {name}, target 1.0 m | objective 0 | {r['solved']}/{r['runs']} seeds solved, "
                    f"median landing error {_pct(r['median_error_rel'])} | `python -m search.experiments` |")
        by_row = {r.get("row"): r for r in rows.get("compare", [])}
        lat, act = by_row.get("ours: latent space"), by_row.get("ours: action space")
        if lat and act:
            doc(f"| latent vs action space on `compare` | 5/5 vs 0/5 solved; 6 % vs 20 % error; 295 s vs 796 s | "
                f"{lat['solved']}/{lat['runs']} vs {act['solved']}/{act['runs']} solved; "
                f"{_pct(lat['median_error_rel'])} vs {_pct(act['median_error_rel'])} error; "
                f"{lat['median_seconds'] or float('nan'):.3f} s vs {act['median_seconds'] or float('nan'):.3f} s "
                f"(median to success) | `python -m search.experiments` |")
    if cmp:
        doc(f"| analytic vs MuJoCo landing, {cmp['n']} throws | - | median {_cm(cmp['landing_abs_diff_median'])}, "
            f"p90 {_cm(cmp['landing_abs_diff_p90'])} | `throwing compare` |")
    doc("")

    # ---------------------------------------------------------------- sections
    doc("## Motion primitives", "")
    doc.figure(inputs / "primitives.png", "primitives.png",
               "The 10 rest-to-rest S-curve primitives and their velocities (`make primitives`).")

    doc("## Dataset", "")
    _dataset_section(doc, data_paper, "Paper-scale dataset", "throwing data --size 282500")
    _dataset_section(doc, data, "Default dataset", "throwing data --size 60000 --seed 0")

    doc("## Generator (cWGAN-GP)", "")
    if ev:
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
        doc.figure(inputs / "losses.png", "losses.png", "Training losses (the paper's Fig. \"Training losses\").")
        doc.figure(inputs / "diversity.png", "diversity.png",
                   "Six latent samples for the same target (`throwing diversity-sheet`): different throws.")
    else:
        doc("*not run (`throwing evaluate`).*", "")

    doc("## Latent search (the paper's Simulation Results)", "")
    cm_path = inputs / "search" / "comparison.md"
    if srch and cm_path.exists():
        doc("Printed by `python -m search.experiments` "
            f"({srch['seeds']} seeds, {srch['seconds']:.0f} s in all):", "")
        doc(*(("#" + ln) if ln.startswith("#") else ln for ln in cm_path.read_text().splitlines()), "")
        for sit, what in (("l1", "l1"), ("l2", "l2 (best found; unsolved with the default generator)"),
                          ("l2_diverse_refined", "l2 with the `diverse` generator and 3 landing-refinement steps")):
            if (inputs / "search" / f"{sit}_render.png").exists():
                doc.figure(inputs / "search" / f"{sit}_render.png", f"search_{sit}.png",
                           f"Throw found by latent search for {what} (target 1.0 m); walls and floor limit in red.")
        doc.figure(inputs / "search" / "compare_convergence.png", "search_convergence.png",
                   "Convergence of latent vs action-space search on `compare`.")
    else:
        doc("*not run (`python -m search.experiments`).*", "")

    doc("## Backend agreement (analytic vs MuJoCo)", "")
    if cmp:
        doc(f"`throwing compare --n {cmp['n']}`: released in both {cmp['released_both']:.3f}; |landing difference| "
            f"median {_cm(cmp['landing_abs_diff_median'])}, p90 {_cm(cmp['landing_abs_diff_p90'])}, max "
            f"{_cm(cmp['landing_abs_diff_max'])}; release time difference median "
            f"{1000 * cmp['release_time_diff_median']:.1f} ms; MuJoCo tracking error RMS (worst joint) "
            f"{1000 * max(cmp['track_rms_max']):.4f} mrad. For reference, the paper's simulation and robot "
            f"differed by 1.4-8.7 cm.", "")
        doc.figure(inputs / "compare" / "compare.png", "compare.png",
                   "Analytic vs MuJoCo landing (left) and MuJoCo residual against the target (right).")
    else:
        doc("*not run (`throwing compare`).*", "")

    doc("## Speed (`throwing bench`)", "")
    if bench:
        from .bench import format_table

        doc("```", *format_table(bench).splitlines(), "```", "")
    else:
        doc("*not run (`throwing bench`).*", "")

    text = "\n".join(doc.lines).rstrip() + "\n"

    def write(tmp):
        Path(tmp).write_text(text)

    fileio.atomic_write(out, write)
    return out


def diversity_sheet(out, target=1.1, n=6, seed=0, checkpoint=None, allow_extrapolation=False):
    """Render n latent samples for one target, stacked into one PNG (analytic backend)."""
    import tempfile

    import imageio.v2 as iio

    from training.generators import check_targets, load_generator

    from . import render

    out = fileio.check_writable(out)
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

    def write(tmp):
        iio.imwrite(tmp, sheet, format="png")

    fileio.atomic_write(out, write, suffix=".png")
    return out


def cmd_report(args):
    path = build(args.inputs, args.out, data=args.data, data_paper=args.data_paper, title_note=args.note or "",
                 figures=args.figures)
    print(f"wrote {path}")


def cmd_diversity(args):
    if args.n < 2 or args.n % 2:
        raise UserError("--n must be an even number >= 2")
    print(f"wrote {diversity_sheet(args.out, args.target, args.n, args.seed, args.checkpoint, args.allow_extrapolation)}")


def register(sub):
    p = sub.add_parser("report", help="assemble reports/REPORT.md from the stage outputs",
                       description="Assemble the reproduction report from the files the stage commands "
                                   "wrote (see 'make report').")
    p.add_argument("--inputs", default="out/report", help="folder with the stage outputs (default out/report)")
    p.add_argument("--out", default="reports/REPORT.md", help="report path (default reports/REPORT.md)")
    p.add_argument("--data", default="out/data.npz", help="default dataset (for its metadata)")
    p.add_argument("--data-paper", default=None, help="paper-scale dataset, if built")
    p.add_argument("--note", default=None, help="a sentence added to the report's introduction")
    p.add_argument("--figures", default="figures", help="figure folder name, beside the report (default figures)")
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("diversity-sheet", help="render several latent samples for one target",
                       description="Render N generated throws for the same target (different z) into one PNG.")
    p.add_argument("--out", required=True, help="output PNG")
    p.add_argument("--target", type=float, default=1.1, help="target [m] (default 1.1)")
    p.add_argument("--n", type=int, default=6, help="number of samples, even (default 6)")
    p.add_argument("--seed", type=seed_arg, default=0, help="seed of the latent samples (default 0)")
    p.add_argument("--checkpoint", default=None, help="generator RUN_DIR (default: the shipped one)")
    p.add_argument("--allow-extrapolation", action="store_true",
                   help="allow a target outside the range the generator was trained on")
    p.set_defaults(func=cmd_diversity)
