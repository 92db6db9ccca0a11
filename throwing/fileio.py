"""Motion and result files (.npz), written atomically, read with validation.

A MOTIONS file holds ``theta_init`` (N, 3) and ``weights`` (N, 3, J), float, radians;
any other arrays (``target``, ``z``, ...) are carried along. Metadata is stored as a
JSON string under ``meta``.
"""

from __future__ import annotations

import json
import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from .errors import UserError
from .spec import DEFAULT_SPEC, TaskSpec


def check_writable(path) -> Path:
    """Fail early (before any work) if `path` cannot be written."""
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise UserError(f"output path {path} is a directory")
    if not parent.is_dir():
        raise UserError(f"output directory {parent} does not exist")
    if not os.access(parent, os.W_OK):
        raise UserError(f"output directory {parent} is not writable")
    return path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write(path, write_fn, suffix=""):
    """Call write_fn(tmp_path) and move the result into place; never leaves a partial file."""
    path = check_writable(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp" + suffix, dir=path.parent or ".")
    os.close(fd)
    try:
        write_fn(tmp)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp creates 0600; give the file normal permissions
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def save_npz(path, meta: dict | None = None, **arrays):
    """Atomically write arrays (and a JSON `meta` dict) to an .npz file."""
    if meta is not None:
        arrays["meta"] = np.array(json.dumps(meta))

    def write(tmp):
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)

    return atomic_write(path, write)


def save_json(path, obj):
    def write(tmp):
        with open(tmp, "w") as f:
            json.dump(obj, f, indent=2)
            f.write("\n")

    return atomic_write(path, write)


def load_npz(path, what="file") -> dict:
    """All arrays of an .npz file as a dict (``meta`` decoded); UserError on any problem."""
    path = Path(path)
    if not path.exists():
        raise UserError(f"{what} {path} does not exist")
    try:
        with np.load(path, allow_pickle=False) as f:
            data = {k: f[k] for k in f.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as e:
        raise UserError(f"{what} {path} is not a readable .npz file ({e.__class__.__name__})") from None
    if "meta" in data:
        try:
            data["meta"] = json.loads(str(data["meta"]))
        except json.JSONDecodeError:
            raise UserError(f"{what} {path}: 'meta' is not valid JSON") from None
    return data


def check_motions(theta_init, weights, spec: TaskSpec = DEFAULT_SPEC, where="motions"):
    """Validate motion arrays; returns float64 copies. Raises UserError naming the problem."""
    for name, arr in (("theta_init", theta_init), ("weights", weights)):
        if not np.issubdtype(np.asarray(arr).dtype, np.floating):
            raise UserError(f"{where}: '{name}' must be a float array, got dtype {np.asarray(arr).dtype}")
    theta_init = np.asarray(theta_init, dtype=np.float64)
    weights = np.asarray(weights, dtype=np.float64)
    if theta_init.ndim != 2 or theta_init.shape[1] != spec.n_joints:
        raise UserError(f"{where}: 'theta_init' must have shape (N, {spec.n_joints}), got {theta_init.shape}")
    want = (len(theta_init), spec.n_joints, spec.n_primitives)
    if weights.shape != want:
        raise UserError(f"{where}: 'weights' must have shape {want}, got {weights.shape}")
    for name, arr in (("theta_init", theta_init), ("weights", weights)):
        if not np.isfinite(arr).all():
            raise UserError(f"{where}: '{name}' contains non-finite values")
    return theta_init, weights


def load_motions(path, spec: TaskSpec = DEFAULT_SPEC):
    """Read a MOTIONS file: returns (theta_init (N, 3), weights (N, 3, J), all arrays dict)."""
    data = load_npz(path, "motions file")
    for key in ("theta_init", "weights"):
        if key not in data:
            raise UserError(f"motions file {path} has no '{key}' array")
    th, w = check_motions(data["theta_init"], data["weights"], spec, where=f"motions file {path}")
    return th, w, data


def flatten(theta_init, weights):
    """(N, 3) + (N, 3, J) -> (N, 3 + 3 J) motion vectors."""
    return np.concatenate([theta_init, weights.reshape(len(weights), -1)], axis=1)


def unflatten(x, spec: TaskSpec = DEFAULT_SPEC):
    """(N, 3 + 3 J) motion vectors -> theta_init (N, 3), weights (N, 3, J)."""
    x = np.asarray(x)
    return x[:, : spec.n_joints], x[:, spec.n_joints:].reshape(len(x), spec.n_joints, spec.n_primitives)
