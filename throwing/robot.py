"""The `servo` robot measured: trials (mean +- std, as on a real robot) and the
`throwing robot` command's measurement (tracking, torques, saturation and landing shift on dataset
throws; the command is :mod:`app.commands.robot`).

See :mod:`throwing.servo` for the controller and the trial variation, and
docs/robot.md, "Model and controller" for the parameters and the measured numbers.
"""

from __future__ import annotations

import time

import numpy as np

from .contract import FieldError
from .spec import DEFAULT_SPEC, TaskSpec


def trials(theta_init, weights, k: int, seed: int = 0, robot: str = "servo", scale: float = 1.0,
           spec: TaskSpec = DEFAULT_SPEC, trajectories: bool = False) -> dict:
    """Run each of N motions `k` times on MuJoCo with trial variation, in one batch.

    Args: theta_init (N, 3), weights (N, 3, J) [rad]; k trials; seed of the variation
    (:class:`throwing.servo.Variation`); scale multiplies every variation range.
    Returns dict: landing (N, k) [m] (NaN: no throw), released (N, k), saturated (N, k),
    track_rms / track_max / torque_peak / torque_demand_peak (N, k, 3), the draws
    trial_* (N, k), landing_mean / landing_std (N,) over the released trials [m]
    (std with ddof 0), and with `trajectories` the first trial's trajectory fields.
    """
    from . import mujoco_backend, servo

    if int(k) < 1:
        raise FieldError("trials", f"must be at least 1, got {k}")
    k = int(k)
    th = np.repeat(np.asarray(theta_init, dtype=np.float64), k, axis=0)
    w = np.repeat(np.asarray(weights, dtype=np.float64), k, axis=0)
    n = len(theta_init)
    r = mujoco_backend.simulate(th, w, spec, robot=robot, variation=servo.Variation(int(seed), float(scale)),
                                trajectories=trajectories)
    out = {}
    for key in ("landing_x", "released", "saturated", "valid"):
        out[key if key != "landing_x" else "landing"] = r[key].reshape(n, k)
    for key in ("track_rms", "track_max", "torque_peak", "torque_demand_peak"):
        out[key] = r[key].reshape(n, k, 3)
    for key in [f for f in r if f.startswith("trial_")]:
        out[key] = r[key].reshape(n, k)
    x = np.where(out["released"], out["landing"], np.nan)
    with np.errstate(invalid="ignore"), _quiet():
        out["landing_mean"] = np.nanmean(x, axis=1)
        out["landing_std"] = np.nanstd(x, axis=1)
    if trajectories:
        for key in ("q", "ball", "points"):
            out[key] = r[key][::k]
    return out


class _quiet:
    """Silence numpy's all-NaN slice warnings (a motion whose trials never release)."""

    def __enter__(self):
        import warnings

        self.c = warnings.catch_warnings()
        self.c.__enter__()
        warnings.simplefilter("ignore", RuntimeWarning)

    def __exit__(self, *exc):
        self.c.__exit__(*exc)


def _pct(a, q):
    a = np.asarray(a, dtype=float)
    a = a[np.isfinite(a)]
    return float(np.percentile(a, q)) if len(a) else None


def measure(theta_init, weights, spec: TaskSpec = DEFAULT_SPEC, progress=False) -> dict:
    """The `servo` robot beside the `ideal` one and the analytic rule on N motions.

    Returns a JSON-able dict: tracking per joint (RMS median / p95 / worst, worst
    deviation) [mrad], torque-demand peaks per joint (median / p99 / max) [N m] against
    the limits, the share of throws that saturate, landing shift servo - ideal and
    servo - analytic (median / p90 / max |shift|, mean signed) [m], validity, and the
    throughput of both robots measured in this run (throws/s, ratio).
    """
    from . import analytic, mujoco_backend, servo

    n = len(theta_init)
    a = analytic.simulate(theta_init, weights, spec)
    mujoco_backend.simulate(theta_init[:4], weights[:4], spec)  # warm-up: model compile, threads
    mujoco_backend.simulate(theta_init[:4], weights[:4], spec, robot="servo")
    t0 = time.perf_counter()
    ri = mujoco_backend.simulate(theta_init, weights, spec, progress=progress)
    t_ideal = time.perf_counter() - t0
    t0 = time.perf_counter()
    rs = mujoco_backend.simulate(theta_init, weights, spec, progress=progress, robot="servo")
    t_servo = time.perf_counter() - t0
    # The feed-forward's share of the servo time: mj_inverse over one batch's horizon.
    m = min(n, 64)
    h = spec.mj_timestep
    n_max = int(round((spec.duration + mujoco_backend.POST_T) / h))
    qref = mujoco_backend.reference(theta_init[:m], weights[:m], spec, 0, n_max, h)
    t0 = time.perf_counter()
    servo.feedforward(*servo.reference_steps(qref, h), spec)
    t_ff = (time.perf_counter() - t0) / (m * n_max)

    both = ri["released"] & rs["released"]
    si = rs["landing_x"] - ri["landing_x"]
    sa = rs["landing_x"] - a["landing_x"]
    ia = ri["landing_x"] - a["landing_x"]
    limit = spec.array("servo_torque_limit")

    def shift(d, mask):
        d = d[mask]
        return {"abs_median": _pct(np.abs(d), 50), "abs_p90": _pct(np.abs(d), 90),
                "abs_max": float(np.abs(d).max()) if len(d) else None,
                "mean": float(d.mean()) if len(d) else None}

    ok = both & a["released"]
    dem = rs["torque_demand_peak"]
    return {
        "n": int(n),
        "servo_rate_hz": 1.0 / h,
        "gains_kp": servo.gains(spec)[0].tolist(),
        "gains_kv": servo.gains(spec)[1].tolist(),
        "track_rms_median_mrad": (1000 * np.median(rs["track_rms"], axis=0)).tolist(),
        "track_rms_p95_mrad": (1000 * np.percentile(rs["track_rms"], 95, axis=0)).tolist(),
        "track_rms_worst_mrad": (1000 * rs["track_rms"].max(axis=0)).tolist(),
        "track_max_worst_mrad": (1000 * rs["track_max"].max(axis=0)).tolist(),
        "track_rms_worst_ideal_mrad": (1000 * ri["track_rms"].max(axis=0)).tolist(),
        "torque_limit": limit.tolist(),
        "torque_demand_median": np.median(dem, axis=0).tolist(),
        "torque_demand_p99": np.percentile(dem, 99, axis=0).tolist(),
        "torque_demand_max": dem.max(axis=0).tolist(),
        "torque_demand_max_of_limit": (dem.max(axis=0) / limit).tolist(),
        "saturated_share": float(rs["saturated"].mean()),
        "saturated_share_per_joint": (rs["saturated_steps"] > 0).mean(axis=0).tolist(),
        "released_ideal": int(ri["released"].sum()),
        "released_servo": int(rs["released"].sum()),
        "valid_ideal": float(ri["valid"].mean()),
        "valid_servo": float(rs["valid"].mean()),
        "unstable_servo": int(rs["unstable"].sum()),
        "shift_servo_ideal_m": shift(si, both),
        "shift_servo_analytic_m": shift(sa, ok),
        "shift_ideal_analytic_m": shift(ia, ok),
        "within_2cm_of_ideal": float((np.abs(si[both]) <= 0.02).mean()) if both.any() else None,
        "throws_per_s_ideal": n / t_ideal,
        "throws_per_s_servo": n / t_servo,
        "servo_over_ideal_time": t_servo / t_ideal,
        "seconds_feedforward_per_sample": t_ff,
        "_arrays": {"landing_analytic": a["landing_x"], "landing_ideal": ri["landing_x"],
                    "landing_servo": rs["landing_x"], "track_rms": rs["track_rms"],
                    "torque_demand_peak": dem, "saturated": rs["saturated"]},
    }


def plot(m: dict, path, spec: TaskSpec = DEFAULT_SPEC):
    """Three panels: tracking RMS per joint, torque-demand peaks against the limits,
    landing servo - ideal against the ideal landing."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .fileio import atomic_write

    arr = m["_arrays"]
    fig, ax = plt.subplots(1, 3, figsize=(15, 4.2))
    finite = lambda v: np.asarray(v, dtype=float)[np.isfinite(v)]  # an unstable throw has no finite numbers
    for j in range(3):
        ax[0].hist(finite(1000 * arr["track_rms"][:, j]), bins=40, histtype="step", label=f"joint {j}")
        ax[1].hist(finite(arr["torque_demand_peak"][:, j] / m["torque_limit"][j]), bins=40, histtype="step",
                   label=f"joint {j} (limit {m['torque_limit'][j]:g} N m)")
    ax[0].set_xlabel("tracking RMS |q - q*| [mrad]")
    ax[0].set_ylabel("throws")
    ax[0].legend(fontsize=8)
    ax[1].axvline(1.0, color="k", ls="--", lw=1)
    ax[1].set_xlabel("peak torque asked for / torque limit")
    ax[1].legend(fontsize=8)
    d = 100 * (arr["landing_servo"] - arr["landing_ideal"])
    ax[2].plot(arr["landing_ideal"], d, ".", ms=2, alpha=0.5)
    sat = arr["saturated"]
    if sat.any():
        ax[2].plot(arr["landing_ideal"][sat], d[sat], "rx", ms=4, label="saturated")
        ax[2].legend(fontsize=8)
    ax[2].axhline(0, color="k", lw=0.8)
    ax[2].set_xlabel("landing, ideal robot [m]")
    ax[2].set_ylabel("servo - ideal [cm]")
    fig.suptitle(f"servo robot on {m['n']} dataset throws ({m['servo_rate_hz']:.0f} Hz servo)")
    fig.tight_layout()
    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=110, format="png"), suffix=".png")
    plt.close(fig)


def summary_lines(m: dict) -> list[str]:
    f = lambda v, k=1: " / ".join(f"{x:.{k}f}" for x in v)  # noqa: E731
    s, sa = m["shift_servo_ideal_m"], m["shift_servo_analytic_m"]
    cm = lambda v: "-" if v is None else f"{100 * v:.2f} cm"  # noqa: E731
    return [
        f"servo robot on {m['n']} dataset throws ({m['servo_rate_hz']:.0f} Hz servo, joints 0 / 1 / 2)",
        f"  tracking RMS median {f(m['track_rms_median_mrad'], 3)} mrad, p95 {f(m['track_rms_p95_mrad'], 3)}, "
        f"worst {f(m['track_rms_worst_mrad'], 3)}; worst deviation {f(m['track_max_worst_mrad'], 3)} mrad",
        f"  torque asked for: median {f(m['torque_demand_median'])} N m, p99 {f(m['torque_demand_p99'])}, "
        f"max {f(m['torque_demand_max'])} (limits {f(m['torque_limit'], 0)})",
        f"  saturating throws {100 * m['saturated_share']:.2f} % (per joint "
        f"{f([100 * x for x in m['saturated_share_per_joint']], 2)} %)",
        f"  landing servo - ideal: |shift| median {cm(s['abs_median'])}, p90 {cm(s['abs_p90'])}, "
        f"max {cm(s['abs_max'])}, mean {cm(s['mean'])}; within 2 cm {100 * m['within_2cm_of_ideal']:.1f} %",
        f"  landing servo - analytic: |shift| median {cm(sa['abs_median'])}, p90 {cm(sa['abs_p90'])}, "
        f"mean {cm(sa['mean'])}; ideal - analytic median {cm(m['shift_ideal_analytic_m']['abs_median'])}",
        f"  valid: ideal {100 * m['valid_ideal']:.1f} %, servo {100 * m['valid_servo']:.1f} %; "
        f"unstable {m['unstable_servo']}",
        f"  speed: ideal {m['throws_per_s_ideal']:.0f} throws/s, servo {m['throws_per_s_servo']:.0f} throws/s "
        f"(servo takes {m['servo_over_ideal_time']:.2f}x the ideal's time; mj_inverse "
        f"{1e6 * m['seconds_feedforward_per_sample']:.1f} us per sample)",
    ]
