"""Beyond the paper: a flow with a learned landing surrogate and exact limit layers (family ``surrogate``).

The generator is

    G(z, p_g) = P( N( ... P( N( x ) ) ) ),   x = F(z, p_g) the frozen base's motion (the flow),

with ``newton_steps`` pairs of layers, then one last P:

- N, a Gauss-Newton step on a *learned* landing: x <- x - (L(x) - p_g) grad L / |grad L|^2
  (:func:`training.generators.landing_steps`, the rule landing refinement uses with the
  simulator), where L is an MLP trained to predict the analytic simulator's landing x [m] of a
  motion;
- P, the exact projection onto Table I and contact at t = 0
  (:class:`throwing.torchsim.LimitProjection`): both are linear in the motion.

No simulator runs at generation time: L is a network, P is the motion model's kinematics. Why
this and not a corrector network: the base's throws that an obstacle in front asks for sit in
its tails (T = 1), where a corrector's one-shot correction is 2x less accurate than on the bulk
(docs/generators.md, "Coverage against accuracy"), while a surrogate is a plain regression
with a dense target (the landing of every sample) and a Newton step on it inherits the
simulator's geometry. Each layer moves a throw by the least change that fixes what it fixes, so
the families of throws the base holds stay where they are.

L is trained by regression (L1, Adam, cosine decay) on base samples at ``sample_temperatures``
and the dataset's throws, landings from :class:`throwing.torchsim.TorchSim`; released throws
in contact at t = 0 landing in [``landing_min``, ``landing_max``] are kept (by default all).

Train with ``throwing train --config flow-surrogate --data DATA.npz --out RUN_DIR [--base
NAME|RUN_DIR]``; RUN_DIR gets the base's checkpoint as base.pt beside generator.pt (copy both).
"""

from __future__ import annotations

import hashlib
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from throwing import fileio
from throwing.errors import UserError
from throwing.spec import DEFAULT_SPEC, TaskSpec

from . import runs
from .generators import (Generator, OnBase, from_dict, landing_steps, load_base, load_checkpoint_dict,
                         pick_device)
from .run_config import RunConfig
from .train_data import load_training_data

FAMILY = "surrogate"
CHECKPOINT_FORMAT = 1
#: The base flow's checkpoint, stored beside generator.pt (and named in it with its sha256), so that
#: neither file is large: a shipped file stays under the repository's 8 MB limit.
BASE_FILE = "base.pt"
#: Size of the held-out split of the surrogate's samples (its test error is logged).
TEST_SAMPLES = 20_000
#: Base samples generated per call while the training set is made.
SAMPLE_CHUNK = 8192


@dataclass(frozen=True)
class SurrogateConfig(RunConfig):
    """Hyperparameters of one surrogate training run (all of them, with ``checkpoint_every`` and
    ``explode_threshold`` from :class:`training.run_config.RunConfig`; stored in RUN_DIR/config.json)."""

    name: str = "flow-surrogate"
    """Name of the config."""
    base: str = "flow"
    """The generator whose throws are corrected: a shipped name, a RUN_DIR or a generator.pt
    (frozen). The shipped `flow-surrogate` uses the likelihood-only flow (docs/generators.md, "A learned landing surrogate")."""
    sample_temperatures: tuple = (1.0, 1.2)
    """Temperatures of the base's samples in the training set (flow bases)."""
    sample_counts: tuple = (300_000, 100_000)
    """Base samples at each of those temperatures (targets U[target range])."""
    landing_min: float = -5.0
    """Samples landing nearer than this [m] are left out of the regression (the default keeps
    every released throw: those that drop the ball early teach L where its landing falls short)."""
    landing_max: float = 5.0
    """Samples landing farther than this [m] are left out of the regression."""
    hidden: int = 512
    """Width of the surrogate's hidden layers."""
    depth: int = 4
    """Hidden layers of the surrogate."""
    steps: int = 20_000
    """Optimiser steps (``epochs`` scales them: steps * epochs)."""
    epochs: float = 1.0
    """Scale of ``steps`` (what `throwing train --epochs` sets)."""
    batch_size: int = 1024
    """Samples per step."""
    lr: float = 1e-3
    """Adam learning rate at the start; cosine decay to ``lr_final``."""
    lr_final: float = 1e-5
    """Learning rate at the last step."""
    newton_steps: int = 3
    """Generation: pairs of layers (projection, surrogate Newton step) after the base."""
    projection_slack: float = 0.005
    """Generation: margin of the projection inside Table I, as a fraction of each limit's range."""
    final_slack: float = 0.001
    """Generation: margin of the last projection."""
    projection_iters: int = 10
    """Generation: iterations of each projection."""
    temperature: float | None = 0.9
    """Generation: the temperature of a flow base (stored in the checkpoint; None: the base's own)."""
    seed: int = 0
    """Seed of initialisation, base samples and batches (declared here: it comes before
    ``test_every`` in the saved config)."""
    test_every: int = 1000
    """Steps between measurements of the surrogate's error on its held-out samples."""

    def total_steps(self, n_data: int = 0) -> int:
        """Optimiser steps: round(steps * epochs), at least 1 (the dataset's size does not count)."""
        return max(1, int(round(self.steps * self.epochs)))

    def architecture(self, spec: TaskSpec = DEFAULT_SPEC) -> dict:
        return {"features": spec.motion_dim, "hidden": self.hidden, "depth": self.depth}


CONFIGS = {
    # The shipped recipe (docs/generators.md, "A learned landing surrogate").
    "flow-surrogate": SurrogateConfig(),
    # A small budget for smoke runs and tests of the plumbing.
    "surrogate-quick": SurrogateConfig(name="surrogate-quick", sample_counts=(4000, 1000), hidden=32, depth=2,
                                       steps=200, batch_size=128, test_every=50),
}
DEFAULT_CONFIG = "flow-surrogate"
CSV_FIELDS = ("step", "loss", "test_mae", "lr", "seconds")


# ====================================================================== model
def build_net(arch: dict):
    """The surrogate MLP: standardised motion (33) -> landing x minus ``offset`` [m]."""
    import torch

    n, h, d = int(arch["features"]), int(arch["hidden"]), int(arch["depth"])
    layers, width = [], n
    for _ in range(d):
        layers += [torch.nn.Linear(width, h), torch.nn.SiLU()]
        width = h
    layers.append(torch.nn.Linear(width, 1))
    return torch.nn.Sequential(*layers)


class Landing:
    """L(x) [m] for motions x (N, 33) torch (differentiable): net((x - mean) / std) + offset."""

    def __init__(self, net, mean, std, offset, device="cpu"):
        import torch

        t = lambda a: torch.as_tensor(np.asarray(a, dtype=np.float64), dtype=torch.float32, device=device)
        self.net, self.mean, self.std, self.offset = net, t(mean), t(std), float(offset)

    def __call__(self, x):
        return self.net((x - self.mean) / self.std)[:, 0] + self.offset


def layers(x, target, landing: Landing, project, newton_steps, slack, final_slack, iters):
    """The generator's layers after the base: (P, N) x newton_steps, then P. x (N, 33) torch."""
    for _ in range(int(newton_steps)):
        x = project(x, slack, iters)
        x = landing_steps(x, target, landing, 1)
    return project(x, final_slack, iters)


# ====================================================================== training
def training_set(base, x_data, config: SurrogateConfig, spec: TaskSpec, sim, seed: int):
    """(motions (M, 33) float32 torch, landings (M,)) for the regression: base samples at each
    temperature and the data's throws, kept where released, in contact at t = 0 and landing in
    [landing_min, landing_max]; shuffled by ``seed``."""
    import torch

    rng = np.random.default_rng(seed)
    parts = []
    tlo, thi = base.target_range
    for temperature, count in zip(config.sample_temperatures, config.sample_counts):
        at = base.replace(temperature=temperature)
        z = rng.uniform(-1, 1, (int(count), base.latent_dim))
        tg = rng.uniform(tlo, thi, int(count))
        parts += [at.motion_vectors(z[i:i + SAMPLE_CHUNK], tg[i:i + SAMPLE_CHUNK])
                  for i in range(0, int(count), SAMPLE_CHUNK)]
    x = torch.as_tensor(np.concatenate(parts + [x_data]), dtype=torch.float64)
    nj = spec.n_joints
    land, keep = [], []
    with torch.no_grad():
        for i in range(0, len(x), SAMPLE_CHUNK):
            xb = x[i:i + SAMPLE_CHUNK]
            out = sim(xb[:, :nj], xb[:, nj:].reshape(len(xb), nj, -1))
            lx = out["landing_x"]
            land.append(lx)
            keep.append(out["released"] & (out["margin0"] >= 0) & (lx >= config.landing_min)
                        & (lx <= config.landing_max) & torch.isfinite(lx))
    land, keep = torch.cat(land), torch.cat(keep)
    x, land = x[keep].float(), land[keep].float()
    perm = torch.randperm(len(x), generator=torch.Generator().manual_seed(seed))
    return x[perm], land[perm]


def train(data_path, run_dir, config: SurrogateConfig, resume=False, device="cpu", spec: TaskSpec = DEFAULT_SPEC,
          progress=True, max_steps=None, evaluate_after=True, logdir=None):
    """Train the landing surrogate for ``config.base`` on a dataset file; writes RUN_DIR (see training.runs).

    max_steps: stop (with a checkpoint) after this many steps in this call (the run is resumable).
    """
    if len(config.sample_temperatures) != len(config.sample_counts):
        raise UserError("sample_temperatures and sample_counts must have the same length")
    x_data, landing, dmeta = load_training_data(data_path, spec)
    dev = pick_device(device)
    base, base_obj, base_sha = load_base(config.base, dev, spec)
    if base.temperature is None:
        raise UserError(f"the surrogate family needs a base with a base distribution (flow), not {base.family}")
    key = runs.run_key(config, spec, x_data, landing, family=FAMILY, base_sha256=base_sha)
    run = runs.Run(run_dir, key, CSV_FIELDS, config).open(resume)
    sur = SurrogateTraining(config, spec, base, x_data, landing, dev)
    run.begin(sur.noise, {"net": sur.model.net, "opt": sur.opt},
              run.record(sur.arch, data_path, dev, family=FAMILY,
                         base={"name": config.base, "family": base.family, "sha256": base_sha}), dmeta)
    sur.prepare(run.dir, base_obj, x_data, resume)
    loop = runs.Loop(step=sur.step, write_generator=sur.write_generator,
                     plot=lambda path, rows: plot_losses(path, rows, config), schedule=(sur.opt,), extras=sur.test_mae,
                     postfix=lambda _, e: dict(test=f"{e['test_mae'] * 100:.2f}cm"))
    runs.train_loop(run, loop, sur.total, max_steps, progress, logdir)
    return runs.summary(run.dir, FAMILY, config, run.step, sur.total, run.elapsed, evaluate_after, spec, device)


class SurrogateTraining:
    """The state of one surrogate run: the frozen base, the surrogate L and its optimiser, the noise
    generator (on the CPU) and (after :meth:`prepare`) the regression's samples, their first
    ``test`` held out; :meth:`step` is one step. L is made right after ``torch.manual_seed(config.seed)``."""

    def __init__(self, config: SurrogateConfig, spec: TaskSpec, base, x_data, landing, dev):
        import torch

        self.config, self.spec, self.base, self.dev = config, spec, base, dev
        mean, std = x_data.mean(0), np.maximum(x_data.std(0), 1e-6)
        offset = float(np.mean(landing))
        self.lo, self.hi = runs.data_ranges(x_data)
        self.arch = config.architecture(spec)
        torch.manual_seed(config.seed)
        self.model = Landing(build_net(self.arch).to(dev), mean, std, offset, dev)
        self.opt = torch.optim.Adam(self.model.net.parameters(), lr=config.lr)
        self.noise = torch.Generator(device="cpu").manual_seed(config.seed + 1)
        self.total = config.total_steps()
        self.measured = {"test_mae": float("nan")}  # the held-out error at the last measurement

    def prepare(self, run_dir, base_obj, x_data, resume: bool):
        """RUN_DIR/base.pt (kept on a resume) and the regression's samples on the device (the same
        seed makes the same samples, so a resumed run regenerates them)."""
        import torch

        from throwing.torchsim import TorchSim

        config = self.config
        self.base_ref = save_base(run_dir, base_obj, overwrite=not resume)
        xs, ys = training_set(self.base, x_data, config, self.spec, TorchSim(self.spec, dtype=torch.float64),
                              config.seed)
        if len(xs) <= 2 * config.batch_size:
            raise UserError(f"only {len(xs)} usable samples for the surrogate; raise sample_counts")
        self.test = min(TEST_SAMPLES, len(xs) // 5)
        self.xs, self.ys = xs.to(self.dev), ys.to(self.dev)

    def step(self, k):
        """Step `k`: the L1 error of L on a batch of the training samples; ({"loss": value}, the optimiser step)."""
        import torch

        idx = torch.randint(self.test, len(self.xs), (self.config.batch_size,), generator=self.noise).to(self.dev)
        loss = (self.model(self.xs[idx]) - self.ys[idx]).abs().mean()
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        return {"loss": float(loss.detach())}, self.opt.step

    def test_mae(self, k) -> dict:
        """{"test_mae": L's mean absolute error on the held-out samples}, measured every
        ``test_every`` steps and at the end (the last measurement in between)."""
        import torch

        if k % self.config.test_every == 0 or k == self.total:
            xs, ys = self.xs, self.ys
            with torch.no_grad():
                self.measured["test_mae"] = float(torch.cat([(self.model(xs[i:i + 8192]) - ys[i:i + 8192]).abs()
                                                             for i in range(0, self.test, 8192)]).mean())
        return self.measured

    def write_generator(self, path, k):
        """generator.pt after `k` steps (naming base.pt beside it)."""
        save_generator(path, self.model, self.arch, self.base_ref, self.base.target_range, self.lo, self.hi,
                       self.spec, self.config, k, self.total)


def save_base(run_dir, base_obj, overwrite: bool) -> dict:
    """Write the base's checkpoint dict to RUN_DIR/base.pt (once per run: it is frozen; a resumed
    run keeps its own) and return the reference that generator.pt holds: {"file", "sha256"}."""
    path = Path(run_dir) / BASE_FILE
    if overwrite or not path.exists():
        runs.atomic_torch_save(path, base_obj)
    return {"file": BASE_FILE, "sha256": hashlib.sha256(path.read_bytes()).hexdigest()}


def base_dict(obj: dict, path) -> dict:
    """The base checkpoint dict a surrogate checkpoint names: base.pt beside it, checked against its
    sha256 (an embedded base dict is read as it is). UserError when it is missing or altered."""
    ref = obj.get("base")
    if not isinstance(ref, dict):
        raise UserError(f"checkpoint {path}: its base generator is missing")
    if "file" not in ref:
        return ref
    if ref["file"] != BASE_FILE:  # a plain name beside the checkpoint, never a path
        raise UserError(f"checkpoint {path}: its base must be the file {BASE_FILE} beside it")
    base_path = Path(path).parent / BASE_FILE
    if not os.path.lexists(base_path):
        raise UserError(f"checkpoint {path}: its base generator {base_path} is missing")
    data = fileio.read_regular(base_path, "base checkpoint", fileio.MAX_TORCH_BYTES)  # a FIFO, /dev/zero: refused
    if hashlib.sha256(data).hexdigest() != ref.get("sha256"):
        raise UserError(f"checkpoint {path}: its base generator {base_path} is not the one it was trained on "
                        "(sha256 differs)")
    return load_checkpoint_dict(base_path, data=data)  # the bytes whose hash was checked


def save_generator(path, model: Landing, arch, base_ref, target_range, lo, hi, spec, config, step, total):
    obj = runs.generator_checkpoint(FAMILY, CHECKPOINT_FORMAT, spec, arch, model.net, config, step, total,
                                    base=base_ref,
                                    mean=model.mean.cpu().tolist(), std=model.std.cpu().tolist(),
                                    offset=model.offset, lo=np.asarray(lo).tolist(), hi=np.asarray(hi).tolist(),
                                    temperature=config.temperature,
                                    target_range=list(target_range))
    runs.atomic_torch_save(path, obj)


def draw_losses(col, s, smooth, axes, config):
    """The training loss and the held-out error of the surrogate [cm], per step."""
    axes[0].plot(s, smooth(col["loss"] * 100), label="|L(x) - landing| [cm], batch")
    axes[0].set(xlabel="step", yscale="log", title=f"Landing surrogate ({config.name}, base {Path(config.base).name})")
    axes[0].legend()
    # a row repeats the last measurement between two of them: plot the measurements only
    step, mae = col["step"], col["test_mae"]
    measured = np.isfinite(mae) & ((step % config.test_every == 0) | (step == step[-1]))
    axes[1].plot(step[measured], mae[measured] * 100, marker=".", label="held-out mean |error| [cm]")
    axes[1].set(xlabel="step", yscale="log", title="Surrogate error on held-out samples")
    axes[1].legend()


plot_losses = runs.loss_plot(CSV_FIELDS, draw_losses)


# ====================================================================== the generator interface
class SurrogateGenerator(OnBase):
    """A flow followed by the surrogate's layers (latent space and target range: the base's)."""

    family = FAMILY

    def __init__(self, base: Generator, landing: Landing, settings: dict, meta, path, device,
                 spec: TaskSpec = DEFAULT_SPEC, **options):
        from throwing.torchsim import LimitProjection

        super().__init__(base, meta, path, device, spec, **options)
        self.landing, self.settings = landing, settings
        self.project = LimitProjection(spec, device=device)

    def motion_vectors(self, z, target):
        import torch

        x = self.base.motion_vectors(z, target)
        xt = torch.as_tensor(x, dtype=torch.float32, device=self.device)
        tt = torch.as_tensor(np.array(np.broadcast_to(np.asarray(target, dtype=np.float64), (len(xt),))),
                             dtype=torch.float32, device=self.device)
        s = self.settings
        out = layers(xt, tt, self.landing, self.project, s["newton_steps"], s["projection_slack"],
                     s["final_slack"], s["projection_iters"])
        return out.cpu().numpy().astype(np.float64)

    def torch_motions(self, z, target):
        """The flow's differentiable sample, moved by the layers with the gradient passed straight
        through them (they are near-identity corrections; the projections have no gradient)."""
        import torch

        x = self.base.torch_motions(z, target)
        s = self.settings
        with torch.no_grad():
            out = layers(x.detach(), target.to(x.dtype), self.landing, self.project, s["newton_steps"],
                         s["projection_slack"], s["final_slack"], s["projection_iters"])
        return x + (out - x).detach()


def from_checkpoint(obj: dict, path, device, spec: TaskSpec = DEFAULT_SPEC, *, temperature=None,
                    **options) -> SurrogateGenerator:
    """A :class:`SurrogateGenerator` from a checked checkpoint dict (the family's loader in
    :data:`training.generators.FAMILIES`); `options`: :attr:`Generator.OPTIONS`; `temperature`
    (None: the checkpoint's own) is its base flow's."""
    if obj.get("format") != CHECKPOINT_FORMAT:
        raise UserError(f"checkpoint {path} has format {obj.get('format')}, this code reads {CHECKPOINT_FORMAT}")
    base_obj, arch, cfg = base_dict(obj, path), obj.get("architecture"), obj.get("config")
    if base_obj.get("kind") != "throwing-generator":
        raise UserError(f"checkpoint {path}: its base generator is missing")
    if base_obj.get("spec_fingerprint") != spec.fingerprint():
        raise UserError(f"checkpoint {path}: its base generator was trained for another task spec")
    if base_obj.get("family") != "flow":
        raise UserError(f"checkpoint {path}: its base must be a flow, not {base_obj.get('family')}")
    if not isinstance(arch, dict) or arch.get("features") != spec.motion_dim:
        raise UserError(f"checkpoint {path}: features {arch.get('features') if isinstance(arch, dict) else None} "
                        f"!= the spec's motion_dim {spec.motion_dim}")
    try:
        net = build_net(arch)
        net.load_state_dict(obj["state_dict"])
        mean, std = np.asarray(obj["mean"], dtype=np.float64), np.asarray(obj["std"], dtype=np.float64)
        if mean.shape != (spec.motion_dim,) or std.shape != (spec.motion_dim,) or not (std > 0).all():
            raise ValueError("normalisation")
        offset = float(obj["offset"])
        settings = {k: cfg[k] for k in ("newton_steps", "projection_slack", "final_slack", "projection_iters")}
        if not (0 <= int(settings["newton_steps"]) <= 100 and 1 <= int(settings["projection_iters"]) <= 1000
                and all(0 <= float(settings[k]) < 0.5 for k in ("projection_slack", "final_slack"))
                and math.isfinite(offset)):
            raise ValueError("settings")
        stored_temperature = obj.get("temperature")
        if stored_temperature is not None and not (math.isfinite(float(stored_temperature))
                                                   and float(stored_temperature) > 0):
            raise ValueError("temperature")
    except Exception as e:  # noqa: BLE001
        raise UserError(f"checkpoint {path}: weights or settings do not match its architecture {arch} "
                        f"({e.__class__.__name__})") from None
    base = from_dict(base_obj, path, device, spec, families=("flow",),
                     temperature=temperature if temperature is not None else stored_temperature)
    landing = Landing(net.to(device).eval(), mean, std, offset, device)
    meta = {k: v for k, v in obj.items() if k not in ("state_dict", "base")}
    meta["latent_dim"] = int(base.latent_dim)
    meta["base"] = {"family": base.family, "name": base_obj.get("config", {}).get("name")}
    return SurrogateGenerator(base, landing, settings, meta, path, device, spec, **options)
