"""``throwing train``: one command for every generator family.

Each family module (:data:`training.generators.FAMILIES`) defines ``CONFIGS`` (name -> frozen
config dataclass with ``seed`` and ``epochs`` fields), ``DEFAULT_CONFIG`` and
``train(data, run_dir, config, resume, device, progress, max_steps) -> summary``. Config names
are unique across families, so ``--config`` alone picks the family; ``--family`` checks it.
"""

from __future__ import annotations

from dataclasses import dataclass

from throwing.contract import Request, device_param, out_param, param, quiet_param, seed_param
from throwing.errors import COUNT_MAX

#: Largest --epochs (far beyond any run; keeps the step count finite).
MAX_EPOCHS = 1e6

#: The config `throwing train` uses without --config: one network on the shipped flow (~20 min). The
#: default generator, flow-surrogate, has two stages with their own base (`make train-flow-surrogate`).
DEFAULT_TRAIN_CONFIG = "flow-corrected"


@dataclass(frozen=True)
class TrainRequest(Request):
    """Train a generator on a dataset from 'throwing data'. RUN_DIR gets generator.pt, state.pt,
    config.json, losses.csv, losses.png and evaluation.json. Ctrl-C saves a checkpoint; --resume
    continues it."""

    data: str = param(None, "DATA.npz from 'throwing data'", "str")
    out: str = out_param("run directory")
    family: str | None = param(None, "the family (default: the config's family)", "str", optional=True)
    config: str | None = param(None, f"training recipe (default {DEFAULT_TRAIN_CONFIG}, or the family's default "
                                     "with --family)", "str", optional=True)
    base: str | None = param(None, "corrector and surrogate configs only: the generator whose throws they correct "
                                   "(default: the config's, the shipped flow)", "str", optional=True,
                             metavar="NAME|RUN_DIR")
    seed: int = seed_param()
    resume: bool = param(False, "continue the run in RUN_DIR from its last checkpoint", "bool")
    device: str = device_param("torch device: cpu or cuda")
    epochs: float | None = param(None, "override the config's epochs (> 0)", "float", lo=0, lo_open=True,
                                 hi=MAX_EPOCHS, optional=True)
    max_steps: int | None = param(None, "stop (resumably) after this many steps", "int", lo=1, hi=COUNT_MAX,
                                  optional=True, group="stop")
    until_step: int | None = param(None, "stop (resumably) once the run has reached this step, the steps of earlier "
                                         "calls included (with --resume, a run already there trains no further)",
                                   "int", lo=1, hi=COUNT_MAX, optional=True, group="stop", metavar="STEP")
    logdir: str | None = param(None, "TensorBoard event files (default RUN_DIR/tb; needs the optional package "
                                     "tensorboard)", "str", optional=True)
    quiet: bool = quiet_param()


def family_configs() -> dict:
    """{config name: (family, module)} over every family."""
    import importlib

    from training.generators import FAMILIES, family_module

    out = {}
    for family in FAMILIES:
        mod = importlib.import_module(family_module(family))
        for name in mod.CONFIGS:
            out[name] = (family, mod)
    return out


def _config(req: TrainRequest):
    """(family, config name, family module, config) of the request (--config, --family, --seed,
    --epochs, --base)."""
    import dataclasses
    import importlib

    from throwing.errors import UserError
    from training.generators import FAMILIES, family_module

    configs = family_configs()
    name = req.config or DEFAULT_TRAIN_CONFIG
    if req.family is not None and req.family not in FAMILIES:
        raise UserError(f"unknown --family '{req.family}' (choose from {', '.join(FAMILIES)})")
    if req.config is None and req.family is not None:
        name = importlib.import_module(family_module(req.family)).DEFAULT_CONFIG
    if name not in configs:
        raise UserError(f"unknown config '{name}' (choose from {', '.join(configs)})")
    family, mod = configs[name]
    if req.family is not None and req.family != family:
        raise UserError(f"config '{name}' belongs to family '{family}', not '{req.family}'")
    config = dataclasses.replace(mod.CONFIGS[name], seed=req.seed)
    if req.epochs is not None:
        config = dataclasses.replace(config, epochs=req.epochs)
    if req.base is not None:
        if family not in ("corrected", "surrogate"):
            raise UserError(f"--base applies to the corrector and surrogate families, not to config '{name}' "
                            f"({family})")
        config = dataclasses.replace(config, base=req.base)
    return family, name, mod, config


def run(req: TrainRequest) -> dict:
    import shutil

    from throwing import fileio
    from throwing.errors import UserError
    from training.generators import STATE_FILE, resolve_checkpoint
    from training.runs import RUN_FILES

    family, name, mod, config = _config(req)
    inputs = [req.data]
    if req.base is not None:  # the base's folder is an input too: --base X --out X would replace it
        inputs.append(resolve_checkpoint(req.base).parent)
    fileio.check_parent_folder(req.out, "--out")  # d.npz/run: "d.npz is not a directory"
    run_dir = fileio.check_output_dir(req.out, inputs=inputs, what="--out", names=RUN_FILES)
    if (run_dir / "generator.pt").exists() and not req.resume:
        raise UserError(f"--out {req.out} already holds a generator (generator.pt); choose a new folder, "
                        "or pass --resume to continue its run")
    logdir = None
    if req.logdir is not None:
        fileio.check_parent_folder(req.logdir, "--logdir")
        logdir = fileio.check_output_dir(req.logdir, inputs=inputs, what="--logdir")
    elif (run_dir / "tb").exists() or (run_dir / "tb").is_symlink():  # the default TensorBoard folder
        if (run_dir / "tb").is_symlink():  # the run's own folder: written in RUN_DIR, never through a link
            raise UserError(f"--out {req.out}: its tb is a symbolic link; the run writes its TensorBoard files in "
                            "RUN_DIR itself (remove the link, or name the folder with --logdir)")
        fileio.check_output_dir(run_dir / "tb", inputs=inputs, what="RUN_DIR/tb")
    fresh = not run_dir.exists()
    max_steps = req.max_steps
    if req.until_step is not None:  # what is left to it, after the steps the saved state holds
        from training.run_state import saved_step

        done = saved_step(run_dir / STATE_FILE) if req.resume else None
        max_steps = max(0, req.until_step - (done or 0))
    with fileio.output_lock(run_dir):  # two runs on one RUN_DIR would mix their files
        try:
            summary = mod.train(req.data, run_dir, config, resume=req.resume, device=req.device,
                                progress=not req.quiet, max_steps=max_steps, logdir=logdir)
        except BaseException:
            # A run that stopped before its first checkpoint leaves nothing to resume: no half-made RUN_DIR.
            if fresh and run_dir.is_dir() and not (run_dir / STATE_FILE).exists():
                shutil.rmtree(run_dir, ignore_errors=True)
            raise
    return {"summary": summary, "family": family, "config": name, "out": req.out}


def show(result, as_json) -> str:
    from throwing.fileio import json_text

    summary = result["summary"]
    if as_json:
        return json_text(summary)
    line = (f"{result['family']} {result['config']}: {summary['steps']}/{summary['total_steps']} steps in "
            f"{summary['seconds']:.0f} s -> {result['out']}")
    ev = summary.get("evaluation")
    if ev:
        line += (f"; analytic: mean error {ev['mean_error_pct']:.2f} % ({ev['mean_error_cm']:.2f} cm), "
                 f"valid {ev['valid_fraction']:.1%}, drop {ev['drop_fraction']:.1%}")
    return line


def _help_of_the_families() -> tuple[str, dict]:
    """The description naming every config with its family, and --family's help naming the families
    (the family modules, imported when the parser is built)."""
    from training.generators import FAMILIES

    names = ", ".join(f"{n} ({f})" for n, (f, _) in family_configs().items())
    return (f"{TrainRequest.__doc__} Configs (family): {names}.",
            {"family": f"{' | '.join(FAMILIES)} (default: the config's family)"})


def register(sub):
    from . import add_request_parser

    description, helps = _help_of_the_families()
    add_request_parser(sub, "train", TrainRequest, run, show, help="train a generator (cWGAN-GP or conditional flow)",
                       description=description, help_overrides=helps)
