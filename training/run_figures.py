"""The figures of training losses: a run's losses.png (drawn by its family) and the paper's figure
of several runs from their TensorBoard scalars (``throwing losses``)."""

from __future__ import annotations

import numpy as np

from throwing import fileio

from .run_csv import LossColumns


def loss_figure(rows, fields, points=200):
    """(columns, steps, smooth, fig, axes (2,)) for a loss figure of losses.csv rows: `columns` the
    rows by the header `fields` (:class:`training.run_csv.LossColumns`), `smooth` a moving average
    over len(rows) // points rows and `steps` the steps it leaves; None when there are no rows."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not rows:
        return None
    columns = LossColumns(fields, rows)
    k = max(1, len(columns) // points)
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), constrained_layout=True)
    return columns, columns["step"][k - 1:], lambda v: np.convolve(v, np.ones(k) / k, mode="valid"), fig, axes


def loss_plot(fields, draw):
    """A family's ``plot_losses(path, rows, config)``, from the function that draws on the figure's two
    axes, ``draw(columns, steps, smooth, axes, config)`` (:func:`loss_figure`'s parts): no figure
    without rows; otherwise drawn, then written by :func:`save_figure`."""

    def plot_losses(path, rows, config):
        figure = loss_figure(rows, fields)
        if figure is None:
            return
        columns, steps, smooth, fig, axes = figure
        draw(columns, steps, smooth, axes, config)
        save_figure(path, fig)

    return plot_losses


def save_figure(path, fig):
    """Grid on every axis, write the PNG atomically, close the figure."""
    import matplotlib.pyplot as plt

    import io

    for ax in fig.axes:
        ax.grid(alpha=0.3)
    buf = io.BytesIO()
    try:
        fig.savefig(buf, dpi=110, format="png")
    finally:
        plt.close(fig)
    fileio.write_bytes(path, buf.getbuffer(), suffix=".png")


def losses_figure(runs_scalars: dict, path):
    """The paper's figure of training losses from TensorBoard scalars: {label: read_scalars(logdir)}.
    Left: L_D and the adversarial L_G per generator step; right: the critic's Wasserstein estimate,
    and the held-out landing error where the run logged it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 3.8), constrained_layout=True)
    smooth = lambda v: np.convolve(v, np.ones(max(1, len(v) // 200)) / max(1, len(v) // 200), mode="valid")
    for label, sc in runs_scalars.items():
        for ax, tag, name in ((axes[0], "loss/loss_d", "$L_D$"), (axes[0], "loss/loss_g", "$L_G$"),
                              (axes[1], "loss/wasserstein", "W")):
            if tag in sc and len(sc[tag][0]):
                s, v = sc[tag]
                ax.plot(s[len(s) - len(smooth(v)):], smooth(v), label=f"{label} {name}")
        if "heldout/mean_error_pct" in sc and len(sc["heldout/mean_error_pct"][0]):
            axes[2].plot(*sc["heldout/mean_error_pct"], marker=".", label=label)
    axes[0].set(xlabel="generator step", ylabel="loss", title="Training losses")
    axes[1].set(xlabel="generator step", title="Wasserstein estimate")
    axes[2].set(xlabel="generator step", ylabel="%", title="held-out landing error")
    axes[2].axhline(9.0, color="k", ls=":", lw=1, label="paper: 9 %")
    for ax in axes:
        if ax.get_legend_handles_labels()[0]:  # (an empty legend is a matplotlib warning)
            ax.legend(fontsize=8)
    save_figure(path, fig)
