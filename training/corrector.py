"""Beyond the paper: a learned landing corrector on top of a trained generator (family ``corrected``).

The corrected generator is G'(z, p_g) = x + std * C(s, p_g), with x = G(z, p_g) the motion of a
frozen *base* generator (any family: the flow, the cWGAN-GP), s = (x - mean) / std its
standardised form and C a residual MLP whose last layer starts at zero (so G' = G at step 0).
C is trained on the base's samples (z ~ U[-1, 1]^d, the flow's base at ``base_temperature``,
p_g ~ U[target range]) to minimise

    consistency_weight * E[|x_land(G') - p_g|]        through the differentiable analytic simulator
                                                      (throws released, in contact at t = 0)
  + validity_weight    * E[validity hinges]           Table I, contact at t = 0, release
  + anchor_weight      * E[|C(s, p_g)|^2]             small moves (in data standard deviations)
  + data_weight        * E[|C(s_i, x_land,i)|^2]      the dataset's throws at their own landing
  + refine_weight      * E[|s + C - s_ref|^2]         optional (0 by default): s_ref the base sample
                                                      after Gauss-Newton landing steps

The last term is what keeps the base's coverage. A data throw already lands on its own target,
so C must leave it where it is: C learns to correct *off* the data manifold, and every mode of
the data, the rare ones included, stays where the base put it. A global accuracy term on the
generator itself moves mass off the hard modes instead (docs/generators.md, "Recipes tried").
It is landing refinement amortised into one network call: no simulator at generation time, and
the latent space (the base's) is searched by the same CMA-ES.

Train with ``throwing train --config flow-corrected --data DATA.npz --out RUN_DIR``; the RUN_DIR's
generator.pt holds the base's checkpoint too, so it loads on its own.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from throwing.errors import UserError
from throwing.spec import DEFAULT_SPEC, TaskSpec

from . import runs
from .generators import Generator, OnBase, from_dict, load_base, pick_device, refine
from .run_config import RunConfig
from .train_data import load_training_data

FAMILY = "corrected"
CHECKPOINT_FORMAT = 1


@dataclass(frozen=True)
class CorrectorConfig(RunConfig):
    """Hyperparameters of one corrector training run (all of them, with ``seed``, ``checkpoint_every``
    and ``explode_threshold`` from :class:`training.run_config.RunConfig`; stored in RUN_DIR/config.json)."""

    name: str = "flow-corrected"
    """Name of the config."""
    base: str = "flow"
    """The generator to correct: a shipped name, a RUN_DIR or a generator.pt (frozen)."""
    base_temperature: float | None = 0.85
    """Temperature of the base's samples during training (flow bases; None: the base's own)."""
    hidden: int = 256
    """Width of the corrector's hidden layers."""
    depth: int = 3
    """Hidden layers of the corrector."""
    epochs: float = 2.7
    """Passes of the data term over the dataset. Steps = floor(epochs * N / batch_size)."""
    batch_size: int = 512
    """Base samples (and data throws) per step."""
    lr: float = 1e-3
    """Adam learning rate at the start; cosine decay to ``lr_final``."""
    lr_final: float = 1e-5
    """Learning rate at the last step."""
    grad_clip: float = 1.0
    """Clip of the gradient's global norm."""
    consistency_weight: float = 20.0
    """Weight of E[|x_land - p_g|] [per metre] on corrected samples."""
    validity_weight: float = 20.0
    """Weight of the hinge penalties on Table I, contact at t = 0 and release."""
    validity_slack: float = 0.02
    """Safety margin of those hinges, as a fraction of each limit's range."""
    anchor_weight: float = 0.3
    """Weight of E[|C|^2] on samples (standardised units)."""
    data_weight: float = 10.0
    """Weight of E[|C|^2] on the dataset's throws at their own landing (keeps the data's modes)."""
    refine_weight: float = 0.0
    """Weight of E[|s + C - s_ref|^2] (standardised units): s_ref is the base sample after
    ``refine_steps`` Gauss-Newton landing steps (training.generators.refine), a per-sample target
    that amortises refinement into C (0: off)."""
    refine_steps: int = 3
    """Gauss-Newton steps that make s_ref (with ``refine_weight`` > 0)."""
    temperature: float | None = 0.7
    """Generation: the temperature of a flow base (stored in the checkpoint; None: the base's own)."""

    def architecture(self, spec: TaskSpec = DEFAULT_SPEC) -> dict:
        return {"features": spec.motion_dim, "hidden": self.hidden, "depth": self.depth}


CONFIGS = {
    # The shipped flow-corrected: the shipped flow, corrected (docs/generators.md, "Corrector").
    "flow-corrected": CorrectorConfig(),
    # The paper's family with the same corrector: the cWGAN-GP that keeps the most modes.
    "diverse-corrected": CorrectorConfig(name="diverse-corrected", base="diverse", base_temperature=None,
                                         temperature=None),
    # A small budget for smoke runs and tests of the plumbing.
    "corrected-quick": CorrectorConfig(name="corrected-quick", hidden=32, depth=1, epochs=0.05, batch_size=128),
}
DEFAULT_CONFIG = "flow-corrected"
#: The losses of a step, by their columns in losses.csv.
LOSSES = ("loss", "consistency", "validity", "anchor", "data")
CSV_FIELDS = ("step", "epoch", *LOSSES, "lr", "seconds")


# ====================================================================== model
def build_net(arch: dict):
    """The residual MLP C: (standardised motion (33), condition (1)) -> correction (33); last layer zero."""
    import torch

    n, h, d = int(arch["features"]), int(arch["hidden"]), int(arch["depth"])
    layers, width = [], n + 1
    for _ in range(d):
        layers += [torch.nn.Linear(width, h), torch.nn.SiLU()]
        width = h
    layers.append(torch.nn.Linear(width, n))
    net = torch.nn.Sequential(*layers)
    torch.nn.init.zeros_(net[-1].weight)
    torch.nn.init.zeros_(net[-1].bias)
    return net


class Correction:
    """C with its normalisation: correct(x (N, 33) torch, target (N,) torch) -> x' (differentiable)."""

    def __init__(self, net, mean, std, target_range, device="cpu"):
        import torch

        t = lambda a: torch.as_tensor(np.asarray(a, dtype=np.float64), dtype=torch.float32, device=device)
        self.net, self.mean, self.std, self.target_range = net, t(mean), t(std), t(target_range)

    def condition(self, target):
        lo, hi = self.target_range[0], self.target_range[1]
        return 2 * (target.reshape(-1, 1) - lo) / (hi - lo) - 1

    def delta(self, s, target):
        """The correction in standardised units, (N, 33)."""
        import torch

        return self.net(torch.cat([s, self.condition(target)], 1))

    def correct(self, x, target):
        s = (x - self.mean) / self.std
        return self.mean + (s + self.delta(s, target)) * self.std


#: The families a corrector may correct (a surrogate's own base lives in a file beside it, which a
#: corrector's checkpoint does not carry).
BASE_FAMILIES = ("cwgan-gp", "flow")


# ====================================================================== training
def train(data_path, run_dir, config: CorrectorConfig, resume=False, device="cpu", spec: TaskSpec = DEFAULT_SPEC,
          progress=True, max_steps=None, evaluate_after=True, logdir=None):
    """Train a corrector for ``config.base`` on a dataset file; writes RUN_DIR (see training.runs).

    max_steps: stop (with a checkpoint) after this many steps in this call (the run is resumable).
    """
    x, landing, dmeta = load_training_data(data_path, spec, config.batch_size)
    dev = pick_device(device)
    base, base_obj, base_sha = load_base(config.base, dev, spec, config.base_temperature, BASE_FAMILIES)
    key = runs.run_key(config, spec, x, landing, family=FAMILY, base_sha256=base_sha)
    run = runs.Run(run_dir, key, CSV_FIELDS, config).open(resume)
    cor = CorrectorTraining(config, spec, base, base_obj, x, landing, dev)
    run.begin(cor.noise, {"net": cor.model.net, "opt": cor.opt},
              run.record(cor.arch, data_path, dev, family=FAMILY,
                         base={"name": config.base, "family": base.family, "sha256": base_sha}), dmeta)
    loop = runs.Loop(
        step=cor.step, write_generator=cor.write_generator, plot=lambda path, rows: plot_losses(path, rows, config),
        schedule=(cor.opt,), epoch=lambda k: k * config.batch_size / len(x),
        postfix=lambda v, _: dict(cons=f"{v['consistency'] * 100:.2f}cm", val=f"{v['validity']:.3f}",
                                  data=f"{v['data']:.4f}"))
    runs.train_loop(run, loop, cor.total, max_steps, progress, logdir)
    return runs.summary(run.dir, FAMILY, config, run.step, cor.total, run.elapsed, evaluate_after, spec, device)


class CorrectorTraining:
    """The state of one corrector run: the frozen base, the corrector C and its optimiser, the
    noise generator (on the CPU: it draws the base's latents too) and the data as tensors;
    :meth:`step` is one step. C is made right after ``torch.manual_seed(config.seed)``."""

    def __init__(self, config: CorrectorConfig, spec: TaskSpec, base, base_obj, x, landing, dev):
        import torch

        from throwing.torchsim import TorchSim

        self.config, self.spec, self.base, self.base_obj, self.dev = config, spec, base, base_obj, dev
        self.mean, self.std = x.mean(0), np.maximum(x.std(0), 1e-6)
        self.lo, self.hi = runs.data_ranges(x)
        self.arch = config.architecture(spec)
        torch.manual_seed(config.seed)
        self.model = Correction(build_net(self.arch).to(dev), self.mean, self.std, base.target_range, dev)
        self.params = list(self.model.net.parameters())
        self.opt = torch.optim.Adam(self.params, lr=config.lr)
        self.noise = torch.Generator(device="cpu").manual_seed(config.seed + 1)
        self.sim = TorchSim(spec, device=dev)
        self.x_all = torch.as_tensor(x, dtype=torch.float32, device=dev)
        self.land_all = torch.as_tensor(landing, dtype=torch.float32, device=dev)
        self.total = config.total_steps(len(x))

    def base_samples(self):
        """(z (B, d), targets (B,)), float64 on the CPU, drawn from the run's noise generator:
        z ~ U[-1, 1]^d, targets ~ U[the base's target range]."""
        import torch

        B, (tlo, thi) = self.config.batch_size, self.base.target_range
        z = 2 * torch.rand(B, self.base.latent_dim, generator=self.noise, dtype=torch.float64) - 1
        target = tlo + (thi - tlo) * torch.rand(B, generator=self.noise, dtype=torch.float64)
        return z, target

    def step(self, k):
        """Step `k`: the corrected base samples' landing error and validity, the moves on samples
        and on a data batch, and (with ``refine_weight``) the gap to refined samples; ({loss column:
        value}, the clipped optimiser step)."""
        import torch

        config, model, nj, B = self.config, self.model, self.spec.n_joints, self.config.batch_size
        # The base's samples (frozen) and a data batch, both from the run's own generator.
        z, target = self.base_samples()
        idx = torch.randint(0, len(self.x_all), (B,), generator=self.noise).to(self.dev)
        xb = torch.as_tensor(self.base.motion_vectors(z.numpy(), target.numpy()), dtype=torch.float32,
                             device=self.dev)
        tb = target.to(device=self.dev, dtype=torch.float32)
        s = (xb - model.mean) / model.std
        d = model.delta(s, tb)
        xc = model.mean + (s + d) * model.std
        out = self.sim(xc[:, :nj], xc[:, nj:].reshape(B, nj, -1))
        ok = ((out["margin0"] >= 0) & out["released"]).to(xc.dtype)
        cons = ((out["landing_x"] - tb).abs() * ok).sum() / ok.sum().clamp(min=1.0)
        val = self.sim.validity_penalty(out, config.validity_slack).mean()
        anchor = (d * d).sum(1).mean()
        dd = model.delta((self.x_all[idx] - model.mean) / model.std, self.land_all[idx])
        data = (dd * dd).sum(1).mean()
        loss = (config.consistency_weight * cons + config.validity_weight * val
                + config.anchor_weight * anchor + config.data_weight * data)
        if config.refine_weight > 0:
            loss = loss + self.refine_term(xb, target, s + d)
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        losses = {name: float(v.detach()) for name, v in zip(LOSSES, (loss, cons, val, anchor, data))}
        return losses, runs.clipped_step(self.opt, self.params, self.config.grad_clip)

    def refine_term(self, xb, target, s_corrected):
        """``refine_weight`` times the mean of |s + C - s_ref|^2 over the finite gaps: s_ref the base
        samples `xb` after ``refine_steps`` Gauss-Newton landing steps (standardised)."""
        import torch

        model = self.model
        s_ref = (torch.as_tensor(refine(xb.double().cpu().numpy(), target.numpy(), self.config.refine_steps,
                                        self.spec), dtype=torch.float32, device=self.dev) - model.mean) / model.std
        gap = ((s_corrected - s_ref) ** 2).sum(1)
        finite = torch.isfinite(gap)
        return self.config.refine_weight * torch.where(finite, gap, 0).sum() / finite.sum().clamp(min=1)

    def write_generator(self, path, k):
        """generator.pt after `k` steps (with the base's checkpoint inside)."""
        save_generator(path, self.model, self.arch, self.base_obj, self.mean, self.std, self.lo, self.hi,
                       self.base.target_range, self.spec, self.config, k, self.total)


def save_generator(path, model: Correction, arch, base_obj, mean, std, lo, hi, target_range, spec, config, step,
                   total):
    obj = runs.generator_checkpoint(FAMILY, CHECKPOINT_FORMAT, spec, arch, model.net, config, step, total,
                                    base=base_obj, mean=np.asarray(mean).tolist(), std=np.asarray(std).tolist(),
                                    lo=np.asarray(lo).tolist(), hi=np.asarray(hi).tolist(),
                                    target_range=list(target_range), temperature=config.temperature)
    runs.atomic_torch_save(path, obj)


def draw_losses(col, s, smooth, axes, config):
    """The corrected samples' landing error and validity, and the two move terms, per step (smoothed)."""
    axes[0].plot(s, smooth(col["consistency"] * 100), label="consistency |x_land - p_g| [cm] (corrected samples)")
    axes[0].plot(s, smooth(col["validity"]), label="validity hinge (corrected samples)")
    axes[0].set(xlabel="step", yscale="log", title=f"Corrector ({config.name}, base {config.base})")
    axes[0].legend()
    axes[1].plot(s, smooth(col["anchor"]), label="|C|^2 on samples")
    axes[1].plot(s, smooth(col["data"]), label="|C|^2 on data throws")
    axes[1].set(xlabel="step", yscale="log", title="Moves (standardised units)")
    axes[1].legend()


plot_losses = runs.loss_plot(CSV_FIELDS, draw_losses)


# ====================================================================== the generator interface
class CorrectedGenerator(OnBase):
    """A base generator followed by its corrector (latent space and target range: the base's)."""

    family = FAMILY

    def __init__(self, base: Generator, model: Correction, meta, path, device, spec: TaskSpec = DEFAULT_SPEC,
                 **options):
        super().__init__(base, meta, path, device, spec, **options)
        self.model = model

    def motion_vectors(self, z, target):
        import torch

        x = self.base.motion_vectors(z, target)
        with torch.no_grad():
            xt = torch.as_tensor(x, dtype=torch.float32, device=self.device)
            tt = torch.as_tensor(np.asarray(target), dtype=torch.float32, device=self.device)
            return self.model.correct(xt, tt).cpu().numpy().astype(np.float64)

    def torch_motions(self, z, target):
        import torch

        return self.model.correct(self.base.torch_motions(z, target), target.to(torch.float32))


def from_checkpoint(obj: dict, path, device, spec: TaskSpec = DEFAULT_SPEC, *, temperature=None,
                    **options) -> CorrectedGenerator:
    """A :class:`CorrectedGenerator` from a checked checkpoint dict (the family's loader in
    :data:`training.generators.FAMILIES`); `options`: :attr:`Generator.OPTIONS`; `temperature`
    (None: the checkpoint's own) is its base's."""
    if obj.get("format") != CHECKPOINT_FORMAT:
        raise UserError(f"checkpoint {path} has format {obj.get('format')}, this code reads {CHECKPOINT_FORMAT}")
    base_obj, arch = obj.get("base"), obj.get("architecture")
    if not isinstance(base_obj, dict) or base_obj.get("kind") != "throwing-generator":
        raise UserError(f"checkpoint {path}: its base generator is missing")
    if base_obj.get("spec_fingerprint") != spec.fingerprint():
        raise UserError(f"checkpoint {path}: its base generator was trained for another task spec")
    if base_obj.get("family", "cwgan-gp") not in BASE_FAMILIES:
        raise UserError(f"checkpoint {path}: a corrector's base must be one of {', '.join(BASE_FAMILIES)}, "
                        f"got '{base_obj.get('family')}'")
    if not isinstance(arch, dict) or arch.get("features") != spec.motion_dim:
        raise UserError(f"checkpoint {path}: features {arch.get('features') if isinstance(arch, dict) else None} "
                        f"!= the spec's motion_dim {spec.motion_dim}")
    try:
        net = build_net(arch)
        net.load_state_dict(obj["state_dict"])
        mean, std = np.asarray(obj["mean"], dtype=np.float64), np.asarray(obj["std"], dtype=np.float64)
        if mean.shape != (spec.motion_dim,) or std.shape != (spec.motion_dim,) or not (std > 0).all():
            raise ValueError("normalisation")
        stored_temperature = obj.get("temperature")
        if stored_temperature is not None and not (math.isfinite(float(stored_temperature))
                                                   and float(stored_temperature) > 0):
            raise ValueError("temperature")
    except Exception as e:  # noqa: BLE001
        raise UserError(f"checkpoint {path}: weights do not match its architecture {arch} "
                        f"({e.__class__.__name__})") from None
    base = from_dict(base_obj, path, device, spec, families=BASE_FAMILIES,
                     temperature=temperature if temperature is not None else stored_temperature)
    model = Correction(net.to(device).eval(), mean, std, obj["target_range"], device)
    meta = {k: v for k, v in obj.items() if k not in ("state_dict", "base")}
    meta["latent_dim"] = int(base.latent_dim)
    meta["base"] = {"family": base.family, "name": base_obj.get("config", {}).get("name")}
    return CorrectedGenerator(base, model, meta, path, device, spec, **options)
