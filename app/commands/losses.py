"""``throwing losses``: the training-losses figure of runs, from their TensorBoard event files
(:mod:`training.runs`; a run trained before them is read from its losses.csv)."""

from __future__ import annotations

from dataclasses import dataclass

from throwing.contract import Request, out_param, param


@dataclass(frozen=True)
class LossesRequest(Request):
    """Draw L_D, L_G, the Wasserstein estimate and the held-out landing error of one or more runs
    from their TensorBoard event files (RUN_DIR/tb; a run trained before them, such as the shipped
    paper, is read from its losses.csv)."""

    run: list = param(None, "a shipped generator or a run directory (repeatable)", "str", nargs="append",
                      metavar="NAME|RUN_DIR")
    out: str = out_param("output PNG")


def run(req: LossesRequest) -> dict:
    """The losses figure of runs, from their TensorBoard event files."""
    import os
    import tempfile
    from pathlib import Path

    from throwing import fileio
    from throwing.errors import UserError
    from training import runs
    from training.generators import checkpoint_files, resolve_checkpoint

    if not runs.tensorboard_available():
        raise UserError("throwing losses needs the optional package tensorboard (pip install 'throwing-cgan[tensorboard]')")
    if not str(req.out).lower().endswith(".png"):
        raise UserError(f"--out {req.out} must end in .png")
    found, inputs = [], []
    for name in req.run:
        run_dir = resolve_checkpoint(name).parent
        label = Path(name).name  # (a trailing slash is dropped by Path)
        logdir = run_dir / "tb"
        tb = logdir.is_dir()
        if not tb and not os.path.lexists(run_dir / "losses.csv"):  # (one that is no regular file: read_losses_csv)
            raise UserError(f"{name}: no TensorBoard files (tb/) and no losses.csv")
        found.append((name, label, run_dir, logdir if tb else None))
        inputs += [run_dir / "losses.csv", *checkpoint_files(name), *(runs.event_files(logdir) if tb else [])]
    out = fileio.check_output(req.out, inputs=inputs, what="--out")  # the figure never replaces what it reads
    scalars = {}
    with tempfile.TemporaryDirectory() as tmp:
        for i, (name, label, run_dir, logdir) in enumerate(found):
            if logdir is None:  # trained before the event files: converted from its losses.csv
                if not any(r[0] % runs.TB_EVERY == 0 for r in runs.read_losses_csv(run_dir / "losses.csv")[1]):
                    raise UserError(f"{name}: its losses.csv has no row at a multiple of {runs.TB_EVERY} steps "
                                    "to draw (no TensorBoard files either)")
                logdir = runs.csv_to_tensorboard(run_dir / "losses.csv", Path(tmp) / str(i))
            scalars[label] = runs.read_scalars(logdir, what=name)
        runs.losses_figure(scalars, out)
    return {"out": str(out)}


def show(result, as_json) -> str:
    from throwing.fileio import json_text

    return json_text(result) if as_json else f"wrote {result['out']}"


def register(sub):
    from . import add_request_parser

    add_request_parser(sub, "losses", LossesRequest, run, show,
                       help="the training-losses figure of runs, from their TensorBoard files")
