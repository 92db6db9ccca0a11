"""What a generator is: the Protocol every user relies on (:class:`GeneratorLike`), the base of the
trained families (:class:`Generator`: metadata, options, batching, refinement), the base of the
families layered on a frozen generator (:class:`OnBase`), and the checks of their options."""

from __future__ import annotations

from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from throwing import fileio
from throwing.errors import (COUNT_MAX, MAX_REFINE_STEPS, MAX_TARGET_DISTANCE, MAX_TEMPERATURE, UserError,
                             check_integer, check_number, check_real_array)
from throwing.spec import DEFAULT_SPEC, TaskSpec

from .refinement import refine


@runtime_checkable
class GeneratorLike(Protocol):
    """What every user of a generator relies on (the search, the coverage battery, the suite, the
    environments, the service): any object with these members is a generator, trained or not
    (e.g. :class:`search.standin.StandInGenerator`). ``tests/test_generators.py`` holds every
    registered family to it. ``temperature`` is None for families without a base distribution."""

    name: str
    family: str
    latent_dim: int
    target_range: tuple
    refine_steps: int
    temperature: float | None

    def generate(self, z, target) -> tuple:
        """z (N, d) in [-1, 1], target (N,) or scalar [m] -> theta_init (N, 3), weights (N, 3, J)."""


class Generator:
    """Base of the trained families: metadata, batching, refinement. Immutable: every option is a
    constructor argument, and :meth:`replace` makes a generator with other options that shares
    this one's networks.

    Subclasses implement :meth:`motion_vectors` (z (N, d), target (N,) -> x (N, 33) numpy).

    Arguments:
        meta: the checkpoint dict without weights (``latent_dim``, ``target_range``, ``spec_fingerprint``).
        path: the checkpoint file it came from.
        device: the torch device its networks run on.
        spec: the task it was trained for.
        name: how results name it (default: the checkpoint's ``name`` field, else its path).
        refine_steps: landing-refinement steps after each generation (beyond the paper; 0: none).
        temperature: the scale of the base sample, for families that have one (else None).
    """

    family = "?"
    #: The options :meth:`replace` may change.
    OPTIONS = ("name", "refine_steps", "temperature")
    #: Whether the family has a base distribution whose scale ``temperature`` sets (the flow).
    HAS_TEMPERATURE = False

    def __init__(self, meta: dict, path, device="cpu", spec: TaskSpec = DEFAULT_SPEC, *, name: str | None = None,
                 refine_steps: int = 0, temperature: float | None = None):
        self.meta = meta
        self.checkpoint = Path(path)
        self.device = device
        self.spec = spec
        self.latent_dim = int(meta["latent_dim"])
        self.target_range = tuple(float(v) for v in meta["target_range"])
        self.spec_fingerprint = meta["spec_fingerprint"]
        self._name = name or meta.get("name") or str(self.checkpoint)
        self._refine_steps = check_refine_steps(refine_steps)
        self._temperature = None
        self._with_temperature(temperature)

    name = property(lambda self: self._name, doc="How results name this generator.")
    refine_steps = property(lambda self: self._refine_steps, doc="Landing-refinement steps after generation.")
    temperature = property(lambda self: self._temperature,
                           doc="The scale of the base sample (families with a base distribution), else None.")

    def replace(self, **options) -> "Generator":
        """A generator like this one with other :data:`OPTIONS` (sharing its networks), like
        :func:`dataclasses.replace`; a temperature where this family has none is a UserError."""
        import copy

        unknown = set(options) - set(self.OPTIONS)
        if unknown:
            raise UserError(f"replace() got unknown options {sorted(unknown)} (options: {', '.join(self.OPTIONS)})")
        new = copy.copy(self)
        if "name" in options:
            new._name = check_name(options["name"])
        if "refine_steps" in options:
            new._refine_steps = check_refine_steps(options["refine_steps"])
        if "temperature" in options:
            new._with_temperature(options["temperature"])
        return new

    def _with_temperature(self, temperature):
        """Set the temperature of a fresh copy (:meth:`replace`); families with a base distribution
        accept a number, the others only None."""
        if self.HAS_TEMPERATURE:
            self._temperature = check_temperature(temperature)
        elif temperature is not None:
            raise UserError(f"a temperature applies to generators with a base distribution (flow), "
                            f"not to {self.family}")

    def motion_vectors(self, z, target):
        raise NotImplementedError

    def generate(self, z, target, batch_size=65536):
        """Motions for latent z (N, d) in [-1, 1] and target (N,) or scalar [m].

        Returns theta_init (N, 3) and weights (N, 3, J), float64 numpy; deterministic.
        batch_size: rows per forward pass, an integer >= 1.
        """
        batch_size = check_integer(batch_size, "batch_size", 1, COUNT_MAX)
        z, target = self._checked_inputs(z, target)
        parts = [self.motion_vectors(z[i:i + batch_size], target[i:i + batch_size])
                 for i in range(0, len(z), batch_size)]
        x = np.concatenate(parts).astype(np.float64) if parts else np.zeros((0, self.spec.motion_dim))
        if self.refine_steps:
            x = refine(x, target, self.refine_steps, self.spec)
        th, w = fileio.unflatten(x, self.spec)
        return np.ascontiguousarray(th), np.ascontiguousarray(w)

    def _checked_inputs(self, z, target) -> tuple:
        """:meth:`generate`'s z (N, d) and target, checked and copied: z finite in [-1, 1] with N
        bounded (the motions' memory) before any copy, target one distance or N of them in
        (0, MAX_TARGET_DISTANCE) m, broadcast to (N,); writable copies (torch warns on read-only arrays)."""
        from throwing.backends import check_batch

        far = MAX_TARGET_DISTANCE

        z = np.array(check_real_array(z, "z", (None, self.latent_dim), finite=True, within=(-1.0, 1.0),
                                      rows=lambda n: check_batch(n, what="generating")))
        target = check_real_array(target, "target")
        if target.ndim > 1 or target.ndim == 1 and len(target) not in (1, len(z)):
            raise UserError(f"target must be a number or ({len(z)},) numbers, got shape {target.shape}")
        target = np.array(np.broadcast_to(target, (len(z),)))
        if not (np.isfinite(target).all() and ((target > 0) & (target < far)).all()):
            raise UserError(f"target must be finite distances in (0, {far:g}) m (trained on {self.target_range}), "
                            f"got {target.min() if len(target) else ''}..{target.max() if len(target) else ''}")
        return z, target

    def refine(self, x, target, steps):
        return refine(x, target, steps, self.spec)

    def torch_motions(self, z, target):
        """Differentiable motions: z (N, d) torch in [-1, 1], target (N,) torch [m] -> x (N, 33) torch,
        with gradients d x / d z (gradient-guided latent search, :mod:`search.gradient`). Layers that
        are not differentiable (exact projections) pass the gradient straight through; the landing
        refinement (``refine_steps``) is not applied. UserError where a family has none."""
        raise UserError(f"the {self.family} generator '{self.name}' has no differentiable path "
                        "(gradient search needs a cwgan-gp, flow, corrected or surrogate generator)")

    def __repr__(self):
        return f"<{self.family} generator {self.name} d={self.latent_dim}>"


class OnBase(Generator):
    """A generator that transforms the throws of a frozen base generator, ``self.base`` (the
    corrector and surrogate families): its temperature is the base's."""

    def __init__(self, base: Generator, meta: dict, path, device="cpu", spec: TaskSpec = DEFAULT_SPEC, **options):
        self.base = base  # before the options: its temperature is this generator's
        super().__init__(meta, path, device, spec, **{k: v for k, v in options.items() if k != "temperature"})

    temperature = property(lambda self: self.base.temperature, doc="The base's temperature.")

    def _with_temperature(self, temperature):
        if temperature is not None:
            self.base = self.base.replace(temperature=temperature)


def check_name(value, what="name") -> str:
    """A generator's name (how results name it): a non-empty one-line string of at most 1000
    characters; UserError naming `what` otherwise."""
    if not isinstance(value, str) or not value.strip() or len(value) > 1000 or "\n" in value or "\r" in value:
        shown = repr(value)[:60] if isinstance(value, str) else type(value).__name__
        raise UserError(f"{what} must be a non-empty one-line string (at most 1000 characters), got {shown}")
    return value


def check_refine_steps(value) -> int:
    """Landing-refinement steps: an integer in [0, MAX_REFINE_STEPS] (UserError naming ``refine_steps``)."""
    return check_integer(value, "refine_steps", 0, MAX_REFINE_STEPS)


def check_spec(spec, what="spec") -> TaskSpec:
    """The task spec argument: a :class:`TaskSpec` (UserError naming `what` otherwise)."""
    if not isinstance(spec, TaskSpec):
        raise UserError(f"{what} must be a TaskSpec, got {type(spec).__name__}")
    return spec


def check_temperature(value) -> float:
    """A temperature: a number in (0, MAX_TEMPERATURE] (UserError naming ``temperature`` otherwise)."""
    return float(check_number(value, "temperature", 0, MAX_TEMPERATURE, lo_open=True))
