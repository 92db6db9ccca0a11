"""The training loop and run directories shared by every training family.

:class:`Run` is a RUN_DIR and the state of its run (key, step, rows, resume); :func:`train_loop`
is the one loop: it owns the learning-rate schedule, the stop flag (SIGINT/SIGTERM/SIGHUP), the
checkpoint cadence, the explosion check, the progress bar, the logs and the interrupt messages. A
family supplies its loss and its state as a :class:`Loop` (zuko-style composition): each family's
``train()`` builds its networks, a :class:`Run` and a :class:`Loop`, and calls ``train_loop``.

A RUN_DIR holds ``state.pt`` (the full training state, for ``--resume``; tensors, plain
containers and numbers only, loaded with ``weights_only=True``), ``generator.pt`` (what
:func:`training.generators.load_generator` reads), ``config.json``, ``dataset_meta.json``,
``losses.csv`` and ``losses.png``. Every file is made in memory and written atomically
(:func:`throwing.fileio.write_bytes`): a write error (a full disk, a file-size limit) is a one-line
UserError and the file it would have replaced, the last checkpoint included, stays as it was.
"""

from __future__ import annotations

import contextlib
import contextvars
import csv
import dataclasses
import hashlib
import math
import os
import signal
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from throwing import fileio
from throwing.errors import Interrupted, UserError

from .generators import GENERATOR_FILE, STATE_FILE


#: Every file a training run writes in its RUN_DIR (checked against the command's inputs before any
#: work: a dataset named RUN_DIR/config.json must not be replaced by the run's config).
RUN_FILES = (GENERATOR_FILE, STATE_FILE, "config.json", "dataset_meta.json", "losses.csv", "losses.png", "base.pt",
             "evaluation.json", "evaluation.png")


#: How the messages of a run name its folder and its resumption: (the RUN_DIR flag, the resume
#: flag, what continues an interrupted run), as ``throwing train`` has them. ``throwing ablation``,
#: which trains into OUT_DIR/NAME and resumes by itself, sets its own with :func:`run_words`.
_WORDS = contextvars.ContextVar("throwing_run_words",
                                default=("--out", "--resume: ", "'throwing train --resume' and the same arguments"))


@contextlib.contextmanager
def run_words(out_flag: str, resume_prefix: str, resume_hint: str):
    """Meanwhile a run's messages name its folder `out_flag` (e.g. '--out-dir'), refusals of a resume
    start with `resume_prefix` ('' where the command resumes by itself) and an interrupted run says
    to continue with `resume_hint`."""
    token = _WORDS.set((out_flag, resume_prefix, resume_hint))
    try:
        yield
    finally:
        _WORDS.reset(token)


#: The signals that stop a run at the next step with a checkpoint (SIGHUP: a closed terminal).
STOP_SIGNALS = tuple(s for s in (signal.SIGINT, signal.SIGTERM, getattr(signal, "SIGHUP", None)) if s is not None)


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


def set_threads():
    """torch intra-op threads from THROWING_THREADS (default 1); returns the number."""
    import torch

    # One thread by default: these small networks gain little from a second thread, and on a
    # shared 2-core machine oversubscribed torch threads slow a run down by 10x (measured).
    from throwing.environment import threads

    n = threads()
    torch.set_num_threads(n)
    return n


def data_ranges(x):
    """Per-dimension (lo, hi) of the training motions (N, 33), widened where degenerate."""
    lo, hi = x.min(0), x.max(0)
    small = (hi - lo) < 1e-6
    lo, hi = np.where(small, lo - 1e-3, lo), np.where(small, hi + 1e-3, hi)
    return lo, hi


def data_fingerprint(x, landing):
    """Short hash of a dataset's motions (N, 33) and landings (N,): a resumed run must see the same data."""
    h = hashlib.sha256(np.ascontiguousarray(x, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(landing, dtype=np.float64).tobytes())
    return h.hexdigest()[:16]


def cosine_lr(step, total, lr, lr_final):
    """The learning rate at `step` of a cosine schedule from `lr` to `lr_final` over `total` steps
    (the flow, corrector and surrogate families)."""
    return lr_final + 0.5 * (lr - lr_final) * (1 + math.cos(math.pi * min(1.0, step / max(total, 1))))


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


def atomic_torch_save(path, obj):
    """torch.save `obj` to `path` atomically: serialised in memory, then written by
    :func:`throwing.fileio.write_bytes` (torch's own file writer turns a write error into a
    RuntimeError traceback); a write error is one line and the old file stays."""
    import io

    import torch

    buf = io.BytesIO()
    torch.save(obj, buf)
    fileio.write_bytes(path, buf.getbuffer())


def load_state(path):
    """A training state saved by :func:`atomic_torch_save`, with ``weights_only=True`` (a pickle
    that would run code is refused); UserError when unreadable."""
    st = fileio.load_torch(path, "training state")
    if not isinstance(st, dict) or "step" not in st or "key" not in st:
        raise UserError(f"training state {path} is not a training state of this project")
    return st


#: Largest step a training state may claim (far beyond any run; a tampered 10^15 is refused).
MAX_STEP = 10**9


def restore(path, st, n_fields, noise, **targets):
    """Load a training state `st` (from :func:`load_state`) into this run: each of `targets`
    (name in `st` -> a module or optimiser with ``load_state_dict``), the noise generator, and
    (step, elapsed, rows), each checked. A missing key, a wrong type, a step that is negative,
    not an integer or beyond :data:`MAX_STEP`, rows of the wrong width, or weights that do not fit
    the networks: a one-line UserError naming the file, never a traceback."""
    import numbers

    def bad(why):
        raise UserError(f"training state {path} is damaged or not this run's ({why}); "
                        f"start a new run (another {_WORDS.get()[0]}) or restore the file")

    for key in (*targets, "noise", "step", "elapsed", "rows"):
        if key not in st:
            bad(f"no '{key}'")
    step, elapsed, rows = st["step"], st["elapsed"], st["rows"]
    if isinstance(step, bool) or not isinstance(step, numbers.Integral) or not 0 <= step <= MAX_STEP:
        bad(f"step {step!r} is not an integer in [0, {MAX_STEP}]")
    if isinstance(elapsed, bool) or not isinstance(elapsed, numbers.Real) or not math.isfinite(elapsed) or elapsed < 0:
        bad(f"elapsed {elapsed!r} is not a time")
    if not isinstance(rows, (list, tuple)) or len(rows) > int(step):
        bad("rows is not a list of at most step rows")
    for r in rows:
        if not isinstance(r, (list, tuple)) or len(r) != n_fields or not all(
                isinstance(v, numbers.Real) and not isinstance(v, bool) for v in r):
            bad(f"a row is not {n_fields} numbers")
    for key, target in targets.items():
        if not isinstance(st[key], dict):
            bad(f"'{key}' is not a state dict")
        try:
            target.load_state_dict(st[key])
        except Exception as e:  # noqa: BLE001 -- any mismatch is the file's
            bad(f"'{key}' does not fit ({e.__class__.__name__})")
    try:
        noise.set_state(st["noise"])
    except Exception as e:  # noqa: BLE001
        bad(f"'noise' is not a generator state ({e.__class__.__name__})")
    return int(step), float(elapsed), [tuple(r) for r in rows]


def saved_step(path):
    """The step of the state at `path`, or None when there is none (or it is unreadable)."""
    try:
        return load_state(path)["step"]
    except Exception:  # noqa: BLE001
        return None


def same_run(saved_key: dict, key: dict, config_defaults: dict) -> bool:
    """Whether a saved run key ({config, spec_fingerprint, dataset, ...}) matches this run's.
    Config fields the saved run did not know yet (added to the code later) count as equal when
    they hold their default value (`config_defaults`), so a run started by an older version of
    the code still resumes."""
    if not isinstance(saved_key, dict) or saved_key.keys() != key.keys():
        return False
    old, new = saved_key.get("config"), key["config"]
    if not isinstance(old, dict) or set(old) - set(new):
        return False
    if any(old[f] != new[f] for f in old):
        return False
    if any(new[f] != config_defaults.get(f, object()) for f in set(new) - set(old)):
        return False
    return all(saved_key[k] == key[k] for k in key if k != "config")


def check_run_dir(run_dir, state_path, resume):
    """A RUN_DIR can be (re)used: a directory (or absent) in an existing folder, holding a state
    exactly when resuming. One-line UserError otherwise, before any work."""
    if run_dir.exists() and not run_dir.is_dir():
        raise UserError(f"{_WORDS.get()[0]} {run_dir} exists and is not a directory")
    if not run_dir.parent.is_dir():
        raise UserError(f"output directory {run_dir.parent} does not exist")
    if resume and not state_path.exists():
        raise UserError(f"--resume: {run_dir} holds no checkpoint ({state_path.name}); start without --resume")
    if not resume and state_path.exists():
        raise UserError(f"{run_dir} already holds a run; pass --resume to continue it or choose another "
                        f"{_WORDS.get()[0]}")


def generator_checkpoint(family, fmt, spec, arch, module, config, step, total, **fields) -> dict:
    """The dict of a generator.pt, common to every family (kind, family, format, spec and its
    fingerprint, architecture, CPU weights, config, steps) plus the family's own `fields`."""
    import dataclasses

    return {"format": fmt, "kind": "throwing-generator", "family": family, "spec_fingerprint": spec.fingerprint(),
            "spec": spec.to_dict(), "architecture": arch,
            "state_dict": {k: v.detach().cpu() for k, v in module.state_dict().items()},
            "config": dataclasses.asdict(config), "step": step, "total_steps": total, **fields}


def loss_figure(rows, points=200):
    """(array (n, columns), steps, smooth, fig, axes (2,)) for a loss figure of CSV rows, the columns
    smoothed by a moving average over len(rows) // points rows; None when there are no rows."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not rows:
        return None
    a = np.asarray(rows, dtype=np.float64)
    k = max(1, len(a) // points)
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), constrained_layout=True)
    return a, a[k - 1:, 0], lambda v: np.convolve(v, np.ones(k) / k, mode="valid"), fig, axes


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


def finish(run_dir, state_path, rows, fields, stopped, interrupted, step, total, save, plot):
    """The end of a training loop. `stopped` (a message: NaN loss, hard interrupt): keep the losses
    up to the last checkpoint and raise UserError. Otherwise save, draw the losses, and raise
    Interrupted (exit 130) when the run was interrupted."""
    if stopped:
        if rows:
            write_csv(run_dir / "losses.csv", [r for r in rows if r[0] <= (saved_step(state_path) or 0)], fields)
        raise UserError(stopped)
    save()
    plot()
    if interrupted:
        raise Interrupted(f"interrupted at step {step}/{total}; checkpoint saved, continue with "
                          f"{_WORDS.get()[2]}")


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


def write_csv(path, rows, fields):
    """losses.csv: the header `fields` and the rows, atomically (:func:`throwing.fileio.write_bytes`)."""
    import io

    text = io.StringIO(newline="")
    wr = csv.writer(text)
    wr.writerow(fields)
    wr.writerows(rows)
    fileio.write_bytes(path, text.getvalue().encode())


# ---------------------------------------------------------------- TensorBoard logs
#: Generator steps between two TensorBoard points of the losses (every step is in losses.csv).
TB_EVERY = 10
#: Steps between two measurements of the held-out landing error (and always at the end).
HELDOUT_EVERY = 500
#: Throws of that measurement (fixed targets and noise, so the curve is comparable over steps).
HELDOUT_N = 512


def tensorboard_available() -> bool:
    import importlib.util

    return importlib.util.find_spec("tensorboard") is not None


class TrainLog:
    """TensorBoard event files of a run (``RUN_DIR/tb`` unless ``logdir``): every loss column of
    losses.csv every :data:`TB_EVERY` steps under ``loss/``, and the held-out landing error under
    ``heldout/``. A resumed run purges the points after its checkpoint, so a curve never doubles
    back. Without the optional ``tensorboard`` package it writes nothing (``enabled`` False) unless
    a logdir was asked for, which is then a UserError."""

    def __init__(self, run_dir, fields, resume_step=0, logdir=None):
        self.fields = fields
        self.writer = None
        self.logdir = None
        if not tensorboard_available():
            if logdir is not None:
                raise UserError("--logdir needs the optional package tensorboard "
                                "(pip install 'throwing-cgan[tensorboard]')")
            return
        from torch.utils.tensorboard import SummaryWriter

        self.logdir = str(logdir if logdir is not None else os.path.join(str(run_dir), "tb"))
        # Points after the checkpoint (a run killed between two checkpoints) are purged on resume.
        self.writer = SummaryWriter(self.logdir, purge_step=resume_step + 1 if resume_step else None, flush_secs=30)

    @property
    def enabled(self) -> bool:
        return self.writer is not None

    def row(self, row):
        """One row of losses.csv (step first); written every TB_EVERY steps."""
        if self.writer is None or row[0] % TB_EVERY:
            return
        for name, value in zip(self.fields[1:], row[1:]):
            if name not in ("epoch", "seconds", "lr"):
                self.writer.add_scalar(f"loss/{name}", float(value), row[0])

    def heldout(self, step, metrics: dict):
        if self.writer is not None:
            for name, value in metrics.items():
                self.writer.add_scalar(f"heldout/{name}", float(value), step)

    def close(self):
        if self.writer is not None:
            self.writer.close()


class HeldOut:
    """The landing error of a fixed set of generated throws (targets spread over the target range,
    fixed noise): ``measure(motions)`` with ``motions(targets (n,)) -> (theta_init, weights)``
    returns {mean_error_pct, valid_pct} on the analytic backend (never released = landing at 0)."""

    def __init__(self, spec, n=HELDOUT_N):
        self.spec = spec
        lo, hi = spec.target_range
        self.targets = np.linspace(lo, hi, n)

    def measure(self, motions) -> dict:
        from throwing.analytic import simulate

        th, w = motions(self.targets)
        res = simulate(np.asarray(th, np.float64), np.asarray(w, np.float64), self.spec)
        x = np.where(np.asarray(res["released"]) & np.isfinite(res["landing_x"]), res["landing_x"], 0.0)
        return {"mean_error_pct": float(np.mean(np.abs(x - self.targets) / self.targets) * 100),
                "valid_pct": float(np.mean(res["valid"]) * 100)}

    def due(self, step, stop_at) -> bool:
        return step % HELDOUT_EVERY == 0 or step == stop_at


#: Largest TensorBoard event file read (a run of the paper's budget writes a few MB of them).
MAX_EVENT_BYTES = 256 * 1024 * 1024
#: Most event files read from one log folder, and their largest total size.
MAX_EVENT_FILES = 1000
MAX_EVENT_TOTAL_BYTES = 1024 ** 3


def event_files(logdir) -> list[Path]:
    """The TensorBoard event files of a log folder (the names TensorBoard reads: holding 'tfevents'),
    sorted; at most :data:`MAX_EVENT_FILES` (a one-line UserError beyond)."""
    logdir = Path(logdir)
    try:
        names = sorted(n for n in os.listdir(logdir) if "tfevents" in n)
    except OSError as e:
        raise UserError(f"TensorBoard folder {logdir} cannot be read: {e.strerror}") from None
    if len(names) > MAX_EVENT_FILES:
        raise UserError(f"TensorBoard folder {logdir} holds {len(names)} event files, more than "
                        f"{MAX_EVENT_FILES}")
    return [logdir / n for n in names]


def _complete_records(data: bytes, path) -> int:
    """The length of the complete TFRecords at the start of an event file's bytes. Each record is a
    length (8 bytes), its masked CRC-32C (4), the data and the data's CRC (4): a header whose CRC
    fails is no event file (refused in one line); a last record cut short (a writer killed in the
    middle) is left out."""
    import struct

    from tensorboard.compat.tensorflow_stub.pywrap_tensorflow import masked_crc32c

    pos = 0
    while len(data) - pos >= 12:
        header = data[pos:pos + 8]
        if masked_crc32c(header) != struct.unpack("<I", data[pos + 8:pos + 12])[0]:
            if pos == 0:
                raise UserError(f"{path} is not a TensorBoard event file (its first record is not one)")
            raise UserError(f"TensorBoard event file {path} is corrupt (a bad record at byte {pos})")
        end = pos + 12 + struct.unpack("<Q", header)[0] + 4
        if end > len(data):
            break
        pos = end
    return pos


def read_scalars(logdir, what=None) -> dict:
    """{tag: (steps (k,), values (k,))} of every scalar in a TensorBoard log folder.

    Only regular files are read, each of at most :data:`MAX_EVENT_BYTES` (a FIFO among the event
    files hung the reader), copied to a private folder up to their last complete record and read
    from there. UserError (one line) for an event file that is not a regular file, is too large, or
    is not TensorBoard's, and where the folder holds no scalar at all (truncated or random files;
    `what` names the run in that message)."""
    import tempfile

    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    total = 0
    with tempfile.TemporaryDirectory(prefix="throwing-tb-") as tmp:
        for path in event_files(logdir):
            data = fileio.read_regular(path, "TensorBoard event file", MAX_EVENT_BYTES)
            total += len(data)
            if total > MAX_EVENT_TOTAL_BYTES:
                raise UserError(f"the event files of {logdir} are more than "
                                f"{fileio.human_bytes(MAX_EVENT_TOTAL_BYTES)} together")
            n = _complete_records(data, path)
            if n:
                with open(Path(tmp) / path.name, "wb") as f:
                    f.write(data[:n])
        acc = EventAccumulator(tmp, size_guidance={"scalars": 0})
        acc.Reload()
        out = {}
        for tag in acc.Tags().get("scalars", []):
            ev = acc.Scalars(tag)
            out[tag] = (np.array([e.step for e in ev]), np.array([e.value for e in ev]))
    if not out:
        raise UserError(f"{what or logdir}: its TensorBoard files ({logdir}) hold no scalars (empty, truncated "
                        "or not event files)")
    return out


#: Largest losses.csv read (a paper-scale run writes about 20 MB).
MAX_CSV_BYTES = 256 * 1024 * 1024


def read_losses_csv(path) -> tuple[tuple[str, ...], list[tuple]]:
    """(fields, rows) of a run's losses.csv, read through :func:`throwing.fileio.read_regular` (a
    regular file of at most :data:`MAX_CSV_BYTES`) and checked: a header of names starting with
    ``step``, and every row as many finite numbers, its step a whole number >= 0. UserError (one
    line, naming the row) otherwise."""
    data = fileio.read_regular(path, "losses file", MAX_CSV_BYTES)
    try:
        lines = list(csv.reader(data.decode("utf-8").splitlines()))
    except (UnicodeDecodeError, csv.Error) as e:
        raise UserError(f"losses file {path} is not a CSV file ({type(e).__name__})") from None
    lines = [r for r in lines if r]
    if not lines:
        raise UserError(f"losses file {path} is empty (no header)")
    fields = tuple(f.strip() for f in lines[0])
    if fields[0] != "step" or not all(fields):
        raise UserError(f"losses file {path}: the header must name its columns, 'step' first")
    rows = []
    for i, r in enumerate(lines[1:], 2):
        if len(r) != len(fields):
            raise UserError(f"losses file {path}: line {i} has {len(r)} values, the header {len(fields)}")
        try:
            values = [float(v) for v in r]
        except ValueError:
            raise UserError(f"losses file {path}: line {i} holds a value that is not a number") from None
        if not all(map(math.isfinite, values)):
            raise UserError(f"losses file {path}: line {i} holds a value that is not finite")
        if values[0] < 0 or values[0] != int(values[0]) or values[0] > MAX_STEP:
            raise UserError(f"losses file {path}: line {i}: step {r[0]} is not a whole number in [0, {MAX_STEP}]")
        rows.append((int(values[0]), *values[1:]))
    return fields, rows


def csv_to_tensorboard(csv_path, logdir, fields=None):
    """TensorBoard event files (``loss/`` every TB_EVERY steps) from a losses.csv, for runs trained
    before the event files (the shipped ``paper``); returns logdir. `fields`: the column names
    (default the file's header; :func:`read_losses_csv` checks it)."""
    import threading

    header, rows = read_losses_csv(csv_path)
    failed, hook = [], threading.excepthook
    # TensorBoard writes from its own thread: a write error there (a full disk, ulimit -f) printed an
    # "Exception in thread" traceback beside the command's own line; it is the command's error now
    threading.excepthook = lambda a: failed.append(a.exc_value)
    try:
        log = TrainLog(None, tuple(fields) if fields is not None else header, logdir=logdir)
        for r in rows:
            log.row(r)
        log.close()
    except OSError as e:
        failed.append(e)
    finally:
        threading.excepthook = hook
    if failed:
        raise UserError(f"could not write the TensorBoard files converted from {csv_path}: {failed[0]}")
    return logdir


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


# ---------------------------------------------------------------- the loop
class Run:
    """A RUN_DIR and the state of its run: ``key`` (what a resumed run must match: config, spec,
    dataset, base), ``step``, ``elapsed``, ``rows`` (the losses.csv rows so far) and the parts saved
    in ``state.pt`` (modules and optimisers by name, and the noise generator).

    Creating one checks the folder (:func:`check_run_dir`), sets the torch threads and makes the
    folder; :meth:`begin` restores a resumed run or records a new one (config.json,
    dataset_meta.json). Errors are one-line UserErrors, before any work.
    """

    def __init__(self, run_dir, key: dict, fields, config):
        self.dir = Path(run_dir)
        self.state_path = self.dir / STATE_FILE
        self.key, self.fields, self.config = key, tuple(fields), config
        self.step, self.elapsed, self.rows = 0, 0.0, []
        self.parts, self.noise = {}, None
        self.threads = 0

    def open(self, resume: bool):
        """Check the folder (before any work) and make it; sets the torch threads."""
        self.resume = resume
        check_run_dir(self.dir, self.state_path, resume)
        self.threads = set_threads()
        self.dir.mkdir(exist_ok=True)
        return self

    def begin(self, noise, parts: dict, record: dict, dataset_meta: dict):
        """Resume into `parts` (state name -> module or optimiser) and `noise` (a torch.Generator), or
        write config.json (`record` plus the config, spec fingerprint and threads) and dataset_meta.json."""
        self.parts, self.noise = parts, noise
        if self.resume:
            st = load_state(self.state_path)
            defaults = dataclasses.asdict(type(self.config)())
            if not same_run(st["key"], self.key, defaults):
                what = "config, base, spec or dataset" if "base_sha256" in self.key else "config, spec or dataset"
                out_flag, prefix, _ = _WORDS.get()
                raise UserError(f"{prefix}{self.dir} was trained with another {what}; "
                                f"rerun with those or choose another {out_flag}")
            self.step, self.elapsed, self.rows = restore(self.state_path, st, len(self.fields), noise, **parts)
        else:
            fileio.save_json(self.dir / "config.json", {"config": dataclasses.asdict(self.config), **record,
                                                        "spec_fingerprint": self.key["spec_fingerprint"],
                                                        "threads": self.threads})
            fileio.save_json(self.dir / "dataset_meta.json", dataset_meta)

    def save_state(self):
        """state.pt (atomically) and losses.csv."""
        st = {"key": self.key, **{k: v.state_dict() for k, v in self.parts.items()},
              "noise": self.noise.get_state(), "step": self.step, "elapsed": self.elapsed, "rows": self.rows}
        atomic_torch_save(self.state_path, st)
        write_csv(self.dir / "losses.csv", self.rows, self.fields)


@dataclass
class Loop:
    """What a family supplies to :func:`train_loop`.

    Arguments:
        step: ``step(k) -> (values, apply)`` for the 0-based step k: computes the losses and their
            gradients; `values` (floats, the loss columns of losses.csv) are checked for NaN/inf and
            explosion before ``apply()`` takes the optimiser step(s).
        write_generator: ``write_generator(path, step)`` saves generator.pt at a checkpoint.
        plot: ``plot(path, rows)`` draws losses.png at the end.
        schedule: the optimisers whose learning rate follows the cosine from ``config.lr`` to
            ``config.lr_final`` (the lr is then a CSV column before ``seconds``); () keeps it constant.
        epoch: ``epoch(k) -> float`` after k steps, the CSV's second column; None: no such column.
        extras: ``extras(k) -> list`` of measured columns after the losses (not explosion-checked).
        postfix: ``postfix(values, extras) -> dict`` shown on the progress bar every 20 steps.
        heldout: (:class:`HeldOut`-like with ``due(step, stop_at)``, ``metrics() -> dict``) logged to
            TensorBoard when due.
        shown: ``shown(values) -> str``, the losses an explosion message quotes.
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


#: Steps between two updates of the progress bar's postfix.
POSTFIX_EVERY = 20


def train_loop(run: Run, loop: Loop, total: int, max_steps=None, progress=True, logdir=None):
    """Train `run` to `total` steps (or `max_steps` more in this call) with the family's `loop`.

    Checkpoints every ``config.checkpoint_every`` seconds and at the end; SIGINT/SIGTERM/SIGHUP stop
    at the next step with a checkpoint (Interrupted, exit 130; resume with ``--resume``), a second
    one stops at once keeping the last checkpoint; a NaN/inf or too large loss stops the run
    keeping the last good checkpoint (UserError). See :func:`finish`."""
    from throwing.progress import bar as progress_bar

    config = run.config
    stop_at = total if max_steps is None else min(total, run.step + max_steps)

    def save():
        try:
            run.save_state()
            loop.write_generator(run.dir / GENERATOR_FILE, run.step)
        except UserError as e:  # a write error (disk full, a file-size limit): the files written stay whole
            kept = saved_step(run.state_path)
            raise UserError(str(e) + ("" if kept is None else f"; the last checkpoint (step {kept}) is kept in "
                                                               f"{run.dir}")) from None
        nonlocal last_save
        last_save = time.perf_counter()

    log = TrainLog(run.dir, run.fields, resume_step=run.step, logdir=logdir)
    bar = progress_bar(total=total, initial=run.step, desc=f"train {config.name}", unit="step", quiet=not progress,
                       smoothing=0.05, dynamic_ncols=True)
    last_save = time.perf_counter()
    t0 = time.perf_counter() - run.elapsed
    stopped, interrupted = None, False
    try:
        with StopFlag() as stop:
            while run.step < stop_at:
                lr = None
                if loop.schedule:
                    lr = cosine_lr(run.step, total, config.lr, config.lr_final)
                    for opt in loop.schedule:
                        for g in opt.param_groups:
                            g["lr"] = lr
                values, apply = loop.step(run.step)
                if not losses_ok(values, config.explode_threshold):
                    stopped = exploded(values, run.step, run.state_path, run.dir,
                                       loop.shown(values) if loop.shown else "")
                    break
                apply()
                run.step += 1
                extras = loop.extras(run.step) if loop.extras else []
                run.elapsed = time.perf_counter() - t0
                run.rows.append((run.step, *([round(loop.epoch(run.step), 4)] if loop.epoch else []),
                                 *[round(v, 6) for v in values], *[round(v, 6) for v in extras],
                                 *([lr] if loop.schedule else []), round(run.elapsed, 2)))
                bar.update(1)
                log.row(run.rows[-1])
                if loop.heldout and log.enabled and loop.heldout[0].due(run.step, stop_at):
                    log.heldout(run.step, loop.heldout[1]())
                if loop.postfix and run.step % POSTFIX_EVERY == 0:
                    bar.set_postfix(loop.postfix(values, extras))
                if stop.requested:
                    interrupted = True
                    break
                if time.perf_counter() - last_save > config.checkpoint_every:
                    save()
    except KeyboardInterrupt:
        interrupted = True
        stopped = stopped or interrupted_hard(run.state_path)
    finally:
        bar.close()
        log.close()
    finish(run.dir, run.state_path, run.rows, run.fields, stopped, interrupted, run.step, total, save,
           lambda: loop.plot(run.dir / "losses.png", run.rows))

