"""Generate and evaluate motions with any generator family (``throwing generate|evaluate``).

:func:`evaluate` is the paper's accuracy evaluation (Fig. "Relationship between the target
positions and the flying distance"): n motions, targets U[target_range], z ~ U[-1, 1]^d, each
simulated on a backend; mean landing error, valid / drop fractions, the spread of the motions
for one target. It knows nothing of the family: it uses :mod:`training.generators`.
"""

from __future__ import annotations


import numpy as np

from throwing import fileio
from throwing.backends import check_batch
from throwing.contract import FieldError
from throwing.spec import DEFAULT_SPEC, TaskSpec

from .generators import check_targets, checkpoint_files, load_generator, sample_inputs

def generate(checkpoint, n, out, target=None, target_range=None, seed=0, allow_extrapolation=False,
             device="cpu"):
    """Write n generated motions (theta_init, weights, target, z) to `out`; returns the path."""
    if n <= 0:
        raise FieldError("n", f"must be positive, got {n}")
    if target_range is not None and not target_range[0] <= target_range[1]:
        raise FieldError("target_range", f"A B needs A <= B, got {target_range}")
    out = fileio.check_output(out, inputs=[checkpoint, *checkpoint_files(checkpoint)])
    fileio.check_memory(n * BYTES_PER_GENERATED, f"generating {n:,} motions")
    gen = load_generator(checkpoint, device)
    if target is not None:
        check_targets([target], gen, allow_extrapolation)
    else:
        check_targets(list(target_range), gen, allow_extrapolation)
    z, t = sample_inputs(n, gen.latent_dim, target, target_range, seed)
    th, w = gen.generate(z, t)
    meta = {"kind": "throwing-motions", "source": "generate", "checkpoint": str(gen.checkpoint),
            "spec_fingerprint": gen.spec_fingerprint, "seed": seed, "latent_dim": gen.latent_dim}
    fileio.save_npz(out, meta=meta, theta_init=th, weights=w, target=t, z=z)
    return out


#: Bytes per generated motion: z, target, the network's float32 output and its float64 copies
#: (the network itself runs in batches of 65,536), rounded up.
BYTES_PER_GENERATED = 1024

#: A throw "drops the ball" (the paper's failure case) when it never releases, or lands short of
#: the target by more than this fraction of the target (released far too early).
DROP_SHORT_FRACTION = 0.2


def diversity_for_target(gen, target, n=200, seed=0, dataset_std=None):
    """Spread of generated motions for one fixed target across z, in units of the data range.

    std_mean: per-dimension standard deviation averaged over the 33 dimensions, u = (x - lo) / (hi - lo)
    (uniform on the whole box: 0.289); nn_median: median nearest-neighbour distance in u.
    """
    z, t = sample_inputs(n, gen.latent_dim, target=target, seed=seed + 7)
    th, w = gen.generate(z, t)
    lo, hi = np.asarray(gen.meta["lo"]), np.asarray(gen.meta["hi"])
    u = (fileio.flatten(th, w) - lo) / (hi - lo)
    d2 = ((u[:, None] - u[None]) ** 2).sum(-1)
    np.fill_diagonal(d2, np.inf)
    out = {"target": float(target), "n": int(n), "std_mean": float(u.std(0).mean()),
           "std_min": float(u.std(0).min()), "nn_median": float(np.median(np.sqrt(d2.min(1)))),
           "theta_init_std_deg": np.degrees(th.std(0)).round(2).tolist()}
    return out, th, w


def evaluate(checkpoint=None, n=1000, backend="analytic", seed=0, out_dir=None, spec: TaskSpec = DEFAULT_SPEC,
             device="cpu", refine_steps=0, temperature=None, robot="ideal"):
    """The paper's evaluation: n motions, targets U[target_range], z U[-1, 1]^d, simulated by `backend`.

    Error counts a motion that never releases as landing at x = 0 (the search's convention);
    the error over released throws only is reported beside it.
    """
    from throwing.backends import get_backend

    if n <= 0:
        raise FieldError("n", f"must be positive, got {n}")
    simulate = get_backend(backend, robot)
    name = "evaluation.json" if backend == "analytic" else f"evaluation_{backend}.json"
    if backend == "mujoco" and robot != "ideal":
        name = name.replace(".json", f"_{robot}.json")
    if refine_steps:
        name = name.replace(".json", f"_refine{refine_steps}.json")
    if out_dir is not None:
        out_dir = fileio.check_output_dir(out_dir, inputs=[checkpoint, *checkpoint_files(checkpoint)], what="--out-dir",
                                          names=[name, name.replace(".json", ".png")])
    fileio.check_memory(n * BYTES_PER_GENERATED, f"generating {n:,} motions")
    check_batch(n)
    gen = load_generator(checkpoint, device, spec, refine_steps=refine_steps, temperature=temperature)
    z, t = sample_inputs(n, gen.latent_dim, target_range=gen.target_range, seed=seed)
    th, w = gen.generate(z, t)
    res = simulate(th, w, spec)
    x = np.asarray(res["landing_x"], dtype=np.float64)
    released = np.asarray(res["released"], dtype=bool) & np.isfinite(x)
    valid = np.asarray(res["valid"], dtype=bool)
    xl = np.where(released, x, 0.0)
    err = np.abs(xl - t)
    drop = ~released | (t - xl > DROP_SHORT_FRACTION * t)
    div, _, _ = diversity_for_target(gen, float(np.mean(gen.target_range)), seed=seed)
    # Landing spread of the fixed-target set, and its validity.
    zd, td = sample_inputs(div["n"], gen.latent_dim, target=div["target"], seed=seed + 7)
    rd = simulate(*gen.generate(zd, td), spec)
    landed = np.asarray(rd["landing_x"], dtype=float)
    landed = landed[np.isfinite(landed)]
    div["landing_std_cm"] = float(landed.std() * 100) if len(landed) > 1 else None  # None: fewer than 2 throws
    div["valid_fraction"] = float(np.mean(rd["valid"]))
    pct = lambda a: float(np.mean(a) * 100) if len(a) else None
    result = {
        "backend": backend, "n": int(n), "seed": int(seed), "checkpoint": str(gen.checkpoint),
        "config": gen.meta.get("config", {}).get("name"), "step": gen.meta.get("step"),
        "mean_error_cm": float(err.mean() * 100),
        "mean_error_pct": pct(err / t),
        "median_error_pct": float(np.median(err / t) * 100),
        "mean_error_pct_released": pct((err / t)[released]),
        "mean_error_pct_valid": pct((err / t)[valid]),
        "valid_fraction": float(valid.mean()),
        "released_fraction": float(released.mean()),
        "drop_fraction": float(drop.mean()),
        "within_limits_fraction": float(np.mean(res["within_limits"])),
        "contact_at_start_fraction": float(np.mean(res["contact_at_start"])),
        "diversity": div,
        "definitions": {
            "error": "|landing_x - target|, landing_x = 0 where the ball is never released",
            "valid": "released, landing in target_range, contact at t = 0, Table I limits at every sample",
            "drop": f"never released, or landing short of the target by more than {DROP_SHORT_FRACTION:.0%} of it",
            "diversity": "spread of 200 motions for one fixed target (mid-range) across z, per-dimension std "
                         "in units of the data range (uniform box: 0.289), nearest-neighbour median distance",
        },
    }
    result["refine_steps"] = int(refine_steps)
    if backend == "mujoco":
        result["robot"] = robot
    if out_dir is not None:
        with fileio.outputs_in(out_dir):  # the JSON and its figure, or neither
            fileio.save_json(out_dir / name, result)
            plot_accuracy(out_dir / (name.replace(".json", ".png")), t, xl, released, valid, result)
        result["out"] = str(out_dir / name)
    return result


def plot_accuracy(path, target, landing, released, valid, result):
    """The paper's Fig. "Relationship between the target positions and the flying distance"."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(4.8, 4.4), constrained_layout=True)
    ax.scatter(target[valid], landing[valid], s=5, alpha=0.6, label="valid")
    bad = ~valid
    ax.scatter(target[bad], landing[bad], s=7, color="tab:red", alpha=0.7, label="invalid / dropped")
    lo, hi = float(target.min()), float(target.max())
    ax.plot([lo, hi], [lo, hi], "k--", lw=1, label="landing = target")
    ax.set(xlabel="target position [m]", ylabel="flying distance [m]",
           title=f"{result['backend']}: mean error {result['mean_error_pct']:.1f} % "
                 f"({result['mean_error_cm']:.1f} cm)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fileio.atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=120, format="png"))
    plt.close(fig)

