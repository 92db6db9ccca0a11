"""The generator interface: what search, evaluation, coverage and refinement see of a generator.

Every family (the paper's cWGAN-GP in :mod:`training.cgan`, the conditional normalizing flow in
:mod:`training.flow`, the dataset stand-in in :mod:`search.standin`) offers the same three things:

- ``latent_dim`` -- d, the dimension of the latent z, always sampled as z ~ U[-1, 1]^d;
- ``target_range`` -- (lo, hi) [m], the flying distances it was trained on;
- ``generate(z (N, d), target (N,) or scalar [m]) -> theta_init (N, 3), weights (N, 3, J)``,
  float64 numpy, deterministic.

A family maps z ~ U[-1, 1]^d onto its own latent distribution (the flow: a standard normal by
the inverse normal CDF), so the paper's tanh-bounded CMA-ES search and the coverage battery
treat every family alike. :class:`Generator` adds what is common to the trained families:
checkpoint metadata, the optional landing refinement (beyond the paper), and batching.

Checkpoints are ``generator.pt`` files (a RUN_DIR holding one works too) of kind
``throwing-generator`` with a ``family`` field, loaded with ``weights_only=True``; the shipped
ones live in ``training/checkpoints/NAME`` and every ``--checkpoint`` takes their names.
"""

from __future__ import annotations

from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from throwing import fileio
from throwing.errors import UserError
from throwing.spec import DEFAULT_SPEC, TaskSpec

CHECKPOINT_DIR = Path(__file__).resolve().parent / "checkpoints"
#: Shipped generators by name (any --checkpoint also takes these names), best first.
SHIPPED = {name: CHECKPOINT_DIR / name
           for name in ("flow-surrogate", "flow-corrected", "flow", "default", "diverse", "paper")}
#: The generator every --checkpoint defaults to (chosen by the coverage battery; docs/generators.md, "One default").
DEFAULT_NAME = "flow-surrogate"
GENERATOR_FILE = "generator.pt"  # weights + normalisation + architecture (shipped)
STATE_FILE = "state.pt"  # full training state for --resume (not shipped)
#: Largest change of a motion (Euclidean, over its 33 numbers [rad]) in one refinement step.
REFINE_MAX_STEP = 0.1
#: Simulated motions one landing-refinement step costs per motion, as the suite counts evaluations:
#: one forward simulation for the landing plus one reverse-mode gradient pass for its Jacobian
#: (d landing / d x, 1 x 33), which costs about one more simulation (the cheap-gradient principle;
#: docs/search.md, "Suite"). A black-box simulator would need 33 more (finite differences).
REFINE_STEP_EVALUATIONS = 2
#: The registry of families: the ``family`` field of a checkpoint -> its loader, ``"module:function"``,
#: imported on first use (Gymnasium's entry points). A loader is called as
#: ``loader(obj, path, device, spec, name=..., refine_steps=..., temperature=...)`` with a checked
#: checkpoint dict (:func:`load_checkpoint_dict`) and returns a generator (:class:`GeneratorLike`).
#: Add a family with :func:`register_family`.
FAMILIES = {"cwgan-gp": "training.cgan:from_checkpoint", "flow": "training.flow:from_checkpoint",
            "corrected": "training.corrector:from_checkpoint", "surrogate": "training.surrogate:from_checkpoint"}


#: A family's name: letters, digits, '.', '_' and '-', starting with a letter or digit (at most 64).
_FAMILY_NAME = r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}"
#: An entry point: a dotted module path of identifiers, a colon, an identifier.
_ENTRY_POINT = r"[A-Za-z_]\w*(\.[A-Za-z_]\w*)*:[A-Za-z_]\w*"


def _check_family_name(family, what="family") -> str:
    import re


    if not isinstance(family, str) or not re.fullmatch(_FAMILY_NAME, family, re.ASCII):
        shown = repr(family) if isinstance(family, str) else type(family).__name__
        raise UserError(f"{what} must be a name of letters, digits, '.', '_' or '-' (at most 64), got {shown[:80]}")
    return family


def register_family(family: str, entry_point: str):
    """Register a generator family: checkpoints whose ``family`` field is `family` load through
    `entry_point` (``"module:function"``, see :data:`FAMILIES`). UserError (a
    ValueError) naming the argument where `family` is not a name (letters, digits, '.', '_', '-') or
    `entry_point` is not a dotted module path, a colon and an identifier; nothing is imported here."""
    import re

    _check_family_name(family)
    if not isinstance(entry_point, str) or not re.fullmatch(_ENTRY_POINT, entry_point, re.ASCII):
        shown = repr(entry_point) if isinstance(entry_point, str) else type(entry_point).__name__
        raise UserError(f"entry point must look like 'module:function' (a dotted module path, a colon, "
                        f"a name), got {shown[:80]}")
    FAMILIES[family] = entry_point


def family_module(family: str) -> str:
    """The module of a registered family (it also defines the family's ``CONFIGS`` and ``train``)."""
    return FAMILIES[family].partition(":")[0]


def family_loader(family: str):
    """The loader function of a registered family (imported now); UserError for an unknown family."""
    import importlib

    if not isinstance(family, str) or family not in FAMILIES:
        shown = family if isinstance(family, str) else type(family).__name__
        raise UserError(f"unknown generator family '{str(shown)[:60]}' (known: {', '.join(FAMILIES)})")
    entry = FAMILIES[family]
    module, _, attr = entry.partition(":")
    where = f"generator family '{family}': its entry point '{entry}'"
    try:
        loader = getattr(importlib.import_module(module), attr)
    except ModuleNotFoundError as e:
        raise UserError(f"{where} names a module that cannot be imported (no module named {e.name!r})") from None
    except AttributeError:
        raise UserError(f"{where} names nothing: module {module} has no attribute '{attr}'") from None
    except Exception as e:  # noqa: BLE001 -- the family's module failed to import
        why = (str(e).splitlines() or [""])[0][:160]
        raise UserError(f"{where}: importing {module} failed ({e.__class__.__name__}: {why})") from None
    if not callable(loader):
        raise UserError(f"{where} is not callable ({type(loader).__name__})")
    return loader


def shipped_names(existing_only=True) -> list[str]:
    """Names of the shipped generators (those whose files are present, by default)."""
    return [n for n, p in SHIPPED.items() if not existing_only or (p / GENERATOR_FILE).exists()]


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
        from throwing.errors import MAX_REFINE_STEPS, check_integer

        self.meta = meta
        self.checkpoint = Path(path)
        self.device = device
        self.spec = spec
        self.latent_dim = int(meta["latent_dim"])
        self.target_range = tuple(float(v) for v in meta["target_range"])
        self.spec_fingerprint = meta["spec_fingerprint"]
        self._name = name or meta.get("name") or str(self.checkpoint)
        self._refine_steps = check_integer(refine_steps, "refine_steps", 0, MAX_REFINE_STEPS)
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
            from throwing.errors import MAX_REFINE_STEPS, check_integer

            new._refine_steps = check_integer(options["refine_steps"], "refine_steps", 0, MAX_REFINE_STEPS)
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
        from throwing.backends import check_batch
        from throwing.errors import COUNT_MAX, check_integer, check_real_array

        batch_size = check_integer(batch_size, "batch_size", 1, COUNT_MAX)
        # N bounded (the motions' memory) before any copy; then a writable copy (torch warns on read-only arrays)
        z = np.array(check_real_array(z, "z", (None, self.latent_dim), finite=True, within=(-1.0, 1.0),
                                      rows=lambda n: check_batch(n, what="generating")))
        target = check_real_array(target, "target")
        if target.ndim > 1 or target.ndim == 1 and len(target) not in (1, len(z)):
            raise UserError(f"target must be a number or ({len(z)},) numbers, got shape {target.shape}")
        target = np.array(np.broadcast_to(target, (len(z),)))
        from throwing.errors import MAX_TARGET_DISTANCE as far

        if not (np.isfinite(target).all() and ((target > 0) & (target < far)).all()):
            raise UserError(f"target must be finite distances in (0, {far:g}) m (trained on {self.target_range}), "
                            f"got {target.min() if len(target) else ''}..{target.max() if len(target) else ''}")
        parts = [self.motion_vectors(z[i:i + batch_size], target[i:i + batch_size])
                 for i in range(0, len(z), batch_size)]
        x = np.concatenate(parts).astype(np.float64) if parts else np.zeros((0, self.spec.motion_dim))
        if self.refine_steps:
            x = refine(x, target, self.refine_steps, self.spec)
        th, w = fileio.unflatten(x, self.spec)
        return np.ascontiguousarray(th), np.ascontiguousarray(w)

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


def check_families(families) -> list:
    """The ``families`` argument: None (every registered one), one family's name or a list of them;
    UserError naming ``families`` otherwise."""
    if families is None:
        return list(FAMILIES)
    if isinstance(families, str):
        families = [families]
    elif not isinstance(families, (list, tuple, set, frozenset)):
        raise UserError(f"families must be a family's name or a list of them, got {type(families).__name__}")
    return [_check_family_name(f, "families") for f in families]


def check_spec(spec, what="spec") -> TaskSpec:
    if not isinstance(spec, TaskSpec):
        raise UserError(f"{what} must be a TaskSpec, got {type(spec).__name__}")
    return spec


def check_temperature(value) -> float:
    """A temperature: a number in (0, MAX_TEMPERATURE] (UserError naming ``temperature`` otherwise)."""
    from throwing.errors import MAX_TEMPERATURE, check_number

    return float(check_number(value, "temperature", 0, MAX_TEMPERATURE, lo_open=True))


def refine(x, target, steps, spec: TaskSpec = DEFAULT_SPEC):
    """Beyond the paper: Gauss-Newton steps on the landing through the differentiable analytic
    simulator (:class:`throwing.torchsim.TorchSim`, float64). Each step moves every motion
    x (N, 33) by the least-norm change that makes its linearised landing equal the target (N,);
    the shape of the throw (what the latent search selects for) is kept, its landing error
    shrinks. Each step is capped at :data:`REFINE_MAX_STEP`."""
    import torch

    from throwing.torchsim import TorchSim

    sim = TorchSim(spec, dtype=torch.float64)
    nj = spec.n_joints
    landing = lambda xt: sim(xt[:, :nj], xt[:, nj:].reshape(len(xt), nj, -1))["landing_x"]
    xt = torch.as_tensor(np.asarray(x), dtype=torch.float64)
    c = torch.as_tensor(np.asarray(target), dtype=torch.float64)
    return landing_steps(xt, c, landing, steps).numpy()


def landing_steps(x, target, landing, steps: int):
    """Gauss-Newton steps on a differentiable landing function: x (N, 33) torch, target (N,) [m],
    landing(x) -> (N,) [m]. Each step moves every motion by the least-norm change that makes its
    linearised landing equal its target, capped at :data:`REFINE_MAX_STEP`; returns x (no gradient).
    The one rule behind refinement (the simulator's landing) and the surrogate family's layers
    (a learned landing)."""
    import torch

    for _ in range(steps):
        x = x.detach().requires_grad_(True)
        with torch.enable_grad():
            value = landing(x)
            grad, = torch.autograd.grad(value.sum(), x)
        with torch.no_grad():
            step = torch.nan_to_num(((value - target) / (grad * grad).sum(1).clamp(min=1e-12))[:, None] * grad)
            # A flat landing gradient would ask for a huge move: cap each step's size.
            norm = step.norm(dim=1, keepdim=True)
            step = step * torch.clamp(REFINE_MAX_STEP / norm.clamp(min=1e-12), max=1.0)
            x = x - step
    return x.detach()


def checkpoint_files(checkpoint) -> list[Path]:
    """Every file loading `checkpoint` reads (its generator.pt and the base.pt beside it): what a
    command's outputs are checked against. Empty where the checkpoint does not resolve (the load
    reports that)."""
    try:
        path = resolve_checkpoint(checkpoint)
    except UserError:
        return []
    return [path, path.parent / "base.pt"]  # training.surrogate.BASE_FILE (no import of the family here)


def resolve_checkpoint(checkpoint) -> Path:
    """A shipped name, a RUN_DIR or a generator.pt -> the generator.pt path (UserError if absent)."""
    name = DEFAULT_NAME if checkpoint is None else str(checkpoint)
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


def pick_device(name):
    """torch.device for --device (cpu or cuda; a torch.device is taken as it is); a one-line
    UserError if unavailable."""
    import torch

    if isinstance(name, torch.device):
        return name
    if name not in ("cpu", "cuda"):
        raise UserError(f"unknown device '{name}' (choose cpu or cuda)")
    if name == "cuda" and not torch.cuda.is_available():
        raise UserError("--device cuda: no CUDA GPU is available here (use --device cpu)")
    return torch.device(name)


def load_checkpoint_dict(path, kind="throwing-generator", data: bytes | None = None) -> dict:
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


#: Bounds of a checkpoint's architecture, checked before any network is built from it: every size at
#: most MAX_ARCH_SIZE, every count of layers at most MAX_ARCH_LAYERS, and the parameters it implies
#: (about hidden^2 x depth x transforms) not far beyond the weights the file holds (a depth of 10^6 in a
#: small file asked for 256 GB).
MAX_ARCH_SIZE = 8192
MAX_ARCH_LAYERS = 64
_LAYER_KEYS = ("depth", "transforms", "passes", "bins")


def check_architecture_size(obj: dict, path):
    """UserError naming the field where a checkpoint's ``architecture`` asks for networks beyond
    :data:`MAX_ARCH_SIZE` / :data:`MAX_ARCH_LAYERS` or far beyond the size of its own weights."""
    import torch

    arch = obj.get("architecture")
    if not isinstance(arch, dict):
        return
    for k, v in arch.items():
        if isinstance(v, bool) or not isinstance(v, int):
            continue
        hi = MAX_ARCH_LAYERS if k in _LAYER_KEYS else MAX_ARCH_SIZE
        if not 0 <= v <= hi:
            raise UserError(f"checkpoint {path}: architecture '{k}' = {v} is outside [0, {hi}]")
    sd = obj.get("state_dict") if isinstance(obj.get("state_dict"), dict) else {}
    held = sum(v.numel() for v in sd.values() if isinstance(v, torch.Tensor))
    size = lambda k: arch[k] if isinstance(arch.get(k), int) and not isinstance(arch.get(k), bool) else 1
    implied = size("hidden") ** 2 * max(1, size("depth")) * max(1, size("transforms"))
    if implied > 4 * held + 1_000_000:
        raise UserError(f"checkpoint {path}: its architecture implies about {implied:,} weights, its file holds "
                        f"{held:,}")


def check_checkpoint_fields(obj: dict, path, depth: int = 0):
    """The fields every checkpoint (and its base) must hold in shape: ``target_range`` two finite
    increasing numbers [m] inside (0, 10); ``architecture`` and ``config`` tables where present; every
    floating tensor finite (a NaN weight would make NaN motions). UserError naming the field."""
    import torch

    from throwing.errors import check_target_range

    if depth > 4:
        raise UserError(f"checkpoint {path} is nested too deeply")
    tr = obj.get("target_range")
    check_target_range(tr, f"checkpoint {path}: 'target_range'")  # the one rule (the environments' too)
    for key in ("architecture", "config"):
        if key in obj and obj[key] is not None and not isinstance(obj[key], dict):
            raise UserError(f"checkpoint {path}: '{key}' must be a table, got {type(obj[key]).__name__}")
    check_architecture_size(obj, path)

    def walk(v, where):
        if isinstance(v, torch.Tensor):
            if v.is_floating_point() and not torch.isfinite(v).all():
                raise UserError(f"checkpoint {path}: '{where}' holds NaN or infinite values")
        elif isinstance(v, dict):
            for k, x in v.items():
                if k == "base" and isinstance(x, dict) and x.get("kind") == "throwing-generator":
                    check_checkpoint_fields(x, path, depth + 1)
                else:
                    walk(x, f"{where}.{k}" if where else str(k))
        elif isinstance(v, (list, tuple)):
            for i, x in enumerate(v[:100000]):
                walk(x, f"{where}[{i}]")

    walk(obj, "")
    # The data box a generator maps its outputs into (top-level lo/hi, the cWGAN-GP's buffers): a box
    # turned inside out would put motions outside the data, and the joint limits
    sd = obj.get("state_dict") if isinstance(obj.get("state_dict"), dict) else {}
    for where, box in (("lo/hi", (obj.get("lo"), obj.get("hi"))), ("norm_lo/norm_hi", (obj.get("norm_lo"),
                       obj.get("norm_hi"))), ("state_dict lo/hi", (sd.get("lo"), sd.get("hi")))):
        if box[0] is None or box[1] is None:
            continue
        try:
            lo, hi = (np.asarray(torch.as_tensor(b, dtype=torch.float64)) for b in box)
            ok = lo.shape == hi.shape and lo.ndim == 1 and bool((hi > lo).all())
        except (TypeError, ValueError, RuntimeError):
            ok = False
        if not ok:
            raise UserError(f"checkpoint {path}: '{where}' is not a box (each hi above its lo)")
    if "target_range" in sd:  # a copy of the field in the weights (the cWGAN-GP's buffer): the same range
        try:
            same = np.allclose(np.asarray(torch.as_tensor(sd["target_range"], dtype=torch.float64)).ravel(),
                               np.asarray(tr, dtype=np.float64), rtol=0, atol=1e-6)
        except (TypeError, ValueError, RuntimeError):
            same = False
        if not same:
            raise UserError(f"checkpoint {path}: the weights' target_range differs from its 'target_range' {tr}")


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
    if not isinstance(obj, dict):
        raise UserError(f"checkpoint {path} is not a throwing generator checkpoint (a dict), got {type(obj).__name__}")
    if obj.get("kind") != "throwing-generator":
        raise UserError(f"checkpoint {path} is not a throwing generator checkpoint "
                        f"(kind {str(obj.get('kind'))[:60]!r}, not 'throwing-generator')")
    check_checkpoint_fields(obj, path)
    family = obj.get("family", "cwgan-gp")
    if not isinstance(family, str) or family not in FAMILIES:
        raise UserError(f"checkpoint {path} has unknown family '{str(family)[:60]}' (known: {', '.join(FAMILIES)})")
    if family not in allowed:
        raise UserError(f"checkpoint {path} has family '{family}' (allowed here: {', '.join(allowed)})")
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
    from throwing.errors import MAX_REFINE_STEPS, check_integer

    spec = check_spec(spec)
    check_families(families)
    refine_steps = check_integer(refine_steps, "refine_steps", 0, MAX_REFINE_STEPS)
    if temperature is not None:
        temperature = check_temperature(temperature)
    from os import PathLike

    if checkpoint is not None and not isinstance(checkpoint, (str, PathLike)):
        raise UserError(f"checkpoint must be a shipped name or a path, got {type(checkpoint).__name__}")
    path = resolve_checkpoint(checkpoint)
    obj = load_checkpoint_dict(path)
    name = DEFAULT_NAME if checkpoint is None else str(checkpoint) if str(checkpoint) in SHIPPED else None
    if temperature is not None:
        name = f"{name or obj.get('name') or path}@T{temperature:g}"
    return from_dict(obj, path, pick_device(device), spec, families=families, name=name,
                     refine_steps=refine_steps, temperature=temperature)


#: The families whose latent space is the motion's own dimension (a flow, or layers on one).
FLOW_FAMILIES = ("flow", "corrected", "surrogate")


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


def sample_inputs(n, latent_dim, target=None, target_range=None, seed=0):
    """z ~ U[-1, 1]^d (n, d) and targets (n,) (fixed, or U[target_range]) from one seeded stream."""
    rng = np.random.default_rng(seed)
    z = rng.uniform(-1.0, 1.0, (n, latent_dim))
    t = np.full(n, float(target)) if target is not None else rng.uniform(*target_range, n)
    return z, t


def check_targets(targets, gen, allow_extrapolation=False):
    """Targets must be finite and inside the generator's range (unless extrapolation is allowed)."""
    lo, hi = gen.target_range
    t = np.asarray(targets, dtype=np.float64)
    if not np.isfinite(t).all():
        raise UserError("targets must be finite")
    if not allow_extrapolation and ((t < lo - 1e-12).any() or (t > hi + 1e-12).any()):
        raise UserError(f"target outside the range the generator was trained on [{lo}, {hi}] m "
                        "(pass --allow-extrapolation to generate anyway)")
