"""Figures of the search: convergence curves and snapshot sheets with the constraint lines and
the situation's solids (boxes, basket walls, ceiling) drawn to scale.

The snapshot sheet uses helper renderers in ``throwing.render`` when they provide a
``snapshot_sheet`` function; otherwise it draws stick figures from the analytic trajectory.
"""

from __future__ import annotations

import numpy as np

from throwing import fileio
from throwing.spec import DEFAULT_SPEC, TaskSpec


def pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path):
    plt = pyplot()
    fileio.atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=110, format="png", bbox_inches="tight"))
    plt.close(fig)
    return path


def convergence(histories, labels, path, title=""):
    """Best and median objective per update (log scale; 0 drawn at the floor) for each run."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    floor = 1e-4
    for h, lab in zip(histories, labels):
        n = np.arange(1, len(h["best"]) + 1)
        best = np.clip(np.asarray(h["best_so_far"], float), floor, None)
        med = np.clip(np.where(np.isfinite(h["median"]), h["median"], np.nan), floor, None)
        line, = ax.plot(n, best, "o-", ms=3, label=f"{lab}: best so far", lw=1.5)
        ax.plot(n, med, ls=":", color=line.get_color(), lw=1, label=f"{lab}: median")
    if not any(len(h["best"]) for h in histories):  # the planner answered from its archive
        ax.text(0.5, 0.5, "answered from the archive: no CMA-ES update", ha="center", va="center",
                transform=ax.transAxes)
    ax.set_yscale("log")
    ax.set_xlabel("CMA-ES update")
    ax.set_ylabel(f"objective (values <= {floor:g} drawn at {floor:g}; 0 = solved)")
    ax.set_title(title)
    ax.grid(alpha=0.3, which="both")
    if len(histories) <= 6:
        ax.legend(fontsize=7)
    return save_figure(fig, path)


def snapshot_sheet(theta_init, weights, path, situation=None, target=None, title="", backend="analytic",
                   n_frames=8, spec: TaskSpec = DEFAULT_SPEC):
    """One motion as overlaid stick figures (light to dark in time), the ball's path, the
    constraint lines (wall behind, obstacle in front, floor limit) and the target (matplotlib;
    the MuJoCo-rendered sheet is `throwing render MOTION.npz --out FILE.png`)."""
    return stick_sheet(theta_init, weights, path, situation, target, title, n_frames, spec)


#: Colours of the solids in the figures (as the MuJoCo scene's: :data:`throwing.model.SOLID_RGBA`).
SOLID_COLOURS = {"box": (0.62, 0.45, 0.28), "basket": (0.15, 0.55, 0.3), "ceiling": (0.45, 0.5, 0.6)}


def _draw_solids(a, situation, labels, spec: TaskSpec = DEFAULT_SPEC):
    """The situation's boxes, basket walls and ceiling slab as patches, to scale [m]."""
    from matplotlib.patches import Rectangle

    from throwing import geometry

    def rect(box, colour, alpha, label, **kw):
        x0, x1, z0, z1 = box
        a.add_patch(Rectangle((x0, z0), x1 - x0, z1 - z0, facecolor=colour, edgecolor="k", lw=0.6,
                              alpha=alpha, label=label if labels else None, zorder=1.5, **kw))

    for k, box in enumerate(geometry.solid_boxes(situation, spec, basket=False)):
        rect(box, SOLID_COLOURS["box"], 0.9, "box" if k == 0 else None)
    if situation.basket is not None:
        for k, wall in enumerate(geometry.basket_walls(situation.basket, spec)):
            rect(wall, SOLID_COLOURS["basket"], 0.9, f"basket {situation.basket.x0}-{situation.basket.x1} m"
                 if k == 0 else None)
    if situation.ceiling_z is not None:
        rect(geometry.ceiling_box(situation.ceiling_z), SOLID_COLOURS["ceiling"], 0.45,
             f"ceiling z = {situation.ceiling_z} m", hatch="//")


def _top(situation, spec: TaskSpec = DEFAULT_SPEC):
    """Highest z [m] a figure of the arm shows: above the arm's reach and the situation's ceiling."""
    top = spec.shoulder_height + 0.85
    if situation is not None and situation.ceiling_z is not None:
        top = max(top, situation.ceiling_z + 0.1)
    return top


def draw_limits(a, situation, target, labels):
    a.axhline(0, color="k", lw=1)
    if situation is not None and situation.has_clutter:
        _draw_solids(a, situation, labels)
    if situation is not None:
        lines = situation.constraint_lines()
        if "floor_min_height" in lines:
            a.axhline(lines["floor_min_height"], color="tab:orange", ls="-.", lw=1,
                      label=f"floor limit {lines['floor_min_height']} m" if labels else None)
        if "behind_x_min" in lines:
            a.axvline(lines["behind_x_min"], color="tab:purple", ls="-.", lw=1.5,
                      label=f"wall x = {lines['behind_x_min']} m" if labels else None)
        if "front_x_max" in lines:
            a.axvline(lines["front_x_max"], color="tab:brown", ls="-.", lw=1.5,
                      label=f"obstacle x = {lines['front_x_max']} m" if labels else None)
    if target is not None:
        a.plot([target], [0], "kv", ms=7, label=f"target {target} m" if labels else None)


def stick_sheet(theta_init, weights, path, situation=None, target=None, title="", n_frames=8,
                spec: TaskSpec = DEFAULT_SPEC):
    """Top: the arm at n_frames times (the paper's snapshots); bottom: all frames overlaid
    with the ball's whole flight. Constraint lines and the target in every panel."""
    from throwing import analytic

    plt = pyplot()
    r = analytic.simulate(theta_init, weights, spec, trajectories=True)
    pts, ball, t = r["points"][0], r["ball"][0], r["times"]
    rel = int(r["release_index"][0])
    frames = np.linspace(0, len(t) - 1, n_frames).round().astype(int)
    if rel >= 0:  # show the release instant instead of the nearest regular frame
        frames[np.abs(frames - rel).argmin()] = rel
        frames = np.unique(frames)
    sh = spec.shoulder_height
    lx = r["landing_x"][0]
    xmax = max(1.0, (lx if np.isfinite(lx) else 0) + 0.08)
    fig = plt.figure(figsize=(1.7 * len(frames), 6.2))
    gs = fig.add_gridspec(2, len(frames), height_ratios=[1.0, 1.25])
    cmap = plt.get_cmap("viridis")

    def arm(a, k, c, lw=1.6):
        a.plot(np.r_[0.0, pts[:, 0, k]], np.r_[sh, pts[:, 1, k]], "-o", color=c, ms=2.5, lw=lw)
        a.add_patch(plt.Circle((0, sh), 0.02, color="0.3"))

    for j, k in enumerate(frames):
        a = fig.add_subplot(gs[0, j])
        draw_limits(a, situation, None, False)
        arm(a, k, "tab:blue")
        a.plot(ball[0, : k + 1], ball[1, : k + 1], "-", color="tab:red", lw=0.8)
        a.plot(ball[0, k], ball[1, k], "o", color="tab:red", ms=4)
        a.set_xlim(-0.6, xmax)
        a.set_ylim(0.0, _top(situation, spec))
        a.set_aspect("equal")
        a.set_xticks([])
        a.set_yticks([])
        a.set_title(f"t = {t[k]:.2f} s" + (" release" if k == rel else ""), fontsize=8,
                    color="tab:red" if k == rel else "k")
    ax = fig.add_subplot(gs[1, :])
    draw_limits(ax, situation, target, True)
    for j, k in enumerate(frames):
        arm(ax, k, cmap(j / max(1, len(frames) - 1)), lw=2.2 if k == rel else 1.2)
    ax.plot(ball[0], ball[1], "--", color="tab:red", lw=1, label="ball")
    ax.set_xlim(-0.8, max(1.6, (lx if np.isfinite(lx) else 0) + 0.1))
    ax.set_ylim(-0.05, _top(situation, spec))
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("z [m]")
    ax.legend(fontsize=7, loc="upper right")
    ax.set_title("frames overlaid (light = late); " + (f"the ball lands at {lx:.3f} m" if np.isfinite(lx)
                                                      else "the ball is never released"), fontsize=9)
    fig.suptitle(title)
    return save_figure(fig, path)
