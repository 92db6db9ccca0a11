"""A training run's folder and its state: what a RUN_DIR holds, how a run starts, saves and resumes.

:class:`Run` is a RUN_DIR and the state of its run (key, step, rows, the parts saved in
``state.pt``). ``state.pt`` holds tensors, plain containers and numbers only and is loaded with
``weights_only=True``; :func:`restore` checks every part of it before a resumed run uses it.
Every file is made in memory and written atomically (:func:`throwing.fileio.write_bytes`): a
write error is a one-line UserError and the file it would have replaced stays as it was.
"""

from __future__ import annotations

import contextlib
import contextvars
import hashlib
import math
from pathlib import Path
from typing import NamedTuple

import numpy as np

from throwing import fileio
from throwing.contract import FieldError
from throwing.errors import UserError

from .generators import GENERATOR_FILE, STATE_FILE
from .run_config import saved_dict
from .run_csv import MAX_STEP, write_csv

#: Every file a training run writes in its RUN_DIR (checked against the command's inputs before any
#: work: a dataset named RUN_DIR/config.json must not be replaced by the run's config).
RUN_FILES = (GENERATOR_FILE, STATE_FILE, "config.json", "dataset_meta.json", "losses.csv", "losses.png", "base.pt",
             "evaluation.json", "evaluation.png")

class RunWords(NamedTuple):
    """How the messages of a run name its folder and its resumption."""

    out_field: str
    """The RUN_DIR field, e.g. 'out' (the command line shows its flag)."""
    resume_field: str | None
    """The field that resumes a run (None where the command resumes by itself)."""
    resume_hint: str
    """What continues an interrupted run."""


#: The words of ``throwing train``; ``throwing ablation``, which trains into OUT_DIR/NAME and
#: resumes by itself, sets its own with :func:`run_words`.
_WORDS = contextvars.ContextVar("throwing_run_words", default=RunWords(
    "out", "resume", "'throwing train --resume' and the same arguments"))


@contextlib.contextmanager
def run_words(out_field: str, resume_field: str | None, resume_hint: str):
    """Meanwhile a run's messages name its folder the field `out_field` (e.g. 'out_dir'), refusals of
    a resume name `resume_field` (None where the command resumes by itself) and an interrupted run
    says to continue with `resume_hint`."""
    token = _WORDS.set(RunWords(out_field, resume_field, resume_hint))
    try:
        yield
    finally:
        _WORDS.reset(token)


def current_words() -> RunWords:
    """The words the messages of a run use now (see :func:`run_words`)."""
    return _WORDS.get()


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


def run_key(config, spec, x, landing, **fields) -> dict:
    """What a resumed run must match: {config, spec_fingerprint, `fields` (e.g. family, base_sha256),
    dataset (size and :func:`data_fingerprint` of the motions `x` and landings)}, in that order."""
    return {"config": saved_dict(config), "spec_fingerprint": spec.fingerprint(), **fields,
            "dataset": {"size": len(x), "fingerprint": data_fingerprint(x, landing)}}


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


def _state_problem(st, n_fields, targets) -> str | None:
    """Why the plain parts of a training state `st` are damaged (a missing key, a step, time or
    rows of the wrong kind), or None when they are sound."""
    import numbers

    for key in (*targets, "noise", "step", "elapsed", "rows"):
        if key not in st:
            return f"no '{key}'"
    step, elapsed, rows = st["step"], st["elapsed"], st["rows"]
    if isinstance(step, bool) or not isinstance(step, numbers.Integral) or not 0 <= step <= MAX_STEP:
        return f"step {step!r} is not an integer in [0, {MAX_STEP}]"
    if isinstance(elapsed, bool) or not isinstance(elapsed, numbers.Real) or not math.isfinite(elapsed) or elapsed < 0:
        return f"elapsed {elapsed!r} is not a time"
    if not isinstance(rows, (list, tuple)) or len(rows) > int(step):
        return "rows is not a list of at most step rows"
    for r in rows:
        if not isinstance(r, (list, tuple)) or len(r) != n_fields or not all(
                isinstance(v, numbers.Real) and not isinstance(v, bool) for v in r):
            return f"a row is not {n_fields} numbers"
    return None


def restore(path, st, n_fields, noise, **targets):
    """Load a training state `st` (from :func:`load_state`) into this run: each of `targets`
    (name in `st` -> a module or optimiser with ``load_state_dict``), the noise generator, and
    (step, elapsed, rows), each checked. A missing key, a wrong type, a step that is negative,
    not an integer or beyond :data:`MAX_STEP`, rows of the wrong width, or weights that do not fit
    the networks: a one-line UserError naming the file, never a traceback."""

    def bad(why):
        out = current_words().out_field
        raise FieldError(out, f": training state {path} is damaged or not this run's ({why}); "
                              f"start a new run (another `{out}`) or restore the file")

    why = _state_problem(st, n_fields, targets)
    if why is not None:
        bad(why)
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
    return int(st["step"]), float(st["elapsed"]), [tuple(r) for r in st["rows"]]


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
    words = current_words()
    if run_dir.exists() and not run_dir.is_dir():
        raise FieldError(words.out_field, f"{run_dir} exists and is not a directory")
    if not run_dir.parent.is_dir():
        raise UserError(f"output directory {run_dir.parent} does not exist")
    if resume and not state_path.exists():
        raise FieldError(words.resume_field or words.out_field,
                         f": {run_dir} holds no checkpoint ({state_path.name}); start without `resume`")
    if not resume and state_path.exists():
        raise FieldError(words.out_field, f": {run_dir} already holds a run; pass `resume` to continue it or "
                                          "choose another")


def generator_checkpoint(family, fmt, spec, arch, module, config, step, total, **fields) -> dict:
    """The dict of a generator.pt, common to every family (kind, family, format, spec and its
    fingerprint, architecture, CPU weights, config, steps) plus the family's own `fields`."""
    return {"format": fmt, "kind": "throwing-generator", "family": family, "spec_fingerprint": spec.fingerprint(),
            "spec": spec.to_dict(), "architecture": arch,
            "state_dict": {k: v.detach().cpu() for k, v in module.state_dict().items()},
            "config": saved_dict(config), "step": step, "total_steps": total, **fields}


class Run:
    """A RUN_DIR and the state of its run: ``key`` (what a resumed run must match: config, spec,
    dataset, base), ``step``, ``elapsed``, ``rows`` (the losses.csv rows so far, in the order of
    ``fields``) and the parts saved in ``state.pt`` (modules and optimisers by name, and the noise
    generator).

    :meth:`open` checks the folder (:func:`check_run_dir`), sets the torch threads and makes the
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

    def record(self, arch: dict, data_path, device, **fields) -> dict:
        """What config.json holds beside the config: {architecture, `fields` (e.g. family, base),
        data, dataset, device}, in that order."""
        return {"architecture": arch, **fields, "data": str(data_path), "dataset": self.key["dataset"],
                "device": str(device)}

    def begin(self, noise, parts: dict, record: dict, dataset_meta: dict):
        """Resume into `parts` (state name -> module or optimiser) and `noise` (a torch.Generator), or
        write config.json (`record` plus the config, spec fingerprint and threads) and dataset_meta.json."""
        self.parts, self.noise = parts, noise
        if self.resume:
            st = load_state(self.state_path)
            if not same_run(st["key"], self.key, saved_dict(type(self.config)())):
                what = "config, base, spec or dataset" if "base_sha256" in self.key else "config, spec or dataset"
                words = current_words()
                raise FieldError(words.resume_field or words.out_field,
                                 f": {self.dir} was trained with another {what}; "
                                 f"rerun with those or choose another `{words.out_field}`")
            self.step, self.elapsed, self.rows = restore(self.state_path, st, len(self.fields), noise, **parts)
        else:
            fileio.save_json(self.dir / "config.json", {"config": saved_dict(self.config), **record,
                                                        "spec_fingerprint": self.key["spec_fingerprint"],
                                                        "threads": self.threads})
            fileio.save_json(self.dir / "dataset_meta.json", dataset_meta)

    def save_state(self):
        """state.pt (atomically) and losses.csv."""
        st = {"key": self.key, **{k: v.state_dict() for k, v in self.parts.items()},
              "noise": self.noise.get_state(), "step": self.step, "elapsed": self.elapsed, "rows": self.rows}
        atomic_torch_save(self.state_path, st)
        write_csv(self.dir / "losses.csv", self.rows, self.fields)
