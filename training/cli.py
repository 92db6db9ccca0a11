"""`throwing train`: one command for every generator family.

Each family module (:data:`training.generators.FAMILIES`) defines ``CONFIGS`` (name -> frozen
config dataclass with ``seed`` and ``epochs`` fields), ``DEFAULT_CONFIG`` and
``train(data, run_dir, config, resume, device, progress, max_steps) -> summary``. Config names
are unique across families, so ``--config`` alone picks the family; ``--family`` checks it.
"""

from __future__ import annotations

import dataclasses
import importlib
import shutil

from throwing import fileio
from throwing.errors import UserError, number, positive_int, seed_arg

from .generators import FAMILIES, STATE_FILE, family_module

#: Largest --epochs (far beyond any run; keeps the step count finite).
MAX_EPOCHS = 1e6

#: The config `throwing train` uses without --config: one network on the shipped flow (~20 min). The
#: default generator, flow-surrogate, has two stages with their own base (`make train-flow-surrogate`).
DEFAULT_TRAIN_CONFIG = "flow-corrected"


def family_configs() -> dict:
    """{config name: (family, module)} over every family."""
    out = {}
    for family in FAMILIES:
        mod = importlib.import_module(family_module(family))
        for name in mod.CONFIGS:
            out[name] = (family, mod)
    return out


def cmd_train(args):
    configs = family_configs()
    name = args.config or DEFAULT_TRAIN_CONFIG
    if args.family is not None and args.family not in FAMILIES:
        raise UserError(f"unknown --family '{args.family}' (choose from {', '.join(FAMILIES)})")
    if args.config is None and args.family is not None:
        name = importlib.import_module(family_module(args.family)).DEFAULT_CONFIG
    if name not in configs:
        raise UserError(f"unknown config '{name}' (choose from {', '.join(configs)})")
    family, mod = configs[name]
    if args.family is not None and args.family != family:
        raise UserError(f"config '{name}' belongs to family '{family}', not '{args.family}'")
    config = dataclasses.replace(mod.CONFIGS[name], seed=args.seed)
    if args.epochs is not None:
        config = dataclasses.replace(config, epochs=args.epochs)
    if args.base is not None:
        if family not in ("corrected", "surrogate"):
            raise UserError(f"--base applies to the corrector and surrogate families, not to config '{name}' "
                            f"({family})")
        config = dataclasses.replace(config, base=args.base)
    inputs = [args.data]
    if args.base is not None:  # the base's folder is an input too: --base X --out X would replace it
        from training.generators import resolve_checkpoint

        inputs.append(resolve_checkpoint(args.base).parent)
    from training.runs import RUN_FILES

    fileio.check_parent_folder(args.out, "--out")  # d.npz/run: "d.npz is not a directory"
    run_dir = fileio.check_output_dir(args.out, inputs=inputs, what="--out", names=RUN_FILES)
    if (run_dir / "generator.pt").exists() and not args.resume:
        raise UserError(f"--out {args.out} already holds a generator (generator.pt); choose a new folder, "
                        "or pass --resume to continue its run")
    logdir = None
    if args.logdir is not None:
        fileio.check_parent_folder(args.logdir, "--logdir")
        logdir = fileio.check_output_dir(args.logdir, inputs=inputs, what="--logdir")
    elif (run_dir / "tb").exists() or (run_dir / "tb").is_symlink():  # the default TensorBoard folder
        fileio.check_output_dir(run_dir / "tb", inputs=inputs, what="RUN_DIR/tb")
    fresh = not run_dir.exists()
    with fileio.output_lock(run_dir):  # two runs on one RUN_DIR would mix their files
        try:
            summary = mod.train(args.data, run_dir, config, resume=args.resume, device=args.device,
                                progress=not args.quiet, max_steps=args.max_steps, logdir=logdir)
        except BaseException:
            # A run that stopped before its first checkpoint leaves nothing to resume: no half-made RUN_DIR.
            if fresh and run_dir.is_dir() and not (run_dir / STATE_FILE).exists():
                shutil.rmtree(run_dir, ignore_errors=True)
            raise
    if args.json:
        print(fileio.json_text(summary))
    else:
        line = (f"{family} {name}: {summary['steps']}/{summary['total_steps']} steps in "
                f"{summary['seconds']:.0f} s -> {args.out}")
        ev = summary.get("evaluation")
        if ev:
            line += (f"; analytic: mean error {ev['mean_error_pct']:.2f} % ({ev['mean_error_cm']:.2f} cm), "
                     f"valid {ev['valid_fraction']:.1%}, drop {ev['drop_fraction']:.1%}")
        print(line)


def cmd_losses(args):
    """The losses figure of runs, from their TensorBoard event files."""
    import os
    import tempfile
    from pathlib import Path

    from . import runs
    from .generators import checkpoint_files, resolve_checkpoint

    if not runs.tensorboard_available():
        raise UserError("throwing losses needs the optional package tensorboard (pip install 'throwing-cgan[tensorboard]')")
    if not str(args.out).lower().endswith(".png"):
        raise UserError(f"--out {args.out} must end in .png")
    found, inputs = [], []
    for run in args.run:
        run_dir = resolve_checkpoint(run).parent
        label = Path(run).name  # (a trailing slash is dropped by Path)
        logdir = run_dir / "tb"
        tb = logdir.is_dir()
        if not tb and not os.path.lexists(run_dir / "losses.csv"):  # (one that is no regular file: read_losses_csv)
            raise UserError(f"{run}: no TensorBoard files (tb/) and no losses.csv")
        found.append((run, label, run_dir, logdir if tb else None))
        inputs += [run_dir / "losses.csv", *checkpoint_files(run), *(runs.event_files(logdir) if tb else [])]
    out = fileio.check_output(args.out, inputs=inputs, what="--out")  # the figure never replaces what it reads
    scalars = {}
    with tempfile.TemporaryDirectory() as tmp:
        for i, (run, label, run_dir, logdir) in enumerate(found):
            if logdir is None:  # trained before the event files: converted from its losses.csv
                if not any(r[0] % runs.TB_EVERY == 0 for r in runs.read_losses_csv(run_dir / "losses.csv")[1]):
                    raise UserError(f"{run}: its losses.csv has no row at a multiple of {runs.TB_EVERY} steps "
                                    "to draw (no TensorBoard files either)")
                logdir = runs.csv_to_tensorboard(run_dir / "losses.csv", Path(tmp) / str(i))
            scalars[label] = runs.read_scalars(logdir, what=run)
        runs.losses_figure(scalars, out)
    print(f"wrote {out}")


def register(sub):
    p = sub.add_parser("losses", help="the training-losses figure of runs, from their TensorBoard files",
                       description="Draw L_D, L_G, the Wasserstein estimate and the held-out landing error of "
                                   "one or more runs from their TensorBoard event files (RUN_DIR/tb; a run "
                                   "trained before them, such as the shipped paper, is read from its losses.csv).")
    p.add_argument("--run", action="append", required=True, metavar="NAME|RUN_DIR",
                   help="a shipped generator or a run directory (repeatable)")
    p.add_argument("--out", required=True, help="output PNG")
    p.set_defaults(func=cmd_losses)


    names = ", ".join(f"{n} ({f})" for n, (f, _) in family_configs().items())
    p = sub.add_parser("train", help="train a generator (cWGAN-GP or conditional flow)",
                       description="Train a generator on a dataset from 'throwing data'. RUN_DIR gets "
                                   "generator.pt, state.pt, config.json, losses.csv, losses.png and "
                                   "evaluation.json. Ctrl-C saves a checkpoint; --resume continues it. "
                                   f"Configs (family): {names}.")
    p.add_argument("--data", required=True, help="DATA.npz from 'throwing data'")
    p.add_argument("--out", required=True, help="run directory")
    p.add_argument("--family", default=None, help=f"{' | '.join(FAMILIES)} (default: the config's family)")
    p.add_argument("--config", default=None,
                   help=f"training recipe (default {DEFAULT_TRAIN_CONFIG}, or the family's default with --family)")
    p.add_argument("--base", default=None, metavar="NAME|RUN_DIR",
                   help="corrector and surrogate configs only: the generator whose throws they correct "
                        "(default: the config's, the shipped flow)")
    p.add_argument("--seed", type=seed_arg, default=0, help="seed (default 0)")
    p.add_argument("--resume", action="store_true", help="continue the run in RUN_DIR from its last checkpoint")
    p.add_argument("--device", default="cpu", help="cpu (default) or cuda")
    p.add_argument("--epochs", type=number(0, MAX_EPOCHS, lo_open=True), default=None,
                   help="override the config's epochs (> 0)")
    p.add_argument("--max-steps", type=positive_int, default=None, help="stop (resumably) after this many steps")
    p.add_argument("--logdir", default=None,
                   help="TensorBoard event files (default RUN_DIR/tb; needs the optional package tensorboard)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.set_defaults(func=cmd_train)
