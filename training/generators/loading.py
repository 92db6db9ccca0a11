"""Loading a generator of any family: a checkpoint (a shipped name, a RUN_DIR, a generator.pt, or a
dict already read) through its family's registered loader; lazily, where a caller may never need it;
and a frozen base for the families layered on one."""

from __future__ import annotations

from os import PathLike

from throwing import fileio
from throwing.errors import UserError
from throwing.spec import DEFAULT_SPEC, TaskSpec

from .base import Generator, check_name, check_refine_steps, check_spec, check_temperature
from .checkpoints import DEFAULT_NAME, SHIPPED, canonical_name, check_generator_dict, load_checkpoint_dict, resolve_checkpoint
from .device import pick_device
from .registry import FLOW_FAMILIES, check_families, checkpoint_family, family_loader


def from_dict(obj: dict, path, device="cpu", spec: TaskSpec = DEFAULT_SPEC, *, families=None,
              name: str | None = None, refine_steps: int = 0, temperature: float | None = None) -> Generator:
    """A generator from a checkpoint dict already read and checked (:func:`load_checkpoint_dict`;
    a base stored inside another checkpoint), through its family's registered loader.

    families: the families allowed here (default: every registered one); temperature: for families
    with a base distribution, the scale of its sample instead of the checkpoint's own (None keeps it).
    UserError (one line) on a dict that is no generator checkpoint (its kind, its fields:
    :func:`check_checkpoint_fields`), an unknown or unallowed family or another spec.
    """
    spec = check_spec(spec)
    allowed = check_families(families)
    if name is not None:
        name = check_name(name)
    check_generator_dict(obj, path)
    family = checkpoint_family(obj, path, allowed)
    if obj.get("spec_fingerprint") != spec.fingerprint():
        raise UserError(f"checkpoint {path} was trained for another task spec "
                        f"({obj.get('spec_fingerprint')} != {spec.fingerprint()})")
    return family_loader(family)(obj, path, device, spec, name=name, refine_steps=refine_steps,
                                 temperature=None if temperature is None else check_temperature(temperature))


def load_generator(checkpoint=None, device="cpu", spec: TaskSpec = DEFAULT_SPEC, refine_steps: int = 0,
                   temperature: float | None = None, families=None) -> Generator:
    """Load a trained generator of any family: a shipped name, a RUN_DIR, its generator.pt, or
    None for the default (:data:`DEFAULT_NAME`).

    refine_steps: landing-refinement steps after each generation (0: none).
    temperature: for families with a base distribution (the flow), the scale of the base sample
    instead of the checkpoint's own (its name then ends in ``@T<value>``); None keeps it.
    families: the families allowed (default: all; e.g. a base that must be a flow).

    Raises UserError (one line) on a missing/corrupt checkpoint, an unknown family, or one of
    another spec or architecture.
    """
    spec = check_spec(spec)
    check_families(families)
    refine_steps = check_refine_steps(refine_steps)
    if temperature is not None:
        temperature = check_temperature(temperature)
    if checkpoint is not None and not isinstance(checkpoint, (str, PathLike)):
        raise UserError(f"checkpoint must be a shipped name or a path, got {type(checkpoint).__name__}")
    path = resolve_checkpoint(checkpoint)
    obj = load_checkpoint_dict(path)
    shown = None if checkpoint is None else canonical_name(checkpoint)
    name = DEFAULT_NAME if shown is None else shown if shown in SHIPPED else None
    if temperature is not None:
        name = f"{name or obj.get('name') or path}@T{temperature:g}"
    return from_dict(obj, path, pick_device(device), spec, families=families, name=name,
                     refine_steps=refine_steps, temperature=temperature)


class LazyGenerator:
    """A generator loaded on first use: the planner answers from its archive without one (no torch
    import, no checkpoint read), and loads it only when a latent attempt runs. ``latent_dim``,
    ``target_range``, ``name`` and ``family`` come from the checkpoint's ``config.json`` (JSON; for a
    flow family the latent dimension is the spec's motion dimension); everything else from the loaded
    generator (:func:`load_generator` with the same arguments)."""

    def __init__(self, checkpoint=None, device="cpu", spec: TaskSpec = DEFAULT_SPEC, refine_steps: int = 0,
                 temperature: float | None = None):
        self._args = (checkpoint, device, spec, refine_steps, temperature)
        self._loaded = None
        path = resolve_checkpoint(checkpoint)
        config = fileio.load_json(path.parent / "config.json", "checkpoint config")
        family = config.get("family") if isinstance(config, dict) else None
        if family not in FLOW_FAMILIES:
            raise UserError(f"a lazy generator needs a flow family's checkpoint, got family {family!r}")
        self.family = family
        self.latent_dim = int(spec.motion_dim)
        self.target_range = tuple(spec.target_range)
        self.refine_steps = int(refine_steps)
        self.name = DEFAULT_NAME if checkpoint is None else str(checkpoint)

    @property
    def loaded(self):
        """The generator itself (loaded now if it was not)."""
        if self._loaded is None:
            checkpoint, device, spec, refine_steps, temperature = self._args
            self._loaded = load_generator(checkpoint, device, spec, refine_steps, temperature)
            self.target_range = tuple(self._loaded.target_range)
        return self._loaded

    def generate(self, z, target):
        return self.loaded.generate(z, target)

    def __getattr__(self, name):  # every other attribute is the loaded generator's
        if name.startswith("_"):
            raise AttributeError(name)
        return getattr(self.loaded, name)


def lazy_generator(checkpoint=None, device="cpu", spec: TaskSpec = DEFAULT_SPEC, refine_steps: int = 0,
                   temperature: float | None = None):
    """A :class:`LazyGenerator` where the checkpoint is a flow family's, else the loaded generator."""
    try:
        return LazyGenerator(checkpoint, device, spec, refine_steps, temperature)
    except UserError:
        return load_generator(checkpoint, device, spec, refine_steps, temperature)


def load_base(checkpoint, device="cpu", spec: TaskSpec = DEFAULT_SPEC, temperature: float | None = None,
              families=None) -> tuple:
    """(generator, its checkpoint dict, the file's short sha256) of a frozen base generator (the
    corrector's and the surrogate's), its file read once: the hash identifies the bytes loaded."""
    import hashlib

    path = resolve_checkpoint(checkpoint)
    data = fileio.read_regular(path, "checkpoint", fileio.MAX_TORCH_BYTES)
    obj = load_checkpoint_dict(path, data=data)
    gen = from_dict(obj, path, pick_device(device), spec, families=families, temperature=temperature)
    return gen, obj, hashlib.sha256(data).hexdigest()[:16]
