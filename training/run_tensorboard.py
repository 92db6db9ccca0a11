"""A run's TensorBoard logs: written while it trains, read back (bounded and checked) to draw them.

:class:`TrainLog` writes every loss column of losses.csv every :data:`TB_EVERY` steps under
``loss/`` and the held-out metrics under ``heldout/``; :func:`read_scalars` reads a log folder back
(regular files only, each bounded, a record cut short left out); :func:`csv_to_tensorboard` makes
the event files of a run trained before them from its losses.csv. TensorBoard is optional: without
it a run writes no event files.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from throwing import fileio
from throwing.errors import UserError
from throwing.contract import FieldError

from .run_csv import read_losses_csv

#: Generator steps between two TensorBoard points of the losses (every step is in losses.csv).
TB_EVERY = 10


def tensorboard_available() -> bool:
    """Whether the optional package tensorboard is installed (nothing is imported)."""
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
                raise FieldError("logdir", "needs the optional package tensorboard "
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
        """One row of losses.csv (its values in the order of ``fields``); written every TB_EVERY steps."""
        named = dict(zip(self.fields, row))
        step = named["step"]
        if self.writer is None or step % TB_EVERY:
            return
        for name, value in named.items():
            if name not in ("step", "epoch", "seconds", "lr"):
                self.writer.add_scalar(f"loss/{name}", float(value), step)

    def heldout(self, step, metrics: dict):
        if self.writer is not None:
            for name, value in metrics.items():
                self.writer.add_scalar(f"heldout/{name}", float(value), step)

    def close(self):
        if self.writer is not None:
            self.writer.close()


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
