"""The one training loop of every training family, and the names of a run's parts.

:func:`train_loop` is the one loop: it owns the learning-rate schedule, the stop flag
(SIGINT/SIGTERM/SIGHUP), the checkpoint cadence, the explosion check, the progress bar, the logs
and the interrupt messages. A family supplies its loss and its state as a :class:`Loop`
(zuko-style composition): each family's ``train()`` builds its networks, a :class:`Run` and a
:class:`Loop`, and calls ``train_loop``. A step returns its losses by name (the columns of
losses.csv); the loop writes each row in the order of the run's header.

The parts live in modules of their own, and every name is also importable from here:

- :mod:`training.run_state`: a RUN_DIR and its state (:class:`Run`, ``state.pt``, resume checks);
- :mod:`training.run_csv`: losses.csv (written, read back, columns by name);
- :mod:`training.run_figures`: losses.png and the figure of ``throwing losses``;
- :mod:`training.run_tensorboard`: TensorBoard event files, written and read;
- :mod:`training.heldout`: the held-out landing error logged while training;
- :mod:`training.run_config`: the base of the families' configs.

A RUN_DIR holds ``state.pt`` (the full training state, for ``--resume``), ``generator.pt`` (what
:func:`training.generators.load_generator` reads), ``config.json``, ``dataset_meta.json``,
``losses.csv`` and ``losses.png``, each written atomically.
"""

from __future__ import annotations

import math
import signal
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from throwing.errors import Interrupted, UserError

from .generators import GENERATOR_FILE
from .heldout import HELDOUT_EVERY, HELDOUT_N, HeldOut
from .run_csv import MAX_CSV_BYTES, LossColumns, csv_row, read_losses_csv, write_csv
from .run_figures import loss_figure, loss_plot, losses_figure, save_figure
from .run_state import (MAX_STEP, RUN_FILES, Run, RunWords, atomic_torch_save, check_run_dir, current_words,
                        data_fingerprint, data_ranges, generator_checkpoint, load_state, restore, run_key, run_words,
                        same_run, saved_step, set_threads)
from .run_tensorboard import (MAX_EVENT_BYTES, MAX_EVENT_FILES, MAX_EVENT_TOTAL_BYTES, TB_EVERY, TrainLog,
                              csv_to_tensorboard, event_files, read_scalars, tensorboard_available)

__all__ = [
    # the loop (this module)
    "Loop", "train_loop", "StopFlag", "STOP_SIGNALS", "POSTFIX_EVERY", "cosine_lr", "clipped_step", "losses_ok",
    "exploded",
    "interrupted_hard", "finish", "summary",
    # training.run_state
    "RUN_FILES", "MAX_STEP", "Run", "RunWords", "run_words", "current_words", "set_threads", "data_ranges",
    "data_fingerprint", "run_key", "atomic_torch_save", "load_state", "restore", "saved_step", "same_run",
    "check_run_dir", "generator_checkpoint",
    # training.run_csv, training.run_figures
    "MAX_CSV_BYTES", "write_csv", "read_losses_csv", "LossColumns", "csv_row", "loss_figure", "loss_plot", "save_figure",
    "losses_figure",
    # training.run_tensorboard, training.heldout
    "TB_EVERY", "MAX_EVENT_BYTES", "MAX_EVENT_FILES", "MAX_EVENT_TOTAL_BYTES", "tensorboard_available", "TrainLog",
    "event_files", "read_scalars", "csv_to_tensorboard", "HELDOUT_EVERY", "HELDOUT_N", "HeldOut",
]

#: The signals that stop a run at the next step with a checkpoint (SIGHUP: a closed terminal).
STOP_SIGNALS = tuple(s for s in (signal.SIGINT, signal.SIGTERM, getattr(signal, "SIGHUP", None)) if s is not None)
#: Steps between two updates of the progress bar's postfix.
POSTFIX_EVERY = 20


class StopFlag:
    """SIGINT/SIGTERM/SIGHUP set a flag; the loop checkpoints at the next step boundary and stops.
    A second signal raises KeyboardInterrupt at once (the last checkpoint is kept)."""

    def __init__(self):
        self.requested = False

    def __enter__(self):
        self.old = {s: signal.signal(s, self._handle) for s in STOP_SIGNALS}
        return self

    def _handle(self, signum, frame):
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def __exit__(self, *exc):
        for s, h in self.old.items():
            signal.signal(s, h)


def cosine_lr(step, total, lr, lr_final):
    """The learning rate at `step` of a cosine schedule from `lr` to `lr_final` over `total` steps
    (the flow, corrector and surrogate families)."""
    return lr_final + 0.5 * (lr - lr_final) * (1 + math.cos(math.pi * min(1.0, step / max(total, 1))))


def clipped_step(opt, params, max_norm) -> Callable:
    """The ``apply`` of a step (see :class:`Loop`) that clips the gradient's global norm of `params`
    at `max_norm`, then steps `opt` (the flow and corrector families)."""
    import torch

    def apply():
        torch.nn.utils.clip_grad_norm_(params, max_norm)
        opt.step()

    return apply


def losses_ok(values, threshold):
    """False when a loss is NaN/inf or its magnitude exceeds `threshold` (the run stops)."""
    return all(math.isfinite(v) and abs(v) < threshold for v in values)


def exploded(values, step, state_path, run_dir, shown="") -> str:
    """The message of a run stopped by a NaN/inf or too large loss at `step` (0-based), naming the
    last good checkpoint; `shown`: the losses to quote, e.g. "loss_d=0.1, loss_g=3"."""
    kind = "NaN/inf" if not all(map(math.isfinite, values)) else "too large"
    quoted = f" ({shown})" if shown else ""
    return (f"loss became {kind} at step {step + 1}{quoted}; the last good checkpoint "
            f"(step {saved_step(state_path)}) is kept in {run_dir}")


def interrupted_hard(state_path) -> str:
    """The message of a run stopped by a second interrupt (the last checkpoint is kept)."""
    return f"interrupted hard; the last checkpoint (step {saved_step(state_path)}) is kept"


def finish(run_dir, state_path, rows, fields, stopped, interrupted, step, total, save, plot):
    """The end of a training loop. `stopped` (a message: NaN loss, hard interrupt): keep the losses
    up to the last checkpoint and raise UserError. Otherwise save, draw the losses, and raise
    Interrupted (exit 130) when the run was interrupted."""
    if stopped:
        if rows:
            at = tuple(fields).index("step")
            write_csv(run_dir / "losses.csv", [r for r in rows if r[at] <= (saved_step(state_path) or 0)], fields)
        raise UserError(stopped)
    save()
    plot()
    if interrupted:
        raise Interrupted(f"interrupted at step {step}/{total}; checkpoint saved, continue with "
                          f"{current_words().resume_hint}")


def summary(run_dir, family, config, step, total, elapsed, evaluate_after, spec, device) -> dict:
    """The summary a family's ``train`` returns; a finished run is also evaluated (1000 throws,
    analytic, into RUN_DIR/evaluation.json) unless ``evaluate_after`` is False."""
    out = {"run_dir": str(run_dir), "family": family, "config": config.name, "steps": step,
           "total_steps": total, "seconds": round(elapsed, 1), "done": step >= total}
    if step >= total and evaluate_after:
        from .evaluation import evaluate

        # The checkpoint file, not RUN_DIR: RUN_DIR is the output folder (an input may not be one).
        out["evaluation"] = evaluate(Path(run_dir) / GENERATOR_FILE, n=1000, backend="analytic", seed=0,
                                     out_dir=run_dir, spec=spec,
                                     device=device)
    return out


@dataclass
class Loop:
    """What a family supplies to :func:`train_loop`.

    Arguments:
        step: ``step(k) -> (losses, apply)`` for the 0-based step k: computes the losses and their
            gradients; `losses` ({column of losses.csv: float}) are checked for NaN/inf and
            explosion before ``apply()`` takes the optimiser step(s).
        write_generator: ``write_generator(path, step)`` saves generator.pt at a checkpoint.
        plot: ``plot(path, rows)`` draws losses.png at the end.
        schedule: the optimisers whose learning rate follows the cosine from ``config.lr`` to
            ``config.lr_final`` (the lr is then the CSV column ``lr``); () keeps it constant.
        epoch: ``epoch(k) -> float`` after k steps, the CSV column ``epoch``; None: no such column.
        extras: ``extras(k) -> {column: float}``, measured columns beside the losses (not
            explosion-checked).
        postfix: ``postfix(losses, extras) -> dict`` shown on the progress bar every 20 steps.
        heldout: (:class:`HeldOut`-like with ``due(step, stop_at)``, ``metrics() -> dict``) logged to
            TensorBoard when due.
        shown: ``shown(losses) -> str``, the losses an explosion message quotes.
    """

    step: Callable
    write_generator: Callable
    plot: Callable
    schedule: tuple = ()
    epoch: Callable | None = None
    extras: Callable | None = None
    postfix: Callable | None = None
    heldout: tuple | None = None
    shown: Callable | None = None


class _Checkpoints:
    """A run's checkpoints: :meth:`save` writes state.pt, losses.csv and generator.pt (a write error
    names the checkpoint kept), :meth:`due` says when ``config.checkpoint_every`` seconds have passed."""

    def __init__(self, run: Run, loop: Loop):
        self.run, self.loop = run, loop
        self.last = time.perf_counter()

    def save(self):
        run = self.run
        try:
            run.save_state()
            self.loop.write_generator(run.dir / GENERATOR_FILE, run.step)
        except UserError as e:  # a write error (disk full, a file-size limit): the files written stay whole
            kept = saved_step(run.state_path)
            raise UserError(str(e) + ("" if kept is None else f"; the last checkpoint (step {kept}) is kept in "
                                                               f"{run.dir}")) from None
        self.last = time.perf_counter()

    def due(self) -> bool:
        return time.perf_counter() - self.last > self.run.config.checkpoint_every


def _set_lr(run: Run, loop: Loop, total: int):
    """The learning rate of this step, set on the scheduled optimisers (None without a schedule)."""
    if not loop.schedule:
        return None
    lr = cosine_lr(run.step, total, run.config.lr, run.config.lr_final)
    for opt in loop.schedule:
        for g in opt.param_groups:
            g["lr"] = lr
    return lr


def _take_step(run: Run, loop: Loop, total: int, t0: float):
    """One step: the learning rate, the family's losses, the explosion check, the optimiser step and
    the new row of losses.csv (``run.rows``). Returns (losses, extras), or the message of a loss
    that exploded (nothing is applied then)."""
    lr = _set_lr(run, loop, total)
    losses, apply = loop.step(run.step)
    if not losses_ok(list(losses.values()), run.config.explode_threshold):
        return exploded(list(losses.values()), run.step, run.state_path, run.dir,
                        loop.shown(losses) if loop.shown else "")
    apply()
    run.step += 1
    extras = loop.extras(run.step) if loop.extras else {}
    run.elapsed = time.perf_counter() - t0
    named = {"step": run.step, **({"epoch": round(loop.epoch(run.step), 4)} if loop.epoch else {}),
             **{k: round(v, 6) for k, v in losses.items()}, **{k: round(v, 6) for k, v in extras.items()},
             **({"lr": lr} if loop.schedule else {}), "seconds": round(run.elapsed, 2)}
    run.rows.append(csv_row(run.fields, named))
    return losses, extras


def train_loop(run: Run, loop: Loop, total: int, max_steps=None, progress=True, logdir=None):
    """Train `run` to `total` steps (or `max_steps` more in this call) with the family's `loop`.

    Checkpoints every ``config.checkpoint_every`` seconds and at the end; SIGINT/SIGTERM/SIGHUP stop
    at the next step with a checkpoint (Interrupted, exit 130; resume with ``--resume``), a second
    one stops at once keeping the last checkpoint; a NaN/inf or too large loss stops the run
    keeping the last good checkpoint (UserError). See :func:`finish`."""
    from throwing.progress import bar as progress_bar

    stop_at = total if max_steps is None else min(total, run.step + max_steps)
    log = TrainLog(run.dir, run.fields, resume_step=run.step, logdir=logdir)
    bar = progress_bar(total=total, initial=run.step, desc=f"train {run.config.name}", unit="step",
                       quiet=not progress, smoothing=0.05, dynamic_ncols=True)
    checkpoints = _Checkpoints(run, loop)
    t0 = time.perf_counter() - run.elapsed
    stopped, interrupted = None, False
    try:
        with StopFlag() as stop:
            while run.step < stop_at:
                taken = _take_step(run, loop, total, t0)
                if isinstance(taken, str):
                    stopped = taken
                    break
                bar.update(1)
                log.row(run.rows[-1])
                if loop.heldout and log.enabled and loop.heldout[0].due(run.step, stop_at):
                    log.heldout(run.step, loop.heldout[1]())
                if loop.postfix and run.step % POSTFIX_EVERY == 0:
                    bar.set_postfix(loop.postfix(*taken))
                if stop.requested:
                    interrupted = True
                    break
                if checkpoints.due():
                    checkpoints.save()
    except KeyboardInterrupt:
        interrupted = True
        stopped = stopped or interrupted_hard(run.state_path)
    finally:
        bar.close()
        log.close()
    finish(run.dir, run.state_path, run.rows, run.fields, stopped, interrupted, run.step, total, checkpoints.save,
           lambda: loop.plot(run.dir / "losses.png", run.rows))
