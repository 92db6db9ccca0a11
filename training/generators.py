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
#: The generator every --checkpoint defaults to (chosen by the coverage battery; docs/reproduction.md).
DEFAULT_NAME = "flow-surrogate"
GENERATOR_FILE = "generator.pt"  # weights + normalisation + architecture (shipped)
STATE_FILE = "state.pt"  # full training state for --resume (not shipped)
#: Largest change of a motion (Euclidean, over its 33 numbers [rad]) in one refinement step.
REFINE_MAX_STEP = 0.1
#: Simulated motions one landing-refinement step costs per motion, as the suite counts evaluations:
#: one forward simulation for the landing plus one reverse-mode gradient pass for its Jacobian
#: (d landing / d x, 1 x 33), which costs about one more simulation (the cheap-gradient principle;
#: docs/reproduction.md, "Suite"). A black-box simulator would need 33 more (finite differences).
REFINE_STEP_EVALUATIONS = 2
#: Families by the ``family`` field of a checkpoint -> module with ``from_checkpoint(obj, path, device)``.
FAMILIES = {"cwgan-gp": "training.cgan", "flow": "training.flow", "corrected": "training.corrector",
            "surrogate": "training.surrogate"}


def shipped_names(existing_only=True) -> list[str]:
    """Names of the shipped generators (those whose files are present, by default)."""
    return [n for n, p in SHIPPED.items() if not existing_only or (p / GENERATOR_FILE).exists()]


@runtime_checkable
class GeneratorLike(Protocol):
    """What every user of a generator relies on (the search, the coverage battery, the suite, the
    environments, the service): any object with these members is a generator, trained or not
    (e.g. :class:`search.standin.StandInGenerator`). ``tests/test_generators.py`` holds every
    shipped family to it."""

    name: str
    family: str
    latent_dim: int
    target_range: tuple
    refine_steps: int

    def generate(self, z, target) -> tuple:
        """z (N, d) in [-1, 1], target (N,) or scalar [m] -> theta_init (N, 3), weights (N, 3, J)."""


class Generator:
    """Base of the trained families: metadata, batching, refinement.

    Subclasses implement :meth:`motion_vectors` (z (N, d), target (N,) -> x (N, 33) numpy).
    Attributes: family, name, latent_dim, target_range, spec_fingerprint, checkpoint (Path),
    meta (the checkpoint dict without weights), refine_steps, device.
    """

    family = "?"

    def __init__(self, meta: dict, path, device="cpu", spec: TaskSpec = DEFAULT_SPEC):
        self.meta = meta
        self.checkpoint = Path(path)
        self.name = meta.get("name") or str(self.checkpoint)
        self.device = device
        self.spec = spec
        self.latent_dim = int(meta["latent_dim"])
        self.target_range = tuple(float(v) for v in meta["target_range"])
        self.spec_fingerprint = meta["spec_fingerprint"]
        self.refine_steps = 0

    def motion_vectors(self, z, target):
        raise NotImplementedError

    def generate(self, z, target, batch_size=65536):
        """Motions for latent z (N, d) in [-1, 1] and target (N,) or scalar [m].

        Returns theta_init (N, 3) and weights (N, 3, J), float64 numpy; deterministic.
        """
        try:
            z = np.array(z, dtype=np.float64)  # a writable copy (torch warns on read-only arrays)
            target = np.array(np.broadcast_to(np.asarray(target, dtype=np.float64), (len(z),)))
        except (TypeError, ValueError):
            raise UserError("z must be an (N, d) array of numbers and target a number or (N,) numbers") from None
        if z.ndim != 2 or z.shape[1] != self.latent_dim:
            raise UserError(f"z must have shape (N, {self.latent_dim}), got {z.shape}")
        if not np.isfinite(z).all():
            raise UserError("z must be finite")
        if not (np.isfinite(target).all() and ((target > 0) & (target < 10)).all()):
            raise UserError(f"target must be finite distances in (0, 10) m (trained on {self.target_range}), "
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
    corrector and surrogate families): its ``temperature`` is the base's, and exists exactly when
    the base has one (load_generator checks it with hasattr)."""

    def __getattr__(self, name):
        if name == "temperature":
            return getattr(self.__dict__["base"], "temperature")
        raise AttributeError(name)

    def __setattr__(self, name, value):
        if name == "temperature":
            setattr(self.base, "temperature", value)
        else:
            super().__setattr__(name, value)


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
    if path.is_dir():
        path = path / GENERATOR_FILE
    if not path.exists():
        if name in SHIPPED:
            raise UserError(f"the shipped generator '{name}' ({path}) is not there "
                            f"(shipped: {', '.join(shipped_names()) or 'none'})")
        raise UserError(f"checkpoint {path} does not exist (a shipped name: {', '.join(shipped_names())}; "
                        "or a RUN_DIR from 'throwing train')")
    return path


def pick_device(name):
    """torch.device for --device (cpu or cuda); a one-line UserError if unavailable."""
    import torch

    if name not in ("cpu", "cuda"):
        raise UserError(f"unknown device '{name}' (choose cpu or cuda)")
    if name == "cuda" and not torch.cuda.is_available():
        raise UserError("--device cuda: no CUDA GPU is available here (use --device cpu)")
    return torch.device(name)


def load_checkpoint_dict(path, kind="throwing-generator") -> dict:
    """torch.load(weights_only=True) of a checkpoint dict, checked for its kind; UserError otherwise."""
    import torch

    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - any unreadable file is a user error here
        raise UserError(f"checkpoint {path} is corrupt or not a generator checkpoint ({e.__class__.__name__})") from None
    if not isinstance(obj, dict) or obj.get("kind") != kind:
        raise UserError(f"checkpoint {path} is not a throwing generator checkpoint")
    check_checkpoint_fields(obj, path)
    return obj


def check_checkpoint_fields(obj: dict, path, depth: int = 0):
    """The fields every checkpoint (and its base) must hold in shape: ``target_range`` two finite
    increasing numbers [m] inside (0, 10); ``architecture`` and ``config`` tables where present; every
    floating tensor finite (a NaN weight would make NaN motions). UserError naming the field."""
    import math

    import torch

    if depth > 4:
        raise UserError(f"checkpoint {path} is nested too deeply")
    tr = obj.get("target_range")
    ok = (isinstance(tr, (list, tuple)) and len(tr) == 2
          and all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in tr)
          and 0 < tr[0] < tr[1] < 10)
    if not ok:
        raise UserError(f"checkpoint {path}: 'target_range' must be two finite increasing distances [m], "
                        f"got {tr!r}"[:200])
    for key in ("architecture", "config"):
        if key in obj and obj[key] is not None and not isinstance(obj[key], dict):
            raise UserError(f"checkpoint {path}: '{key}' must be a table, got {type(obj[key]).__name__}")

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


def load_generator(checkpoint=None, device="cpu", spec: TaskSpec = DEFAULT_SPEC, refine_steps: int = 0,
                   temperature: float | None = None) -> Generator:
    """Load a trained generator of any family: a shipped name, a RUN_DIR, its generator.pt, or
    None for the default (:data:`DEFAULT_NAME`).

    temperature: for families with a base distribution (the flow), the scale of the base sample
    instead of the checkpoint's own (its name then ends in ``@T<value>``); None keeps it.

    Raises UserError (one line) on a missing/corrupt checkpoint, an unknown family, or one of
    another spec or architecture.
    """
    import importlib

    from throwing.errors import MAX_REFINE_STEPS, check_integer

    refine_steps = check_integer(refine_steps, "refine_steps", 0, MAX_REFINE_STEPS)
    path = resolve_checkpoint(checkpoint)
    obj = load_checkpoint_dict(path)
    family = obj.get("family", "cwgan-gp")
    if family not in FAMILIES:
        raise UserError(f"checkpoint {path} has unknown family '{family}' (known: {', '.join(FAMILIES)})")
    if obj.get("spec_fingerprint") != spec.fingerprint():
        raise UserError(f"checkpoint {path} was trained for another task spec "
                        f"({obj.get('spec_fingerprint')} != {spec.fingerprint()})")
    dev = pick_device(device)
    gen = importlib.import_module(FAMILIES[family]).from_checkpoint(obj, path, dev, spec)
    if checkpoint is None or str(checkpoint) in SHIPPED:
        gen.name = DEFAULT_NAME if checkpoint is None else str(checkpoint)
    gen.refine_steps = int(refine_steps)
    if temperature is not None:
        from throwing.errors import MAX_TEMPERATURE, check_number

        temperature = check_number(temperature, "temperature", 0, MAX_TEMPERATURE, lo_open=True)
        if not hasattr(gen, "temperature"):
            raise UserError(f"--temperature applies to generators with a base distribution (flow), "
                            f"not to {gen.family}")
        gen.temperature = float(temperature)
        gen.name = f"{gen.name}@T{float(temperature):g}"
    return gen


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
