"""Cross-validation of the analytic contact rule against the MuJoCo rigid-contact model.

``throwing compare [--data DATA.npz | --n N] [--seed S] [--out-dir DIR] [--json]`` runs the
same motions on both backends and reports the fraction released in both, the landing
difference (MuJoCo: ball centre at z = ball radius; also at z = 0, the analytic plane),
the release-time difference, the tracking error and a scatter plot
(``DIR/compare.png``: analytic vs MuJoCo landing with y = x, residual vs target).
Writes ``DIR/compare.json`` and ``DIR/compare.npz`` (per-motion results), atomically.
"""

from __future__ import annotations

import time

import numpy as np

from .errors import UserError, positive_int, seed_arg
from .spec import DEFAULT_SPEC, TaskSpec

#: The issue's goals over dataset motions [m].
GOAL_MEDIAN, GOAL_P90 = 0.02, 0.05


def _pct(a, q):
    return float(np.percentile(a, q)) if len(a) else None


def compare(theta_init, weights, target=None, spec: TaskSpec = DEFAULT_SPEC, progress=False, robot="ideal"):
    """Simulate N motions on both backends (MuJoCo with `robot`). Returns (summary dict,
    per-motion arrays dict)."""
    from . import analytic, mujoco_backend

    a = analytic.simulate(theta_init, weights, spec)
    t0 = time.perf_counter()
    m = mujoco_backend.simulate(theta_init, weights, spec, progress=progress, robot=robot)
    dt = time.perf_counter() - t0
    n = len(theta_init)
    both = a["released"] & m["released"]
    d = m["landing_x"] - a["landing_x"]
    d0 = m["landing_x_z0"] - a["landing_x"]
    drt = m["release_time"] - a["release_time"]
    ad, ad0 = np.abs(d[both]), np.abs(d0[both])
    target = a["landing_x"] if target is None else np.asarray(target, dtype=float)
    summary = {
        "n": n,
        "robot": robot,
        "released_analytic": float(a["released"].mean()) if n else 0.0,
        "released_mujoco": float(m["released"].mean()) if n else 0.0,
        "released_both": float(both.mean()) if n else 0.0,
        "unstable": int(m["unstable"].sum()),
        "mujoco_warnings": int(m["mj_warnings"].sum()),
        "landing_abs_diff_median": _pct(ad, 50),
        "landing_abs_diff_p90": _pct(ad, 90),
        "landing_abs_diff_max": float(ad.max()) if len(ad) else None,
        "landing_diff_mean": float(d[both].mean()) if both.any() else None,
        "landing_z0_abs_diff_median": _pct(ad0, 50),
        "landing_z0_abs_diff_p90": _pct(ad0, 90),
        "landing_z0_diff_mean": float(d0[both].mean()) if both.any() else None,
        "release_time_diff_median": _pct(drt[both], 50),
        "release_time_diff_p10": _pct(drt[both], 10),
        "release_time_diff_p90": _pct(drt[both], 90),
        "release_time_abs_diff_median": _pct(np.abs(drt[both]), 50),
        "valid_analytic": float(a["valid"].mean()) if n else 0.0,
        "valid_mujoco": float(m["valid"].mean()) if n else 0.0,
        "valid_agree": float((a["valid"] == m["valid"]).mean()) if n else 0.0,
        "arm_contact_after_release": int(m["arm_contact_after_release"].sum()),
        "track_rms_max": m["track_rms"].max(axis=0).tolist() if n else None,
        "track_rms_mean": m["track_rms"].mean(axis=0).tolist() if n else None,
        "track_max": m["track_max"].max(axis=0).tolist() if n else None,
        "mujoco_throws_per_s": n / dt if dt > 0 else None,
        "timestep": spec.mj_timestep,
    }
    if len(ad):
        summary["goal_median_met"] = bool(summary["landing_abs_diff_median"] <= GOAL_MEDIAN)
        summary["goal_p90_met"] = bool(summary["landing_abs_diff_p90"] <= GOAL_P90)
    arrays = {
        "landing_analytic": a["landing_x"], "landing_mujoco": m["landing_x"],
        "landing_mujoco_z0": m["landing_x_z0"], "target": target,
        "release_time_analytic": a["release_time"], "release_time_mujoco": m["release_time"],
        "released_analytic": a["released"], "released_mujoco": m["released"],
        "valid_analytic": a["valid"], "valid_mujoco": m["valid"], "unstable": m["unstable"],
        "track_rms": m["track_rms"], "track_max": m["track_max"],
    }
    return summary, arrays


def plot(arrays, path):
    """Scatter analytic vs MuJoCo landing (y = x) and the residual against the target."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from . import fileio

    la, lm, tg = arrays["landing_analytic"], arrays["landing_mujoco"], arrays["target"]
    ok = np.isfinite(la) & np.isfinite(lm)
    fig, ax = plt.subplots(1, 2, figsize=(10, 4.2))
    ax[0].scatter(la[ok], lm[ok], s=4, alpha=0.5)
    if ok.any():
        lo, hi = min(la[ok].min(), lm[ok].min()), max(la[ok].max(), lm[ok].max())
        ax[0].plot([lo, hi], [lo, hi], "k--", lw=1, label="y = x")
        ax[0].legend(loc="upper left")
    ax[0].set_xlabel("analytic landing x [m]")
    ax[0].set_ylabel("MuJoCo landing x [m]")
    ax[0].set_title(f"{ok.sum()} motions released in both")
    okt = ok & np.isfinite(tg)
    ax[1].scatter(tg[okt], (lm - tg)[okt] * 100, s=4, alpha=0.5, label="MuJoCo - target")
    ax[1].axhline(0, color="k", lw=1)
    ax[1].set_xlabel("target (dataset landing) [m]")
    ax[1].set_ylabel("residual [cm]")
    ax[1].set_title("MuJoCo landing - target")
    fig.tight_layout()
    fileio.atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=120, format="png"), suffix=".png")
    plt.close(fig)


def _table(s):
    cm = lambda v: "-" if v is None else f"{v * 100:.2f} cm"
    ms = lambda v: "-" if v is None else f"{v * 1000:+.1f} ms"
    rows = [
        ("motions", f"{s['n']}"),
        ("released (analytic / MuJoCo / both)",
         f"{s['released_analytic']:.3f} / {s['released_mujoco']:.3f} / {s['released_both']:.3f}"),
        ("unstable motions / MuJoCo warnings", f"{s['unstable']} / {s['mujoco_warnings']}"),
        ("|landing diff| median / p90 / max", f"{cm(s['landing_abs_diff_median'])} / "
         f"{cm(s['landing_abs_diff_p90'])} / {cm(s['landing_abs_diff_max'])}"),
        ("landing diff mean (MuJoCo - analytic)", cm(s["landing_diff_mean"])),
        ("same at z = 0: |diff| median / p90, mean", f"{cm(s['landing_z0_abs_diff_median'])} / "
         f"{cm(s['landing_z0_abs_diff_p90'])}, {cm(s['landing_z0_diff_mean'])}"),
        ("release time diff median (p10, p90)", f"{ms(s['release_time_diff_median'])} "
         f"({ms(s['release_time_diff_p10'])}, {ms(s['release_time_diff_p90'])})"),
        ("valid (analytic / MuJoCo / agree)",
         f"{s['valid_analytic']:.3f} / {s['valid_mujoco']:.3f} / {s['valid_agree']:.3f}"),
        ("tracking error RMS max per joint [mrad]",
         " ".join(f"{v * 1000:.4f}" for v in s["track_rms_max"] or [])),
        ("tracking error max per joint [mrad]",
         " ".join(f"{v * 1000:.4f}" for v in s["track_max"] or [])),
        ("MuJoCo throws/s", "-" if s["mujoco_throws_per_s"] is None else f"{s['mujoco_throws_per_s']:.0f}"),
    ]
    if "goal_median_met" in s:
        rows.append(("goals (median <= 2 cm, p90 <= 5 cm)",
                     f"{'met' if s['goal_median_met'] else 'MISSED'}, "
                     f"{'met' if s['goal_p90_met'] else 'MISSED'}"))
    w = max(len(r[0]) for r in rows)
    return "\n".join(f"{k:<{w}}  {v}" for k, v in rows)


def cmd_compare(args):
    from . import fileio

    out_dir = fileio.check_output_dir(args.out_dir, inputs=[args.data], what="--out-dir",
                                      names=("compare.json", "compare.png", "compare.npz"))
    if args.n is not None and args.n <= 0:
        raise UserError("--n must be positive")
    if args.n is not None:
        from .backends import check_batch

        check_batch(args.n if args.data else 70 * args.n, trajectories=False, what="comparing")
    target = None
    if args.data:
        th, w, data = fileio.load_motions(args.data)
        n = len(th) if args.n is None else min(args.n, len(th))
        if n == 0:
            raise UserError(f"motions file {args.data} holds no motions")
        sel = np.sort(np.random.default_rng(args.seed).choice(len(th), n, replace=False))
        th, w = th[sel], w[sel]
        for key in ("target", "landing_x"):
            if key in data and np.asarray(data[key]).shape[:1] == (len(data["theta_init"]),):
                target = np.asarray(data[key], dtype=float).reshape(len(data["theta_init"]), -1)[sel, 0]
                break
        source = str(args.data)
    else:
        from .samplers import sample_valid

        th, w = sample_valid(args.n or 1000, args.seed, DEFAULT_SPEC)
        source = f"{len(th)} fresh valid motions (seed {args.seed})"
    out_dir.mkdir(parents=True, exist_ok=True)
    fileio.check_writable(out_dir / "compare.json")
    summary, arrays = compare(th, w, target, DEFAULT_SPEC, progress=not (args.json or args.quiet),
                              robot=args.robot)
    summary["source"] = source
    summary["seed"] = args.seed
    plot(arrays, out_dir / "compare.png")
    fileio.save_npz(out_dir / "compare.npz", meta={"summary": summary, "spec": DEFAULT_SPEC.to_dict()},
                    **arrays)
    fileio.save_json(out_dir / "compare.json", summary)
    if args.json:
        print(fileio.json_text(summary))
    else:
        print(f"analytic vs MuJoCo ({args.robot} robot) on {source}")
        print(_table(summary))
        print(f"-> {out_dir}/compare.json, compare.png, compare.npz")


def register(sub):
    p = sub.add_parser("compare", help="cross-validate the analytic backend against MuJoCo",
                       description="Run the same motions on the analytic and MuJoCo backends and "
                                   "report their agreement (table or JSON, scatter PNG).")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--data", help="MOTIONS/DATA.npz to take motions from")
    p.add_argument("--n", type=positive_int, default=None,
                   help="number of motions (from --data: a random subset; default: all of it; "
                        "without --data: fresh valid motions, default 1000)")
    p.add_argument("--seed", type=seed_arg, default=0, help="seed of the subset / fresh motions")
    p.add_argument("--out-dir", default="out/compare", help="output folder (default out/compare)")
    from .backends import add_robot_argument

    add_robot_argument(p)
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_compare)
