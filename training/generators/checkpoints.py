"""Checkpoint files: where the shipped generators live and how a name resolves to a file, and what a
checkpoint must hold before any network is built from it (its kind, its fields, its sizes).

Checkpoints are ``generator.pt`` files (a RUN_DIR holding one works too) of kind
``throwing-generator`` with a ``family`` field, loaded with ``weights_only=True``; the shipped
ones live in ``training/checkpoints/NAME`` and every ``--checkpoint`` takes their names.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from throwing import fileio
from throwing.errors import UserError, check_target_range

CHECKPOINT_DIR = Path(__file__).resolve().parents[1] / "checkpoints"
#: Shipped generators by name (any --checkpoint also takes these names), best first.
SHIPPED = {name: CHECKPOINT_DIR / name
           for name in ("flow-surrogate", "flow-corrected", "flow", "cgan", "diverse", "paper")}
#: Former names of shipped generators, still loaded for one release with a one-line notice
#: (``default`` was the accurate cWGAN-GP's name while the default generator was another).
RENAMED = {"default": "cgan"}
_noticed: set = set()


def canonical_name(name) -> str:
    """A shipped generator's present name for `name` (a former one prints a one-line notice on stderr,
    once per process); any other name or path as it is."""
    name = str(name)
    if name not in RENAMED:
        return name
    if name not in _noticed:
        import sys

        _noticed.add(name)
        print(f"throwing: note: the shipped generator '{name}' is now called '{RENAMED[name]}'; "
              f"'{name}' will stop working in the next release", file=sys.stderr)
    return RENAMED[name]
#: The generator every --checkpoint defaults to (chosen by the coverage battery; docs/generators.md, "One default").
DEFAULT_NAME = "flow-surrogate"
GENERATOR_FILE = "generator.pt"  # weights + normalisation + architecture (shipped)
STATE_FILE = "state.pt"  # full training state for --resume (not shipped)
#: The kind field of every generator checkpoint.
GENERATOR_KIND = "throwing-generator"

#: Bounds of a checkpoint's architecture, checked before any network is built from it: every size at
#: most MAX_ARCH_SIZE, every count of layers at most MAX_ARCH_LAYERS, and the parameters it implies
#: (about hidden^2 x depth x transforms) not far beyond the weights the file holds (a depth of 10^6 in a
#: small file asked for 256 GB).
MAX_ARCH_SIZE = 8192
MAX_ARCH_LAYERS = 64
_LAYER_KEYS = ("depth", "transforms", "passes", "bins")
#: Bases stored inside a checkpoint (a corrector's flow, ...) are followed this many levels deep at most.
_MAX_NESTING = 4


def shipped_names(existing_only=True) -> list[str]:
    """Names of the shipped generators (those whose files are present, by default)."""
    return [n for n, p in SHIPPED.items() if not existing_only or (p / GENERATOR_FILE).exists()]


def resolve_checkpoint(checkpoint) -> Path:
    """A shipped name, a RUN_DIR or a generator.pt -> the generator.pt path (UserError if absent)."""
    name = DEFAULT_NAME if checkpoint is None else canonical_name(checkpoint)
    path = SHIPPED[name] if name in SHIPPED else Path(name)
    try:
        if path.is_dir():
            path = path / GENERATOR_FILE
        exists = path.exists()
    except OSError as e:  # a name too long, a loop of links: the system's answer, in one line
        shown = (name[:60] + "...") if len(name) > 60 else name
        raise UserError(f"checkpoint {shown!r}: {e.strerror or e}") from None
    if not exists:
        if name in SHIPPED:
            raise UserError(f"the shipped generator '{name}' ({path}) is not there "
                            f"(shipped: {', '.join(shipped_names()) or 'none'})")
        raise UserError(f"checkpoint {path} does not exist (a shipped name: {', '.join(shipped_names())}; "
                        "or a RUN_DIR from 'throwing train')")
    return path


def checkpoint_files(checkpoint) -> list[Path]:
    """Every file loading `checkpoint` reads (its generator.pt and the base.pt beside it): what a
    command's outputs are checked against. Empty where the checkpoint does not resolve (the load
    reports that)."""
    try:
        path = resolve_checkpoint(checkpoint)
    except UserError:
        return []
    return [path, path.parent / "base.pt"]  # training.surrogate.BASE_FILE (no import of the family here)


def load_checkpoint_dict(path, kind=GENERATOR_KIND, data: bytes | None = None) -> dict:
    """torch.load(weights_only=True) of a checkpoint dict (from `data`, its bytes, where already read),
    checked for its kind; UserError otherwise."""
    try:
        obj = fileio.load_torch(path, "checkpoint", data)
    except UserError as e:
        raise UserError(str(e).replace("corrupt or unreadable", "corrupt or not a generator checkpoint")) from None
    if not isinstance(obj, dict) or obj.get("kind") != kind:
        raise UserError(f"checkpoint {path} is not a throwing generator checkpoint")
    check_checkpoint_fields(obj, path)
    return obj


def check_generator_dict(obj, path):
    """UserError where `obj`, read from `path`, is not a generator checkpoint dict: not a dict, another
    kind, or fields out of shape (:func:`check_checkpoint_fields`)."""
    if not isinstance(obj, dict):
        raise UserError(f"checkpoint {path} is not a throwing generator checkpoint (a dict), got {type(obj).__name__}")
    if obj.get("kind") != GENERATOR_KIND:
        raise UserError(f"checkpoint {path} is not a throwing generator checkpoint "
                        f"(kind {str(obj.get('kind'))[:60]!r}, not '{GENERATOR_KIND}')")
    check_checkpoint_fields(obj, path)


def _int_fields(arch: dict) -> dict:
    """The integer entries of an architecture table (bools are not sizes)."""
    return {k: v for k, v in arch.items() if isinstance(v, int) and not isinstance(v, bool)}


def check_architecture_size(obj: dict, path):
    """UserError naming the field where a checkpoint's ``architecture`` asks for networks beyond
    :data:`MAX_ARCH_SIZE` / :data:`MAX_ARCH_LAYERS` or far beyond the size of its own weights."""
    import torch

    arch = obj.get("architecture")
    if not isinstance(arch, dict):
        return
    sizes = _int_fields(arch)
    for k, v in sizes.items():
        hi = MAX_ARCH_LAYERS if k in _LAYER_KEYS else MAX_ARCH_SIZE
        if not 0 <= v <= hi:
            raise UserError(f"checkpoint {path}: architecture '{k}' = {v} is outside [0, {hi}]")
    held = sum(v.numel() for v in _state_dict(obj).values() if isinstance(v, torch.Tensor))
    size = lambda k: sizes.get(k, 1)
    implied = size("hidden") ** 2 * max(1, size("depth")) * max(1, size("transforms"))
    if implied > 4 * held + 1_000_000:
        raise UserError(f"checkpoint {path}: its architecture implies about {implied:,} weights, its file holds "
                        f"{held:,}")


def check_checkpoint_fields(obj: dict, path, depth: int = 0):
    """The fields every checkpoint (and its base) must hold in shape: ``target_range`` two finite
    increasing numbers [m] inside (0, 10); ``architecture`` and ``config`` tables where present; every
    floating tensor finite (a NaN weight would make NaN motions); a data box each of whose hi is
    above its lo; a copy of ``target_range`` in the weights equal to the field. UserError naming the field."""
    if depth > _MAX_NESTING:
        raise UserError(f"checkpoint {path} is nested too deeply")
    # the one rule for a target range (the environments' too)
    check_target_range(obj.get("target_range"), f"checkpoint {path}: 'target_range'")
    for key in ("architecture", "config"):
        if key in obj and obj[key] is not None and not isinstance(obj[key], dict):
            raise UserError(f"checkpoint {path}: '{key}' must be a table, got {type(obj[key]).__name__}")
    check_architecture_size(obj, path)
    _check_finite(obj, path, depth)
    _check_data_boxes(obj, path)
    _check_weights_target_range(obj, path)


def _state_dict(obj: dict) -> dict:
    """A checkpoint's ``state_dict`` where it is a table, else an empty one."""
    return obj.get("state_dict") if isinstance(obj.get("state_dict"), dict) else {}


def _check_finite(obj: dict, path, depth: int):
    """UserError naming the first tensor of `obj` (tables and lists walked) that holds NaN or
    infinite values; a base checkpoint stored inside it is checked as a checkpoint of its own."""
    import torch

    def walk(v, where):
        if isinstance(v, torch.Tensor):
            if v.is_floating_point() and not torch.isfinite(v).all():
                raise UserError(f"checkpoint {path}: '{where}' holds NaN or infinite values")
        elif isinstance(v, dict):
            for k, x in v.items():
                if k == "base" and isinstance(x, dict) and x.get("kind") == GENERATOR_KIND:
                    check_checkpoint_fields(x, path, depth + 1)
                else:
                    walk(x, f"{where}.{k}" if where else str(k))
        elif isinstance(v, (list, tuple)):
            for i, x in enumerate(v[:100000]):
                walk(x, f"{where}[{i}]")

    walk(obj, "")


def _as_float64(value) -> np.ndarray:
    """A tensor, list or array as float64 numpy (TypeError, ValueError or RuntimeError where it is none)."""
    import torch

    return np.asarray(torch.as_tensor(value, dtype=torch.float64))


def _check_data_boxes(obj: dict, path):
    """The data box a generator maps its outputs into (top-level lo/hi, norm_lo/norm_hi, the cWGAN-GP's
    buffers) must be a box: a box turned inside out would put motions outside the data and the joint
    limits. UserError naming the box."""
    sd = _state_dict(obj)
    for where, box in (("lo/hi", (obj.get("lo"), obj.get("hi"))),
                       ("norm_lo/norm_hi", (obj.get("norm_lo"), obj.get("norm_hi"))),
                       ("state_dict lo/hi", (sd.get("lo"), sd.get("hi")))):
        if box[0] is None or box[1] is None:
            continue
        try:
            lo, hi = (_as_float64(b) for b in box)
            ok = lo.shape == hi.shape and lo.ndim == 1 and bool((hi > lo).all())
        except (TypeError, ValueError, RuntimeError):
            ok = False
        if not ok:
            raise UserError(f"checkpoint {path}: '{where}' is not a box (each hi above its lo)")


def _check_weights_target_range(obj: dict, path):
    """A copy of ``target_range`` in the weights (the cWGAN-GP's buffer) must be the same range."""
    sd, tr = _state_dict(obj), obj.get("target_range")
    if "target_range" not in sd:
        return
    try:
        same = np.allclose(_as_float64(sd["target_range"]).ravel(), np.asarray(tr, dtype=np.float64),
                           rtol=0, atol=1e-6)
    except (TypeError, ValueError, RuntimeError):
        same = False
    if not same:
        raise UserError(f"checkpoint {path}: the weights' target_range differs from its 'target_range' {tr}")
