"""Cross-validation of the analytic contact rule against the MuJoCo rigid-contact model.

``throwing compare [--data DATA.npz] [--n N] [--seed S] [--out-dir DIR] [--json]``
(:mod:`app.commands.compare`) runs the same motions on both backends and reports the fraction
released in both, the landing difference (MuJoCo: ball centre at z = ball radius; also at z = 0,
the analytic plane), the release-time difference, the tracking error and a scatter plot
(``DIR/compare.png``: analytic vs MuJoCo landing with y = x, residual vs target).
Writes ``DIR/compare.json`` and ``DIR/compare.npz`` (per-motion results), atomically.
"""

from __future__ import annotations

import time

import numpy as np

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


def table(s) -> str:
    """The summary of :func:`compare` as a two-column table (what ``throwing compare`` prints)."""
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
